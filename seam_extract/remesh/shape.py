"""Shape-only decimation for meshes with no seams to keep (the model source's copy of a big
mesh, a scan): vertex clustering, then fast-simplification's quadric collapse."""

from __future__ import annotations

import math

import numpy as np

from seamgpt.seam_extract.geometry import cross
from seamgpt.seam_extract.mesh import Mesh

SIMPLIFY_DIAGONAL = 100.0  # bbox diagonal the shape-only simplifier works at (see simplify_shape)
# simplify_shape vertex-clusters meshes over SIMPLIFY_CLUSTER_OVER x target to about
# SIMPLIFY_CLUSTER_FACES x target before the quadric collapse: 4-10x less CPU time to 20K faces
# than the collapse alone; the sampled Hausdorff distance at 8x was 1.4x the collapse's alone on
# the 1M-face torus, 1.2x on armadillo and 1.7x on lucy subdivided to 1.4M / 1.6M faces (0.0014 /
# 0.0019 of the diagonal; bench/bench_remesh.py --shape-only --subdivided)
SIMPLIFY_CLUSTER_FACES = 8
SIMPLIFY_CLUSTER_OVER = 16


def _morton_codes(q: np.ndarray) -> np.ndarray:
    """(N,) uint64 Z-order codes of `q (N, 3) int64` cell coordinates in [0, 2^21)."""
    out = np.zeros(len(q), np.uint64)
    for axis in range(3):
        x = q[:, axis].astype(np.uint64) & np.uint64(0x1FFFFF)
        for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                            (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
            x = (x | (x << np.uint64(shift))) & np.uint64(mask)
        out |= x << np.uint64(axis)
    return out


def _cluster_vertices(v: np.ndarray, f: np.ndarray, n_cells: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering on a grid sized so that about `n_cells` cells hold surface: every vertex
    moves to the mean of its cell, faces that lose a corner are dropped.
    Cells are numbered in Z order, so faces that are near in space are near in memory.

    v : (V, 3) float64, f : (F, 3) int64 -> (C, 3) float64, (F', 3) int64
    """
    # the surface area from every k-th face: the full sum costs as much as the clustering (1 s on
    # 1.6M faces whose vertices are scattered in memory), and the cell size only needs its scale
    step = max(1, len(f) // 65536)
    fs = f[::step]
    area = 0.5 * np.linalg.norm(cross(v[fs[:, 1]] - v[fs[:, 0]], v[fs[:, 2]] - v[fs[:, 0]]), axis=1).sum() * len(f) / len(fs)
    lo = v.min(0)
    cell = max(math.sqrt(area / n_cells), float((v.max(0) - lo).max()) / (2**21 - 1), 1e-300)
    code = _morton_codes(((v - lo) / cell).astype(np.int64))
    _, inv, count = np.unique(code, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    mean = np.stack([np.bincount(inv, v[:, k], len(count)) for k in range(3)], 1) / count[:, None]
    g = inv[f]
    # faces repeated on the same three cells stay: dropping one of a pair leaves open borders,
    # which the collapse may not cross (lucy at 1.6M faces then stalls at 22.8K for 20K)
    return mean, g[(g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 2] != g[:, 0])]


def simplify_shape(mesh: Mesh, target_faces: int) -> Mesh:
    """Decimate a mesh that has no seams to keep (fast-simplification's quadric collapse).

    For the model source's copy of a big mesh, or a scan: vertices move to their quadric
    optimum, UVs and parts are dropped, nothing about islands or boundaries is promised.
    Meshes over SIMPLIFY_CLUSTER_OVER x target_faces are first vertex-clustered to about
    SIMPLIFY_CLUSTER_FACES x target_faces (a numpy pass, a fraction of the quadric collapse's
    time per face), and faces go to the collapse in spatial order (see below).
    Returns a new Mesh with stats remesh_faces_before / remesh_faces_after / remesh_backend
    (and remesh_clustered_faces where the clustering ran).
    """
    import fast_simplification

    if target_faces < 1:
        raise ValueError(f"{mesh.source or 'mesh'}: target_faces must be >= 1, got {target_faces}")
    stats = dict(mesh.stats)
    stats.update(remesh_faces_before=mesh.n_faces, remesh_vertices_before=mesh.n_vertices,
                 remesh_backend="fast-simplification")
    if mesh.n_faces <= target_faces:
        stats["remesh_faces_after"] = mesh.n_faces
        return mesh.with_(corner_uv=None, face_part=None, stats=stats)
    # its collapse thresholds are absolute (1e-9 (i+3)^agg on unweighted squared plane distances):
    # on a small model every edge passes the first threshold, collapses go in index order and
    # stall above the target (1M-face torus of diagonal 1.4: 25K faces left for a 20K target).
    # A fixed size makes the schedule pick low-error edges first on every mesh.
    center = 0.5 * (mesh.vertices.min(0) + mesh.vertices.max(0))
    scale = SIMPLIFY_DIAGONAL / max(mesh.bbox_diagonal, 1e-300)
    v, f = (mesh.vertices - center) * scale, mesh.faces
    if mesh.n_faces > SIMPLIFY_CLUSTER_OVER * target_faces:
        v, f = _cluster_vertices(v, f, 0.5 * SIMPLIFY_CLUSTER_FACES * target_faces)  # ~2 faces per vertex
        stats["remesh_clustered_faces"] = len(f)
    if len(f) > target_faces:
        # the collapse walks faces in index order and reads their vertices: in a scan's own order
        # (or a subdivided mesh's) that is a cache miss per face, 2.5x the time on a 1.4M-face
        # armadillo; sorted by their first vertex (Z order after clustering) it stays local
        f = f[np.argsort(f.min(1), kind="stable")]
        p, f = fast_simplification.simplify(v, f.astype(np.int32), target_count=target_faces)
        p, f = np.asarray(p, np.float64), np.asarray(f, np.int64)
    else:
        p = v
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]
    used, inv = np.unique(f.reshape(-1), return_inverse=True)
    stats["remesh_faces_after"] = len(f)
    return Mesh(vertices=p[used] / scale + center, faces=inv.reshape(-1, 3), source=mesh.source, stats=stats)
