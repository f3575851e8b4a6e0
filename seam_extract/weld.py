"""Welding coincident positions while keeping per-corner UVs."""

from __future__ import annotations

import numpy as np

from seamgpt.seam_extract.geometry import triangle_normals
from seamgpt.seam_extract.mesh import Mesh


def weld_positions(positions: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge positions closer than about `tol` (absolute) onto one vertex.

    positions : (N, 3) float64
    returns (vertices (V, 3) float64, index (N,) int64) with vertices[index] ~ positions.
    Positions are snapped to a grid of pitch `tol`; the first position of each cell is kept, so
    the welded vertices are input positions, not cell centres.
    """
    p = np.asarray(positions, dtype=np.float64)
    if len(p) == 0:
        return p.reshape(0, 3), np.zeros(0, np.int64)
    if tol > 0:
        grid = np.round(p / tol).astype(np.int64)
    else:
        # exact welding: compare bit patterns (+ 0.0 turns -0.0 into 0.0)
        grid = np.ascontiguousarray(p + 0.0).view(np.int64).reshape(-1, 3)
    order = np.lexsort((grid[:, 2], grid[:, 1], grid[:, 0]))
    g = grid[order]
    new = np.ones(len(g), dtype=bool)
    new[1:] = np.any(g[1:] != g[:-1], axis=1)
    cell = np.cumsum(new) - 1  # cell id per sorted position
    index = np.empty(len(p), np.int64)
    index[order] = cell
    first = order[new]  # first (in sort order) input position of each cell
    return p[first], index


def weld_mesh(
    positions: np.ndarray,
    faces: np.ndarray,
    corner_uv: np.ndarray | None,
    *,
    weld_tol: float = 1e-8,
    source: str = "",
    stats: dict | None = None,
    face_part: np.ndarray | None = None,
    drop_degenerate: bool = True,
) -> Mesh:
    """Build a welded Mesh from raw (unwelded) arrays.

    positions : (N, 3) float64       raw vertex positions (UV-split copies allowed)
    faces     : (F, 3) int64         indices into positions
    corner_uv : (F, 3, 2) float32 | None
    face_part : (F,) int | None      input geometry of each face
    weld_tol  : tolerance relative to the bounding-box diagonal
    Faces that become degenerate (a repeated vertex after welding, or zero area) are dropped
    (unless drop_degenerate is False) and counted in stats["degenerate_faces"].
    """
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    stats = dict(stats or {})
    stats.setdefault("raw_vertices", int(len(p)))
    stats.setdefault("raw_faces", int(len(f)))
    if len(f) and (f.min() < 0 or f.max() >= len(p)):
        raise ValueError(f"{source or 'mesh'}: face indices out of range [0, {len(p)})")
    # only positions referenced by faces take part (unreferenced vertices are dropped)
    used = np.unique(f) if len(f) else np.zeros(0, np.int64)
    diag = float(np.linalg.norm(p[used].max(0) - p[used].min(0))) if len(used) else 0.0
    vertices, index = weld_positions(p[used], weld_tol * diag)
    remap = np.full(len(p), -1, np.int64)
    remap[used] = index
    wf = remap[f]
    tri = vertices[wf]
    area2 = np.linalg.norm(triangle_normals(tri), axis=1)
    repeated = (wf[:, 0] == wf[:, 1]) | (wf[:, 1] == wf[:, 2]) | (wf[:, 2] == wf[:, 0])
    degenerate = repeated | (area2 <= 0)
    stats["degenerate_faces"] = int(degenerate.sum()) + int(stats.get("degenerate_faces", 0))
    if not drop_degenerate:
        degenerate = np.zeros(len(wf), bool)
    keep = ~degenerate
    wf = wf[keep]
    uv = None if corner_uv is None else np.asarray(corner_uv, dtype=np.float32).reshape(-1, 3, 2)[keep]
    part = None if face_part is None else np.asarray(face_part).reshape(-1)[keep]
    # drop vertices no longer referenced after removing degenerate faces
    if len(wf):
        alive = np.unique(wf)
        if len(alive) != len(vertices):
            re = np.full(len(vertices), -1, np.int64)
            re[alive] = np.arange(len(alive))
            vertices, wf = vertices[alive], re[wf]
    else:
        vertices = vertices[:0]
    return Mesh(vertices=vertices, faces=wf, corner_uv=uv, source=source, stats=stats, face_part=part)
