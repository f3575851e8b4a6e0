"""seamgpt: learned UV seam cutting (a reproduction of *SeamGPT: Auto-Regressive Surface Cutting*).

Glossary (the one place these words are pinned; the rest of the code uses them as defined here):

seam edge
    An interior mesh edge, after welding coincident positions, whose two faces disagree on the
    UV of either endpoint. On a non-manifold edge, any disagreeing pair of faces makes it a
    seam. Open mesh boundaries are not seams.
island
    A connected set of faces joined across edges where both endpoints agree in position and UV
    (i.e. across non-seam edges). Ground truth comes from the artist's UVs.
chart
    A connected set of faces joined across uncut edges, after cutting along the cut set (the
    snapped seams plus the back end's extra cuts, infer/backend/__init__.py). Every chart handed to a
    flattener is a topological disk: Euler characteristic 1, one boundary loop (`infer.backend.disk`).
segment
    One seam edge written as a 3D line segment; the model's unit of output (6 coordinate tokens).
R
    Number of seam segments divided by number of mesh vertices: the length control.
"""

__version__ = "0.1.0"

# One import namespace (issue 26): the code imports as seamgpt.seam_extract, seamgpt.filters,
# seamgpt.tokenizer, seamgpt.pipeline, seamgpt.train and seamgpt.infer, so a train.py (or
# infer.py, pipeline.py, ...) in the working folder shadows nothing. Those folders stay at the
# repository root, beside this one. Installed, pyproject's package-dir maps them: a wheel copies
# them into site-packages/seamgpt/, and `pip install -e .` adds a finder that maps each
# seamgpt.NAME onto its folder. In a source checkout (the repository root holds pyproject.toml
# and the folders) the root is also put on this package's __path__, so that seamgpt.NAME is the
# folder beside this seamgpt/, always: with PYTHONPATH=checkout and no install, and where the
# environment's editable install is another checkout (a worktree: without this, seamgpt would
# come from the current folder and seamgpt.train from the other checkout). What that also does,
# in a checkout only: the root's other folders (bench, tests, docs) import as namespace
# packages seamgpt.bench and so on; nothing imports them so. An installed seamgpt never has
# pyproject.toml beside its folder and is left as it is.
_SUBPACKAGES = ("seam_extract", "filters", "tokenizer", "pipeline", "train", "infer")


def _checkout_root() -> str | None:
    import os

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if os.path.isfile(os.path.join(root, "pyproject.toml")) and all(
            os.path.isfile(os.path.join(root, name, "__init__.py")) for name in _SUBPACKAGES):
        return root
    return None


if (_root := _checkout_root()) is not None and _root not in __path__:
    __path__.append(_root)
del _root

# The Python API (seamgpt/api.py, README "Python API"), imported on first use so that
# `import seamgpt` loads no numpy, torch, trimesh or duckdb.
_API = {
    "unwrap": "seamgpt.api",
    "open_index": "seamgpt.api",
    "Index": "seamgpt.api",
    "InferOptions": "seamgpt.infer.inference",
    "Atlas": "seamgpt.infer.inference",
}
__all__ = ["__version__", *_API]


def __getattr__(name: str):
    if name in _API:
        import importlib

        value = getattr(importlib.import_module(_API[name]), name)
        globals()[name] = value  # looked up once
        return value
    raise AttributeError(f"module 'seamgpt' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
