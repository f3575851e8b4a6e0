"""How far a decimated surface lies from the original: points sampled by area and the
two-sided sampled Hausdorff distance (the tests' and `bench/bench_remesh.py`'s check)."""

from __future__ import annotations

import numpy as np

from seamgpt.seam_extract.mesh import Mesh


def sample_surface(mesh: Mesh, n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) float64 points uniform by area on `mesh` (fixed seed: the same points every run)."""
    rng = np.random.default_rng(seed)
    area = mesh.face_areas
    if not len(area) or area.sum() <= 0:
        raise ValueError(f"{mesh.source or 'mesh'}: no surface to sample")
    face = rng.choice(len(area), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    w = np.stack([1 - s, s * (1 - r2), s * r2], 1)  # (n, 3) barycentric
    return np.einsum("nk,nkd->nd", w, mesh.vertices[mesh.faces[face]])


def surface_distance(a: Mesh, b: Mesh, n_samples: int = 20_000, seed: int = 0) -> dict:
    """Two-sided sampled Hausdorff distance between two surfaces, as fractions of a's bbox
    diagonal: a_to_b is the largest distance from points sampled on a to b's surface (exact
    closest point on b's triangles, libigl's AABB tree), b_to_a the reverse; means beside them."""
    import igl

    diag = a.bbox_diagonal or 1.0
    out = {}
    for name, src, dst in (("a_to_b", a, b), ("b_to_a", b, a)):
        p = sample_surface(src, n_samples, seed)
        d2 = igl.point_mesh_squared_distance(p, dst.vertices, dst.faces)[0]
        d = np.sqrt(np.maximum(d2, 0.0)) / diag
        out[name] = float(d.max())
        out[name + "_mean"] = float(d.mean())
    out["hausdorff"] = max(out["a_to_b"], out["b_to_a"])
    return out
