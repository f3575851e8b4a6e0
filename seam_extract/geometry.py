"""Per-triangle geometry every layer shares: normals, areas, signed UV areas.

    python -c "from seamgpt.seam_extract.geometry import *; from seamgpt.seam_extract.procedural import uv_cube; \
m = uv_cube(); print(triangle_areas(m.vertices[m.faces]).sum(), signed_uv_areas(m.corner_uv).sum())"

Functions take stacked triangles, `tri = vertices[faces]`, so that callers with their own
vertex arrays (a remeshed candidate, a chart's UVs, a projected view) use them unchanged.
"""

from __future__ import annotations

import numpy as np


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays: the same operations as np.cross, without its
    ~40 us a call of overhead, which dominates when thousands of tiny charts are measured one
    by one."""
    return np.stack(
        [a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2], a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]],
        axis=1,
    )


def triangle_normals(tri: np.ndarray) -> np.ndarray:
    """(F, 3) normals of `tri (F, 3, 3)`, not normalised: length = twice the triangle's area,
    direction by the right-hand rule over corners 0, 1, 2."""
    return cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])


def triangle_areas(tri: np.ndarray) -> np.ndarray:
    """(F,) areas of `tri (F, 3, 3)`."""
    return 0.5 * np.linalg.norm(triangle_normals(tri), axis=1)


def unit_normals(tri: np.ndarray) -> np.ndarray:
    """(F, 3) unit normals of `tri (F, 3, 3)`; zero for zero-area triangles."""
    n = triangle_normals(tri)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)


def signed_uv_areas(tri_uv: np.ndarray) -> np.ndarray:
    """(F,) float64 signed areas of 2D triangles `tri_uv (F, 3, 2)` (per-corner UVs, or
    `uv[faces]`): positive counter-clockwise, NaN where a corner is NaN."""
    t = np.asarray(tri_uv, np.float64)
    a, b = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    return 0.5 * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
