"""Row conditions of build specs (`where`, `splits.finetune_where`): parsed, checked, compiled.

    python -c "from seamgpt.pipeline.expr import compile_condition as c; print(c('license IN (\\'CC0-1.0\\') AND face_count < 5e4', {'license': 'str', 'face_count': 'num'}))"

A condition is one boolean expression over known columns, in a small SQL subset:

    comparisons   =  !=  <>  <  <=  >  >=      arithmetic  +  -  *  /   (numbers)
    x [NOT] IN ('a', 'b')     x [NOT] BETWEEN lo AND hi     x [NOT] LIKE 'pat%'
    x IS [NOT] NULL | TRUE | FALSE             AND  OR  NOT  ( )
    literals: numbers, 'strings' ('' escapes a quote), TRUE, FALSE, NULL
    functions: lower(s) upper(s) length(s | list) list_contains(list, literal) coalesce(a, b) abs(n)

It is parsed here into a tree, every column checked against the table's columns and every
operand's type checked, and then compiled to DuckDB SQL in which identifiers are quoted names
from the column list and every literal is a `?` parameter: no text of the spec is ever spliced
into SQL. Note SQL's three-valued logic: `NOT age_restricted` is NULL (so false) where the
source does not say; write `age_restricted IS NOT TRUE` to keep those rows.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import pyarrow as pa

COLUMN_TYPES = ("num", "str", "bool", "list")
_TOKEN = re.compile(
    r"\s*(?:(?P<num>\d+(?:\.\d*)?(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?)"
    r"|(?P<str>'(?:[^']|'')*')"
    r"|(?P<qid>\"[A-Za-z_][A-Za-z0-9_]*\")"
    r"|(?P<id>[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<op><=|>=|<>|!=|=|<|>|\(|\)|,|\+|-|\*|/))"
)
_KEYWORDS = {"AND", "OR", "NOT", "IN", "BETWEEN", "LIKE", "IS", "NULL", "TRUE", "FALSE"}
_FUNCS = {"lower": 1, "upper": 1, "length": 1, "list_contains": 2, "coalesce": 2, "abs": 1}


class ConditionError(ValueError):
    """A condition that is not one valid boolean expression over known columns."""


# Bounds of a condition: nesting (parentheses, NOT, minus signs, function calls, and the depth of
# an arithmetic chain) and length. AND / OR chains are one flat node however long, so a
# generated condition of 1,000 terms is fine; past these the condition is refused in one line
# (recursion in the parser and in DuckDB's, before).
MAX_DEPTH = 64
MAX_TOKENS = 20_000


@dataclass(frozen=True)
class Node:
    kind: str  # lit, col, cmp, in, between, like, is, and, or, not, arith, neg, func
    args: tuple = ()
    value: object = None
    type: str = "null"


def _tokens(text: str) -> list[tuple[str, str]]:
    out, pos = [], 0
    text = text.rstrip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            raise ConditionError(f"unexpected {text[pos:pos + 12]!r} at character {pos}")
        kind = m.lastgroup
        val = m.group(kind)
        if kind == "id" and val.upper() in _KEYWORDS:
            kind, val = "kw", val.upper()
        elif kind == "qid":
            kind, val = "id", val[1:-1]
        out.append((kind, val))
        pos = m.end()
    return out


class _Parser:
    def __init__(self, text: str, columns: dict[str, str]):
        self.toks = _tokens(text)
        if len(self.toks) > MAX_TOKENS:
            raise ConditionError(f"{len(self.toks)} tokens, over the {MAX_TOKENS} a condition may have")
        self.i = 0
        self.depth = 0
        self.columns = columns

    def nest(self) -> None:
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise ConditionError(f"nested deeper than {MAX_DEPTH} levels (parentheses, NOT, minus signs, function calls)")

    def peek(self, kind=None, val=None) -> bool:
        if self.i >= len(self.toks):
            return False
        k, v = self.toks[self.i]
        return (kind is None or k == kind) and (val is None or v == val)

    def take(self, kind=None, val=None) -> str:
        if not self.peek(kind, val):
            got = self.toks[self.i][1] if self.i < len(self.toks) else "end of text"
            raise ConditionError(f"expected {val or kind}, got {got!r}")
        self.i += 1
        return self.toks[self.i - 1][1]

    def parse(self) -> Node:
        if not self.toks:
            raise ConditionError("empty condition")
        node = self.or_()
        if self.i != len(self.toks):
            raise ConditionError(f"unexpected {self.toks[self.i][1]!r} after a complete expression (one expression only)")
        return node

    def or_(self) -> Node:
        args = [self.and_()]
        while self.peek("kw", "OR"):
            self.take()
            args.append(self.and_())
        return args[0] if len(args) == 1 else Node("or", tuple(args), type="bool")

    def and_(self) -> Node:
        args = [self.not_()]
        while self.peek("kw", "AND"):
            self.take()
            args.append(self.not_())
        return args[0] if len(args) == 1 else Node("and", tuple(args), type="bool")

    def not_(self) -> Node:
        if self.peek("kw", "NOT"):
            self.take()
            self.nest()
            node = Node("not", (self.not_(),), type="bool")
            self.depth -= 1
            return node
        return self.predicate()

    def predicate(self) -> Node:
        left = self.additive()
        if self.peek("op") and self.toks[self.i][1] in ("=", "!=", "<>", "<", "<=", ">", ">="):
            op = self.take()
            return Node("cmp", (left, self.additive()), "!=" if op == "<>" else op, "bool")
        negate = False
        if self.peek("kw", "NOT") and self.i + 1 < len(self.toks) and self.toks[self.i + 1] in (("kw", "IN"), ("kw", "BETWEEN"), ("kw", "LIKE")):
            self.take()
            negate = True
        if self.peek("kw", "IN"):
            self.take()
            self.take("op", "(")
            items = [self.literal()]
            while self.peek("op", ","):
                self.take()
                items.append(self.literal())
            self.take("op", ")")
            return Node("in", (left, *items), negate, "bool")
        if self.peek("kw", "BETWEEN"):
            self.take()
            lo = self.additive()
            self.take("kw", "AND")
            return Node("between", (left, lo, self.additive()), negate, "bool")
        if self.peek("kw", "LIKE"):
            self.take()
            pat = self.literal()
            return Node("like", (left, pat), negate, "bool")
        if negate:
            raise ConditionError("NOT must be followed by IN, BETWEEN or LIKE here")
        if self.peek("kw", "IS"):
            self.take()
            neg = False
            if self.peek("kw", "NOT"):
                self.take()
                neg = True
            what = self.take("kw")
            if what not in ("NULL", "TRUE", "FALSE"):
                raise ConditionError(f"IS [NOT] takes NULL, TRUE or FALSE, got {what}")
            return Node("is", (left,), (neg, what), "bool")
        return left

    def additive(self) -> Node:
        node = self.term()
        while self.peek("op") and self.toks[self.i][1] in ("+", "-"):
            op = self.take()
            node = Node("arith", (node, self.term()), op, "num")
        return node

    def term(self) -> Node:
        node = self.unary()
        while self.peek("op") and self.toks[self.i][1] in ("*", "/"):
            op = self.take()
            node = Node("arith", (node, self.unary()), op, "num")
        return node

    def unary(self) -> Node:
        if self.peek("op", "-"):
            self.take()
            self.nest()
            node = Node("neg", (self.unary(),), type="num")
            self.depth -= 1
            return node
        return self.primary()

    def literal(self) -> Node:
        neg = False
        if self.peek("op", "-"):
            self.take()
            neg = True
        node = self.primary()
        if node.kind != "lit" or (neg and node.type != "num"):
            raise ConditionError("a list of IN, a LIKE pattern and list_contains take literals only")
        return Node("lit", value=-node.value, type="num") if neg else node

    def primary(self) -> Node:
        if self.peek("num"):
            t = self.take()
            v = float(t) if any(c in t for c in ".eE") else int(t)
            return Node("lit", value=v, type="num")
        if self.peek("str"):
            return Node("lit", value=self.take()[1:-1].replace("''", "'"), type="str")
        if self.peek("kw", "TRUE") or self.peek("kw", "FALSE"):
            return Node("lit", value=self.take() == "TRUE", type="bool")
        if self.peek("kw", "NULL"):
            self.take()
            return Node("lit", value=None, type="null")
        if self.peek("op", "("):
            self.take()
            self.nest()
            node = self.or_()
            self.take("op", ")")
            self.depth -= 1
            return node
        if self.peek("id"):
            name = self.take()
            if self.peek("op", "("):
                fn = name.lower()
                if fn not in _FUNCS:
                    raise ConditionError(f"unknown function {name!r}; known: {', '.join(sorted(_FUNCS))}")
                self.take()
                self.nest()
                args = [self.or_()]
                while self.peek("op", ","):
                    self.take()
                    args.append(self.or_())
                self.take("op", ")")
                self.depth -= 1
                if len(args) != _FUNCS[fn]:
                    raise ConditionError(f"{fn}() takes {_FUNCS[fn]} argument(s), got {len(args)}")
                return Node("func", tuple(args), fn)
            if name not in self.columns:
                raise ConditionError(f"unknown column {name!r}; known: {', '.join(sorted(self.columns))}")
            return Node("col", value=name, type=self.columns[name])
        got = self.toks[self.i][1] if self.i < len(self.toks) else "end of text"
        raise ConditionError(f"expected a value, a column or '(', got {got!r}")


def _type(node: Node) -> str:
    """Check operand types bottom-up; returns the node's type."""
    k, a = node.kind, node.args
    if k in ("lit", "col"):
        return node.type
    ts = [_type(x) for x in a]

    def need(t, allowed, what):
        if t not in allowed + ("null",):
            raise ConditionError(f"{what} needs {' or '.join(allowed)}, got {t}")

    if k in ("and", "or", "not"):
        for t in ts:
            need(t, ("bool",), k.upper())
        return "bool"
    if k in ("arith", "neg"):
        for t in ts:
            need(t, ("num",), "arithmetic")
        return "num"
    if k == "cmp":
        l, r = ts
        if "list" in ts:
            raise ConditionError("a list column cannot be compared; use list_contains(col, 'x') or length(col)")
        if l != "null" and r != "null" and l != r:
            raise ConditionError(f"cannot compare {l} with {r} ({node.value})")
        if node.value in ("<", "<=", ">", ">=") and "bool" in ts:
            raise ConditionError(f"{node.value} needs numbers or strings")
        return "bool"
    if k == "in":
        l = ts[0]
        if l == "list":
            raise ConditionError("x IN (...) needs a number, string or boolean x; for a list column use list_contains")
        for t in ts[1:]:
            if t not in (l, "null") and l != "null":
                raise ConditionError(f"IN list holds {t}, the left side is {l}")
        return "bool"
    if k == "between":
        l = ts[0]
        need(l, ("num", "str"), "BETWEEN")
        for t in ts[1:]:
            if t not in (l, "null"):
                raise ConditionError(f"BETWEEN bounds are {t}, the value is {l}")
        return "bool"
    if k == "like":
        need(ts[0], ("str",), "LIKE")
        need(ts[1], ("str",), "a LIKE pattern")
        return "bool"
    if k == "is":
        if node.value[1] in ("TRUE", "FALSE"):
            need(ts[0], ("bool",), f"IS {node.value[1]}")
        return "bool"
    if k == "func":
        fn = node.value
        if fn in ("lower", "upper"):
            need(ts[0], ("str",), f"{fn}()")
            return "str"
        if fn == "length":
            need(ts[0], ("str", "list"), "length()")
            return "num"
        if fn == "abs":
            need(ts[0], ("num",), "abs()")
            return "num"
        if fn == "list_contains":
            need(ts[0], ("list",), "list_contains()'s first argument")
            if a[1].kind != "lit":
                raise ConditionError("list_contains()'s second argument must be a literal")
            need(ts[1], ("str", "num"), "list_contains()'s second argument")
            return "bool"
        if fn == "coalesce":
            l, r = ts
            if l != "null" and r != "null" and l != r:
                raise ConditionError(f"coalesce() of {l} and {r}")
            return l if l != "null" else r
    raise ConditionError(f"unknown node {k}")  # unreachable for parsed trees


def _sql(node: Node, params: list) -> str:
    k, a = node.kind, node.args
    if k == "lit":
        if node.value is None:
            return "NULL"
        if isinstance(node.value, bool):
            return "TRUE" if node.value else "FALSE"
        params.append(node.value)
        return "?"
    if k == "col":
        return '"' + node.value + '"'  # a name from the column list, [A-Za-z_][A-Za-z0-9_]*
    if k in ("and", "or"):
        return "(" + f" {k.upper()} ".join(_sql(x, params) for x in a) + ")"
    if k == "not":
        return f"(NOT {_sql(a[0], params)})"
    if k == "neg":
        return f"(-{_sql(a[0], params)})"
    if k in ("arith", "cmp"):
        return f"({_sql(a[0], params)} {node.value} {_sql(a[1], params)})"
    if k == "in":
        left = _sql(a[0], params)
        items = ", ".join(_sql(x, params) for x in a[1:])
        return f"({left} {'NOT ' if node.value else ''}IN ({items}))"
    if k == "between":
        left = _sql(a[0], params)
        lo = _sql(a[1], params)
        return f"({left} {'NOT ' if node.value else ''}BETWEEN {lo} AND {_sql(a[2], params)})"
    if k == "like":
        left = _sql(a[0], params)
        return f"({left} {'NOT ' if node.value else ''}LIKE {_sql(a[1], params)})"
    if k == "is":
        neg, what = node.value
        return f"({_sql(a[0], params)} IS {'NOT ' if neg else ''}{what})"
    if k == "func":
        fn = node.value
        if fn == "length":
            fn = "len" if _type(a[0]) == "list" else "length"
        return f"{fn}(" + ", ".join(_sql(x, params) for x in a) + ")"
    raise ConditionError(f"unknown node {k}")


def _depth(node: Node) -> int:
    """The tree's depth, without recursion."""
    deepest, stack = 0, [(node, 1)]
    while stack:
        n, d = stack.pop()
        deepest = max(deepest, d)
        stack.extend((x, d + 1) for x in n.args if isinstance(x, Node))
    return deepest


def parse_condition(text: str, columns: dict[str, str]) -> Node:
    """Parse and type-check `text` as one boolean expression over `columns` ({name: type})."""
    if not isinstance(text, str):
        raise ConditionError(f"a condition must be a string, got {type(text).__name__}")
    node = _Parser(text, columns).parse()
    if _depth(node) > MAX_DEPTH:  # an arithmetic chain nests without parentheses
        raise ConditionError(f"nested deeper than {MAX_DEPTH} levels (a chain of + - * / counts one level a term)")
    t = _type(node)
    if t not in ("bool", "null"):
        raise ConditionError(f"the condition is a {t}, not a boolean expression")
    return node


def compile_condition(text: str, columns: dict[str, str]) -> tuple[str, list]:
    """(DuckDB SQL with `?` placeholders, parameters) of a checked condition."""
    params: list = []
    sql = _sql(parse_condition(text, columns), params)
    return sql, params


def column_types(schema: pa.Schema) -> dict[str, str]:
    """{column: num | str | bool | list} of the columns a condition may use (others left out)."""
    out = {}
    for f in schema:
        t = f.type
        if pa.types.is_integer(t) or pa.types.is_floating(t):
            out[f.name] = "num"
        elif pa.types.is_string(t) or pa.types.is_large_string(t):
            out[f.name] = "str"
        elif pa.types.is_boolean(t):
            out[f.name] = "bool"
        elif (pa.types.is_list(t) or pa.types.is_large_list(t)) and (pa.types.is_string(t.value_type) or pa.types.is_integer(t.value_type)):
            out[f.name] = "list"
    return out


def filter_table(table: pa.Table, text: str) -> tuple[pa.Table, int]:
    """Rows of `table` where the condition holds (NULL counts as false); (kept, dropped)."""
    import duckdb

    sql, params = compile_condition(text, column_types(table.schema))
    con = duckdb.connect()
    try:
        con.register("rows_in", table.append_column("__row", pa.array(range(table.num_rows), pa.int64())))
        keep = [r[0] for r in con.execute(f"SELECT __row FROM rows_in WHERE {sql} ORDER BY __row", params).fetchall()]
    finally:
        con.close()
    return table.take(pa.array(keep, pa.int64())), table.num_rows - len(keep)
