"""The import graph between the top-level packages, drawn from the code (every `import` and
`from ... import` anywhere in a module, also inside functions), follows the layering of
../shared/DESIGN.md and has no cycle.

Layering (each package may import the ones it names and, through them, everything below):

    seam_extract                      the mesh model, loaders, seams; imports no other package
    filters       -> seam_extract
    tokenizer     -> filters          (and so seam_extract)
    pipeline      -> tokenizer
    train         -> tokenizer
    infer         -> train, seam_extract  (inside it: backend <- outputs <- the commands)
    seamgpt       -> pipeline, infer  (the top-level CLI: every package)
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# DESIGN.md: seam_extract <- filters <- tokenizer <- pipeline; tokenizer <- train <- infer;
# infer also uses seam_extract. seamgpt is the console script over all of them.
LAYERS: dict[str, tuple[str, ...]] = {
    "seam_extract": (),
    "filters": ("seam_extract",),
    "tokenizer": ("filters",),
    "pipeline": ("tokenizer",),
    "train": ("tokenizer",),
    "infer": ("train", "seam_extract"),
    "seamgpt": ("pipeline", "infer"),
}


def packages(root: Path) -> list[str]:
    return sorted(p.name for p in root.iterdir() if (p / "__init__.py").is_file())


def import_graph(root: Path) -> dict[str, dict[str, list[str]]]:
    """{package: {imported package: ["file:line", ...]}} over every .py file of each package."""
    pkgs = set(packages(root))
    graph: dict[str, dict[str, list[str]]] = {p: {} for p in pkgs}
    for pkg in pkgs:
        for path in sorted((root / pkg).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue  # relative imports stay inside their package
                for name in names:
                    top = name.split(".")[0]
                    if top in pkgs and top != pkg:
                        where = f"{path.relative_to(root)}:{node.lineno}"
                        graph[pkg].setdefault(top, []).append(where)
    return graph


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
    assert sorted(p for p, deps in graph.items() if "seamgpt" in deps) == []


# inside infer: the back end imports nothing else of infer, the outputs only the back end
INFER_LAYERS: dict[str, tuple[str, ...]] = {
    "infer.backend": ("infer.backend",),
    "infer.outputs": ("infer.outputs", "infer.backend"),
}


def test_infer_backend_and_outputs_import_only_below_them():
    bad = []
    for sub, ok in INFER_LAYERS.items():
        for path in sorted(REPO.joinpath(*sub.split(".")).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    if name.split(".")[0] == "infer" and not any(name == o or name.startswith(o + ".") for o in ok):
                        bad.append(f"{path.relative_to(REPO)}:{node.lineno} imports {name}")
    assert bad == []


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for name in LAYERS:
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text("")
    for rel, text in files.items():
        (tmp_path / rel).write_text(text)
    return tmp_path


@pytest.mark.parametrize("rel, text, culprit", [
    ("seam_extract/cli.py", "def f():\n    from tokenizer.tokens import encode\n", "seam_extract imports tokenizer (seam_extract/cli.py:2)"),
    ("train/cli.py", "from seamgpt.cli import CLIError\n", "train imports seamgpt (train/cli.py:1)"),
    ("filters/geometry.py", "import pipeline.shards as s\n", "filters imports pipeline (filters/geometry.py:1)"),
    ("train/data.py", "from pipeline import shards\n", "train imports pipeline (train/data.py:1)"),
])
def test_a_wrong_way_import_is_caught(tmp_path, rel, text, culprit):
    root = _tree(tmp_path, {rel: text, "infer/ok.py": "from train import x\nfrom seam_extract import y\nfrom . import z\n"})
    assert layering_violations(import_graph(root), LAYERS) == [culprit]


def test_a_cycle_is_caught(tmp_path):
    root = _tree(tmp_path, {"filters/a.py": "import tokenizer\n", "tokenizer/b.py": "import filters.a\n"})
    assert find_cycle(import_graph(root)) in (["filters", "tokenizer", "filters"], ["tokenizer", "filters", "tokenizer"])
    (tmp_path / "tokenizer" / "b.py").write_text("import seam_extract\n")
    assert find_cycle(import_graph(root)) is None


def test_a_package_outside_the_layering_is_caught(tmp_path):
    root = _tree(tmp_path, {})
    (root / "extra").mkdir()
    (root / "extra" / "__init__.py").write_text("import infer\n")
    assert layering_violations(import_graph(root), LAYERS) == ["extra: a package with no place in the layering"]
