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

# The Python API (seamgpt/api.py, README "Python API"), imported on first use so that
# `import seamgpt` loads no numpy, torch, trimesh or duckdb.
_API = {
    "unwrap": "seamgpt.api",
    "open_index": "seamgpt.api",
    "Index": "seamgpt.api",
    "InferOptions": "infer.inference",
    "Atlas": "infer.inference",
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
