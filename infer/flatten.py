"""Flattening one disk chart into the plane, without flips.

Methods (`FlattenConfig.method`):
    slim    symmetric Dirichlet energy minimised by libigl's SLIM, from a harmonic start
            (cotangent weights, boundary on a circle by arc length); the default
    arap    SLIM with the ARAP energy, same start
    lscm    libigl's least-squares conformal map (two boundary vertices pinned)
    blender Blender's MINIMUM_STRETCH unwrap, see `infer.blender` (whole mesh, separate process)

Whatever the method, a result with a NaN or a flipped face is replaced by the next start in
the chain (harmonic -> Tutte, which is injective on a disk with a convex boundary); if even
that flips, `flatten_chart` returns None and the caller splits the chart.

    python -c "from infer.flatten import *; from seam_extract.procedural import uv_sphere; \
m = uv_sphere(); print(signed_areas(flatten_chart(m.vertices[:0], m.faces[:0]) if False else None))"
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

METHODS = ("slim", "arap", "lscm", "blender")


@dataclass(frozen=True)
class FlattenConfig:
    method: str = "slim"
    iterations: int = 12  # SLIM iterations; 10-20 is where the energy stops moving on typical charts
    init: str = "harmonic"  # harmonic | lscm

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"flattener must be one of {METHODS}, got {self.method!r}")
        if self.init not in ("harmonic", "lscm"):
            raise ValueError(f"init must be harmonic or lscm, got {self.init!r}")
        if not (0 <= self.iterations <= 1000):
            raise ValueError(f"iterations must be in [0, 1000], got {self.iterations}")

    def to_dict(self) -> dict:
        return asdict(self)


def signed_areas(uv: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F,) float64 signed UV area of each face; uv : (n, 2), faces : (F, 3) int64."""
    t = np.asarray(uv, np.float64)[faces]
    a = t[:, 1] - t[:, 0]
    b = t[:, 2] - t[:, 0]
    return 0.5 * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])


def is_valid(uv: np.ndarray | None, faces: np.ndarray) -> bool:
    """Finite and every face strictly positively oriented."""
    return uv is not None and bool(np.isfinite(uv).all()) and bool((signed_areas(uv, faces) > 0).all())


def _orient_and_scale(uv: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Mirror a map that came out clockwise and scale it to the chart's 3D area."""
    a = signed_areas(uv, faces)
    if a.sum() < 0:
        uv = uv * np.array([-1.0, 1.0])
        a = -a
    tri = vertices[faces]
    area3 = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    total = np.abs(a).sum()
    if total > 0 and area3 > 0:
        uv = (uv - uv.mean(0)) * np.sqrt(area3 / total)
    return uv


def _boundary_loop(faces: np.ndarray) -> np.ndarray:
    import igl

    return np.asarray(igl.boundary_loop(np.ascontiguousarray(faces, np.int64)), np.int64)


def _circle(vertices: np.ndarray, loop: np.ndarray) -> np.ndarray:
    """(b, 2) boundary positions on the unit circle, spaced by 3D arc length."""
    seg = np.linalg.norm(vertices[np.roll(loop, -1)] - vertices[loop], axis=1)
    total = seg.sum()
    t = np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / total if total > 0 else np.arange(len(loop)) / len(loop)
    ang = 2 * np.pi * t
    return np.stack([np.cos(ang), np.sin(ang)], axis=1)


def _tutte(vertices: np.ndarray, faces: np.ndarray, loop: np.ndarray, bc: np.ndarray) -> np.ndarray:
    """Uniform-weight (Tutte) embedding: injective for a disk on a convex boundary."""
    n = len(vertices)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    adj = (adj + adj.T).tocsr()
    adj.data[:] = 1.0
    lap = sp.diags(np.asarray(adj.sum(1)).ravel()) - adj
    uv = np.zeros((n, 2))
    uv[loop] = bc
    free = np.setdiff1d(np.arange(n), loop)
    if len(free):
        lap = lap.tocsr()
        a = lap[free][:, free].tocsc()
        rhs = -lap[free][:, loop] @ bc
        sol = spsolve(a, rhs)
        uv[free] = np.asarray(sol).reshape(len(free), 2)
    return uv


def _harmonic(vertices: np.ndarray, faces: np.ndarray, loop: np.ndarray, bc: np.ndarray) -> np.ndarray:
    import igl

    if len(loop) == len(vertices):
        out = np.zeros((len(vertices), 2))
        out[loop] = bc
        return out
    return np.asarray(
        igl.harmonic(np.ascontiguousarray(vertices), np.ascontiguousarray(faces), loop, bc, 1), np.float64
    )


def _lscm(vertices: np.ndarray, faces: np.ndarray, loop: np.ndarray) -> np.ndarray:
    import igl

    # pin two boundary vertices far apart, at their 3D distance
    d = np.linalg.norm(vertices[loop] - vertices[loop[0]], axis=1)
    j = int(np.argmax(d))
    b = np.array([loop[0], loop[j]], np.int64)
    bc = np.array([[0.0, 0.0], [max(d[j], 1e-9), 0.0]])
    uv, _ = igl.lscm(np.ascontiguousarray(vertices), np.ascontiguousarray(faces), b, bc)
    return np.asarray(uv, np.float64)


def _slim(vertices: np.ndarray, faces: np.ndarray, uv0: np.ndarray, iterations: int, energy: str) -> np.ndarray:
    import igl

    data = igl.slim_precompute(
        np.asfortranarray(vertices, np.float64),
        np.asfortranarray(faces, np.int32),
        np.asfortranarray(uv0, np.float64),
        getattr(igl.MappingEnergyType, energy),
        np.zeros(0, np.int32),
        np.zeros((0, 2), np.float64),
        0.0,
    )
    return np.asarray(igl.slim_solve(data, iterations), np.float64)[:, :2]


def _single_triangle(vertices: np.ndarray) -> np.ndarray:
    e1 = vertices[1] - vertices[0]
    e2 = vertices[2] - vertices[0]
    l1 = np.linalg.norm(e1)
    x = e1 / l1 if l1 > 0 else np.array([1.0, 0.0, 0.0])
    px = float(e2 @ x)
    py = float(np.linalg.norm(e2 - px * x))
    return np.array([[0.0, 0.0], [l1, 0.0], [px, py]])


def flatten_chart(vertices: np.ndarray, faces: np.ndarray, config: FlattenConfig = FlattenConfig()) -> np.ndarray | None:
    """UVs for one disk chart, or None when no start in the chain is flip-free.

    vertices : (n, 3) float64 chart positions; faces : (m, 3) int64 local indices
    returns (n, 2) float64, counter-clockwise faces, total UV area = 3D area
    """
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    if len(faces) == 1:
        uv = np.zeros((len(vertices), 2))
        uv[faces[0]] = _single_triangle(vertices[faces[0]])
        return uv if is_valid(uv, faces) else None
    loop = _boundary_loop(faces)
    bc = _circle(vertices, loop)
    starts = []
    if config.method == "lscm" or config.init == "lscm":
        starts.append(lambda: _lscm(vertices, faces, loop))
    starts.append(lambda: _harmonic(vertices, faces, loop, bc))
    starts.append(lambda: _tutte(vertices, faces, loop, bc))
    for make in starts:
        try:
            uv0 = make()
        except Exception:  # a singular system on a degenerate chart: try the next start
            continue
        if not np.isfinite(uv0).all():
            continue
        uv0 = _orient_and_scale(uv0, vertices, faces)
        if not is_valid(uv0, faces):
            continue
        if config.method == "lscm" or config.iterations == 0:
            return uv0
        energy = "ARAP" if config.method == "arap" else "SYMMETRIC_DIRICHLET"
        try:
            uv = _slim(vertices, faces, uv0, config.iterations, energy)
        except Exception:
            uv = None
        if is_valid(uv, faces):
            return _orient_and_scale(uv, vertices, faces)
        return uv0
    return None
