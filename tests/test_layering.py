"""The import graph between the packages, drawn from the code (every `import` and `from ...
import` anywhere in a module, also inside functions; relative imports resolved), follows the
layering of ../shared/DESIGN.md and has no cycle.

Everything imports as seamgpt.* (issue 26): the folders at the repository root are installed
as seamgpt.<folder> (pyproject's package-dir), seamgpt/ itself is `seamgpt`. Layering (each
package may import the ones it names and, through them, everything below):

    seamgpt.seam_extract              the mesh model, loaders, seams; imports no other package
    seamgpt.filters   -> seam_extract
    seamgpt.tokenizer -> filters      (and so seam_extract)
    seamgpt.pipeline  -> tokenizer
    seamgpt.train     -> tokenizer
    seamgpt.infer     -> train, seam_extract  (inside it: backend <- outputs <- the commands)
    seamgpt           -> pipeline, infer  (the top-level CLI and API: every package)

The old top-level names (seam_extract, filters, tokenizer, pipeline, train, infer) are imported
nowhere: not by the packages, bench/ or tests/, not in code run from a string.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TOP = "seamgpt"
# the folders installed as seamgpt.<folder>; their bare names are the old ones, imported nowhere
OLD_NAMES = ("seam_extract", "filters", "tokenizer", "pipeline", "train", "infer")

# DESIGN.md: seam_extract <- filters <- tokenizer <- pipeline; tokenizer <- train <- infer;
# infer also uses seam_extract. seamgpt is the console script and the API over all of them.
LAYERS: dict[str, tuple[str, ...]] = {
    "seamgpt.seam_extract": (),
    "seamgpt.filters": ("seamgpt.seam_extract",),
    "seamgpt.tokenizer": ("seamgpt.filters",),
    "seamgpt.pipeline": ("seamgpt.tokenizer",),
    "seamgpt.train": ("seamgpt.tokenizer",),
    "seamgpt.infer": ("seamgpt.train", "seamgpt.seam_extract"),
    "seamgpt": ("seamgpt.pipeline", "seamgpt.infer"),
}


def package_name(folder: str) -> str:
    """A folder at the root -> its import name: seamgpt/ is seamgpt, any other is seamgpt.<folder>."""
    return TOP if folder == TOP else f"{TOP}.{folder}"


def packages(root: Path) -> list[str]:
    """The import names of the packages at `root` (folders with an __init__.py)."""
    return sorted(package_name(p.name) for p in root.iterdir() if (p / "__init__.py").is_file())


def module_name(root: Path, path: Path) -> str:
    """root/train/model/x.py -> seamgpt.train.model.x; an __init__.py is its package."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join([package_name(parts[0]), *parts[1:]])


def imported_names(tree: ast.AST, module: str, is_package: bool):
    """(node, full dotted name) for every import in `tree`, relative ones resolved against
    `module`; `from seamgpt import x` gives seamgpt.x (x may be a package: a layer)."""
    here = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level - 1 < len(base) else []
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name == TOP:
                for a in node.names:
                    yield node, f"{TOP}.{a.name}"
            else:
                yield node, name


def layer_of(name: str, pkgs: set[str]) -> str | None:
    """The package (layer) an imported dotted name belongs to, or None for anything else."""
    parts = name.split(".")
    if parts[0] != TOP:
        return None
    if len(parts) > 1 and f"{TOP}.{parts[1]}" in pkgs:
        return f"{TOP}.{parts[1]}"
    return TOP if TOP in pkgs else None


def import_graph(root: Path) -> dict[str, dict[str, list[str]]]:
    """{package: {imported package: ["file:line", ...]}} over every .py file of each package."""
    folders = sorted(p.name for p in root.iterdir() if (p / "__init__.py").is_file())
    pkgs = {package_name(f) for f in folders}
    graph: dict[str, dict[str, list[str]]] = {p: {} for p in pkgs}
    for folder in folders:
        pkg = package_name(folder)
        for path in sorted((root / folder).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for node, name in imported_names(tree, module_name(root, path), path.name == "__init__.py"):
                dep = layer_of(name, pkgs)
                if dep is not None and dep != pkg:
                    where = f"{path.relative_to(root)}:{node.lineno}"
                    graph[pkg].setdefault(dep, []).append(where)
    return graph


# an import statement of an old name inside a string (code handed to `python -c` or a child)
_OLD = "(" + "|".join(OLD_NAMES) + r")(?:\.\w+)*"
_OLD_IN_STRING = re.compile(r"(?:^|[\s;\"'(])(?:from\s+" + _OLD + r"\s+import\b|import\s+" + _OLD + r"(?=\s|$|[,;]))")


def python_files(root: Path) -> list[Path]:
    skip = {"build", "dist", "__pycache__", "seamgpt_out"}
    return sorted(p for p in root.rglob("*.py") if not any(part.startswith(".") or part in skip or
                                                              part.endswith(".egg-info")
                                                              for part in p.relative_to(root).parts[:-1]))


def old_imports(root: Path, skip: tuple[Path, ...] = ()) -> list[str]:
    """One line per import of an old bare name (`import train.generate`, `from infer import x`)
    in any .py file under `root`, statements and code in strings alike; files in `skip` have
    only their statements checked."""
    bad = []
    for path in python_files(root):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        rel = path.relative_to(root)
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            elif isinstance(node, ast.Constant) and isinstance(node.value, str) and path not in skip:
                names = [m.group(1) or m.group(2) for m in _OLD_IN_STRING.finditer(node.value)]
            for name in names:
                if name.split(".")[0] in OLD_NAMES:
                    bad.append(f"{rel}:{node.lineno} imports {name}")
    return bad


def allowed_below(layers: dict[str, tuple[str, ...]]) -> dict[str, set[str]]:
    """Transitive closure of `layers`: every package a package may import."""
    out: dict[str, set[str]] = {}

    def below(p: str, seen: tuple[str, ...] = ()) -> set[str]:
        if p in out:
            return out[p]
        if p in seen:
            raise ValueError(f"the layering itself has a cycle through {p}")
        acc: set[str] = set()
        for q in layers[p]:
            acc |= {q} | below(q, seen + (p,))
        out[p] = acc
        return acc

    for p in layers:
        below(p)
    return out


def layering_violations(graph: dict[str, dict[str, list[str]]], layers: dict[str, tuple[str, ...]]) -> list[str]:
    """One line per import that runs against `layers`, naming the file and line."""
    allowed = allowed_below(layers)
    bad = []
    for pkg, deps in sorted(graph.items()):
        if pkg not in layers:
            bad.append(f"{pkg}: a package with no place in the layering")
            continue
        for dep, where in sorted(deps.items()):
            if dep not in allowed[pkg]:
                bad.append(f"{pkg} imports {dep} ({', '.join(where)})")
    return bad


def find_cycle(graph: dict[str, dict[str, list[str]]]) -> list[str] | None:
    """A cycle of packages as [a, b, ..., a], or None."""
    state: dict[str, int] = {}  # 1 on the stack, 2 done

    def visit(p: str, stack: list[str]) -> list[str] | None:
        state[p] = 1
        for q in sorted(graph.get(p, {})):
            if state.get(q) == 1:
                return stack[stack.index(q):] + [q]
            if q not in state:
                found = visit(q, stack + [q])
                if found:
                    return found
        state[p] = 2
        return None

    for p in sorted(graph):
        if p not in state:
            found = visit(p, [p])
            if found:
                return found
    return None


def test_every_package_has_a_layer():
    assert set(packages(REPO)) == set(LAYERS)


def test_imports_follow_the_layering():
    assert layering_violations(import_graph(REPO), LAYERS) == []


def test_no_cycle_between_packages():
    assert find_cycle(import_graph(REPO)) is None


def test_only_the_top_level_cli_imports_seamgpt():
    graph = import_graph(REPO)
    assert sorted(p for p, deps in graph.items() if TOP in deps) == []


def test_nothing_imports_the_old_top_level_names():
    # this file's own fixtures are strings with old names in them: only its statements count
    assert old_imports(REPO, skip=(Path(__file__).resolve(),)) == []


# inside infer: the back end imports nothing else of infer, the outputs only the back end
INFER_LAYERS: dict[str, tuple[str, ...]] = {
    "seamgpt.infer.backend": ("seamgpt.infer.backend",),
    "seamgpt.infer.outputs": ("seamgpt.infer.outputs", "seamgpt.infer.backend"),
}


def test_infer_backend_and_outputs_import_only_below_them():
    bad = []
    for sub, ok in INFER_LAYERS.items():
        for path in sorted(REPO.joinpath(*sub.split(".")[1:]).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for node, name in imported_names(tree, module_name(REPO, path), path.name == "__init__.py"):
                if name.split(".")[:2] == [TOP, "infer"] and not any(name == o or name.startswith(o + ".") for o in ok):
                    bad.append(f"{path.relative_to(REPO)}:{node.lineno} imports {name}")
    assert bad == []


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for name in LAYERS:
        folder = tmp_path / (name.partition(".")[2] or name)
        folder.mkdir()
        (folder / "__init__.py").write_text("")
    for rel, text in files.items():
        (tmp_path / rel).write_text(text)
    return tmp_path


@pytest.mark.parametrize("rel, text, culprit", [
    ("seam_extract/cli.py", "def f():\n    from seamgpt.tokenizer.tokens import encode\n",
     "seamgpt.seam_extract imports seamgpt.tokenizer (seam_extract/cli.py:2)"),
    ("train/cli.py", "from seamgpt.cli import CLIError\n", "seamgpt.train imports seamgpt (train/cli.py:1)"),
    ("train/cli.py", "import seamgpt\n", "seamgpt.train imports seamgpt (train/cli.py:1)"),
    ("filters/geometry.py", "import seamgpt.pipeline.shards as s\n", "seamgpt.filters imports seamgpt.pipeline (filters/geometry.py:1)"),
    ("train/data.py", "from seamgpt.pipeline import shards\n", "seamgpt.train imports seamgpt.pipeline (train/data.py:1)"),
    ("train/data.py", "from seamgpt import pipeline\n", "seamgpt.train imports seamgpt.pipeline (train/data.py:1)"),
    ("filters/geometry.py", "from ..pipeline import shards\n", "seamgpt.filters imports seamgpt.pipeline (filters/geometry.py:1)"),
    ("seam_extract/io.py", "from .. import cli\n", "seamgpt.seam_extract imports seamgpt (seam_extract/io.py:1)"),
])
def test_a_wrong_way_import_is_caught(tmp_path, rel, text, culprit):
    root = _tree(tmp_path, {rel: text, "infer/ok.py": "from seamgpt.train import x\nfrom seamgpt.seam_extract import y\n"
                                                      "from . import z\nfrom .sources import w\nfrom seamgpt import train\n"})
    assert layering_violations(import_graph(root), LAYERS) == [culprit]


def test_a_cycle_is_caught(tmp_path):
    root = _tree(tmp_path, {"filters/a.py": "import seamgpt.tokenizer\n", "tokenizer/b.py": "import seamgpt.filters.a\n"})
    assert find_cycle(import_graph(root)) in (["seamgpt.filters", "seamgpt.tokenizer", "seamgpt.filters"],
                                              ["seamgpt.tokenizer", "seamgpt.filters", "seamgpt.tokenizer"])
    (tmp_path / "tokenizer" / "b.py").write_text("import seamgpt.seam_extract\n")
    assert find_cycle(import_graph(root)) is None


def test_a_package_outside_the_layering_is_caught(tmp_path):
    root = _tree(tmp_path, {})
    (root / "extra").mkdir()
    (root / "extra" / "__init__.py").write_text("import seamgpt.infer\n")
    assert layering_violations(import_graph(root), LAYERS) == ["seamgpt.extra: a package with no place in the layering"]


@pytest.mark.parametrize("rel, text, culprit", [
    ("infer/old.py", "import train.generate\n", "infer/old.py:1 imports train.generate"),
    ("infer/old.py", "import train\n", "infer/old.py:1 imports train"),
    ("pipeline/old.py", "def f():\n    from tokenizer.tokens import encode\n", "pipeline/old.py:2 imports tokenizer.tokens"),
    ("seamgpt/old.py", "from infer import sources\n", "seamgpt/old.py:1 imports infer"),
    ("seamgpt/old.py", "import numpy, seam_extract.io as io\n", "seamgpt/old.py:1 imports seam_extract.io"),
    ("tests/test_x.py", "import filters\n", "tests/test_x.py:1 imports filters"),
    ("bench/b.py", "CODE = 'import infer.backend.unwrap as U\\nU.unwrap'\n", "bench/b.py:1 imports infer"),
    ("bench/b.py", "CODE = \"x = 1; from pipeline.spec import load_spec\"\n", "bench/b.py:1 imports pipeline"),
])
def test_an_old_top_level_import_is_caught(tmp_path, rel, text, culprit):
    root = _tree(tmp_path, {})
    for folder in ("tests", "bench"):
        (root / folder).mkdir()
    ok = ("import seamgpt.train.generate\nfrom seamgpt import tokenizer\nfrom seamgpt.infer import sources\n"
          "from . import train\nNAMES = ['train', 'infer.py', 'pipeline']\nCMD = ['seamgpt', 'train', '--help']\n"
          "HELP = 'see train/generate.py; python -m seamgpt.infer.inference; seams from train to infer'\n")
    (root / "infer" / "ok.py").write_text(ok)
    (root / rel).write_text(text)
    assert old_imports(root) == [culprit]
