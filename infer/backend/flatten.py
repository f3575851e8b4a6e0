"""Flattening one disk chart into the plane, without flips.

Methods (`FlattenConfig.method`):
    slim    symmetric Dirichlet energy minimised by libigl's SLIM, from an LSCM start (or a
            harmonic one: cotangent weights, boundary on a circle by arc length); the default
    arap    SLIM with the ARAP energy, same start
    lscm    libigl's least-squares conformal map (two boundary vertices pinned)
    blender Blender's MINIMUM_STRETCH unwrap, see `infer.backend.blender` (whole mesh, separate process)

A planar chart is laid into its plane directly (an isometry: nothing to optimise), and SLIM
is skipped when the start is already within `skip_below` of distortion-free. Whatever the
method, a result with a NaN or a flipped face is replaced by the next start in the chain
(LSCM -> harmonic -> Tutte, which is injective on a disk with a convex boundary); if even
that flips, `flatten_chart` returns None and the caller splits the chart.

    python -c "import numpy as np; from seamgpt.infer.backend.flatten import flatten_chart; from seamgpt.seam_extract.procedural import uv_cube; \
m = uv_cube(); u, f = np.unique(m.faces[:16], return_inverse=True); print(flatten_chart(m.vertices[u], f.reshape(-1, 3)))"
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from seamgpt.seam_extract.geometry import cross, signed_uv_areas, triangle_areas, triangle_normals

METHODS = ("slim", "arap", "lscm", "blender")


@dataclass(frozen=True)
class FlattenConfig:
    method: str = "slim"
    # SLIM iterations: from an LSCM start the energy has mostly settled after 5 (spot, Duck:
    # within 3% of 12 iterations from a harmonic start, at less than half the time)
    iterations: int = 5
    init: str = "lscm"  # lscm | harmonic
    skip_below: float = 0.01  # mean distortion of the start under which SLIM is not run

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"flattener must be one of {METHODS}, got {self.method!r}")
        if self.init not in ("harmonic", "lscm"):
            raise ValueError(f"init must be harmonic or lscm, got {self.init!r}")
        if not (0 <= self.iterations <= 1000):
            raise ValueError(f"iterations must be in [0, 1000], got {self.iterations}")
        if not (self.skip_below >= 0):
            raise ValueError(f"skip_below must be >= 0, got {self.skip_below}")

    def to_dict(self) -> dict:
        return asdict(self)


def is_valid(uv: np.ndarray | None, faces: np.ndarray) -> bool:
    """Finite and every face strictly positively oriented."""
    return uv is not None and bool(np.isfinite(uv).all()) and bool((signed_uv_areas(uv[faces]) > 0).all())


def _orient_and_scale(uv: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Mirror a map that came out clockwise and scale it to the chart's 3D area."""
    a = signed_uv_areas(uv[faces])
    if a.sum() < 0:
        uv = uv * np.array([-1.0, 1.0])
        a = -a
    area3 = triangle_areas(vertices[faces]).sum()
    total = np.abs(a).sum()
    if total > 0 and area3 > 0:
        uv = (uv - uv.mean(0)) * np.sqrt(area3 / total)
    return uv


def _boundary_loop(faces: np.ndarray) -> np.ndarray:
    """(b,) int64 the boundary loop of a disk, in the faces' winding direction."""
    he = np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2)  # (3F, 2) a -> b
    n = int(faces.max()) + 1
    key = he[:, 0] * n + he[:, 1]
    rev = he[:, 1] * n + he[:, 0]
    # a half-edge is on the boundary when its twin b -> a does not exist
    skey = np.sort(key)
    pos = np.minimum(np.searchsorted(skey, rev), len(skey) - 1)
    bnd = he[skey[pos] != rev]
    if not len(bnd):
        return np.zeros(0, np.int64)
    nxt = np.full(n, -1, np.int64)
    nxt[bnd[:, 0]] = bnd[:, 1]
    loop = [int(bnd[0, 0])]
    for _ in range(len(bnd)):
        v = int(nxt[loop[-1]])
        if v == loop[0] or v < 0:
            break
        loop.append(v)
    # a disk's boundary is one simple loop through every boundary half-edge; a boundary that
    # touches itself (a pinched vertex with two outgoing boundary half-edges) or several loops
    # is no disk, and a loop that repeats a vertex crashes libigl's harmonic map outright
    if len(loop) != len(bnd) or len(set(loop)) != len(loop):
        raise ValueError(f"chart boundary is not one simple loop ({len(bnd)} boundary edges, walk of {len(loop)})")
    return np.asarray(loop, np.int64)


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


def flatten_chart(vertices: np.ndarray, faces: np.ndarray, config: FlattenConfig = FlattenConfig()) -> np.ndarray | None:
    """UVs for one disk chart, or None when no start in the chain is flip-free: `flatten_charts`
    with one chart.

    vertices : (n, 3) float64 chart positions; faces : (m, 3) int64 local indices
    returns (n, 2) float64, counter-clockwise faces, total UV area = 3D area
    """
    return flatten_charts([(vertices, faces)], config)[0]


def _per_chart_starts(vertices: np.ndarray, faces: np.ndarray, config: FlattenConfig) -> np.ndarray | None:
    """The rest of the chain for a chart the batch left: for the "lscm" method an LSCM pinned on
    the chart's boundary (the batch pins any two far vertices), then harmonic, then Tutte, each
    optimised by SLIM as configured; None when all flip."""
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    try:
        loop = _boundary_loop(faces)
    except ValueError:  # no disk: the caller splits it
        return None
    if not len(loop):
        return None
    bc = _circle(vertices, loop)
    starts = [lambda: _harmonic(vertices, faces, loop, bc), lambda: _tutte(vertices, faces, loop, bc)]
    if config.method == "lscm":
        starts.insert(0, lambda: _lscm(vertices, faces, loop))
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
        if config.skip_below > 0:
            from seamgpt.infer.backend.metrics import mean_distortion

            if mean_distortion(vertices, faces, uv0[faces]) < config.skip_below:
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


def lscm_union(V: np.ndarray, F: np.ndarray, vc: np.ndarray) -> np.ndarray | None:
    """One LSCM solve over disjoint charts, two pins per chart (its first vertex and the vertex
    farthest from it, at their 3D distance): (N, 2) float64, not oriented, not scaled.

    V : (N, 3) float64, vertices grouped by chart; F : (M, 3) int64 into V; vc : (N,) int64
    chart of each vertex, ascending (any ids).
    A union whose system is singular (a face of zero area somewhere: a decimated scan has
    dozens) is solved in halves, down to the charts that fail on their own, whose rows are NaN.
    """
    import igl

    charts_s = np.unique(vc)
    first = np.searchsorted(vc, charts_s)  # first vertex of each chart (vertices are grouped)
    d = np.linalg.norm(V - V[first[np.searchsorted(charts_s, vc)]], axis=1)
    order = np.lexsort((-d, vc))
    far = order[np.searchsorted(vc[order], charts_s)]
    b = np.stack([first, far], 1).reshape(-1)
    bc = np.zeros((len(b), 2))
    bc[1::2, 0] = np.maximum(d[far], 1e-9)
    res = None
    try:
        res = np.asarray(igl.lscm(np.ascontiguousarray(V), np.ascontiguousarray(F), b.astype(np.int64), bc)[0], np.float64)
    except Exception:
        res = None
    if res is not None and res.shape == (len(V), 2) and np.isfinite(res).all():
        return res
    out = np.full((len(V), 2), np.nan)
    if len(charts_s) == 1:
        return out
    # halves by chart: vertices [0, split) and [split, N); faces follow their first vertex
    split = int(first[len(charts_s) // 2])
    fv = F[:, 0] < split
    for vs, fs, off in ((slice(0, split), fv, 0), (slice(split, len(V)), ~fv, split)):
        part = lscm_union(V[vs], F[fs] - off, vc[vs])
        if part is not None:
            out[vs] = part
    return out


def _group_ok(values_ok: np.ndarray, group: np.ndarray, n: int) -> np.ndarray:
    """(n,) bool: every element of each group is ok."""
    bad = np.bincount(group[~values_ok], minlength=n)
    return bad == 0


def flatten_charts(charts: list[tuple[np.ndarray, np.ndarray]], config: FlattenConfig = FlattenConfig(),
                   starts: list[np.ndarray | None] | None = None) -> list[np.ndarray | None]:
    """`flatten_chart` for many charts at once, same contract per chart.

    charts : list of (vertices (n_i, 3) float64, faces (m_i, 3) int64 local)
    starts : the charts' LSCM maps (n_i, 2) when the caller has them already (`lscm_union`,
             any orientation and scale), so that they are not solved again
    Charts are disjoint, so one LSCM solve and one SLIM solve over their union equal the
    per-chart solves; doing them together removes the per-call cost that dominates on meshes
    with thousands of small charts. The chain: planar charts laid into their plane, then one
    LSCM start (init or method "lscm") and one SLIM solve for all; a chart still not flip-free
    goes on to the per-chart starts, harmonic then Tutte (`_per_chart_starts`).
    """
    n_c = len(charts)
    out: list[np.ndarray | None] = [None] * n_c
    if n_c == 0:
        return out
    nv = np.array([len(v) for v, _ in charts])
    nf = np.array([len(f) for _, f in charts])
    voff = np.concatenate([[0], np.cumsum(nv)])
    V = np.concatenate([np.asarray(v, np.float64) for v, _ in charts])
    F = np.concatenate([np.asarray(f, np.int64) + o for (_, f), o in zip(charts, voff[:-1])])
    fc = np.repeat(np.arange(n_c), nf)  # chart of each face
    vc = np.repeat(np.arange(n_c), nv)  # chart of each vertex
    n = triangle_normals(V[F])
    area3 = 0.5 * np.linalg.norm(n, axis=1)
    chart_area3 = np.bincount(fc, area3, minlength=n_c)

    def orient_scale(uv: np.ndarray) -> np.ndarray:
        a = signed_uv_areas(uv[F])
        total = np.bincount(fc, a, minlength=n_c)
        sign = np.where(total < 0, -1.0, 1.0)
        uv = uv.copy()
        uv[:, 0] *= sign[vc]
        absa = np.bincount(fc, np.abs(a), minlength=n_c)
        k = np.sqrt(np.divide(chart_area3, absa, out=np.ones(n_c), where=absa > 0))
        centre = np.stack([np.bincount(vc, uv[:, 0], minlength=n_c), np.bincount(vc, uv[:, 1], minlength=n_c)], 1) / nv[:, None]
        return (uv - centre[vc]) * k[vc, None]

    def valid(uv: np.ndarray) -> np.ndarray:
        ok_f = signed_uv_areas(uv[F]) > 0
        ok_v = np.isfinite(uv).all(axis=1)
        return _group_ok(ok_f, fc, n_c) & _group_ok(ok_v, vc, n_c)

    def take(uv: np.ndarray, which: np.ndarray) -> None:
        for i in np.flatnonzero(which):
            if out[i] is None:
                out[i] = uv[voff[i] : voff[i + 1]].copy()

    # planar charts: lay each into its own plane (single triangles included)
    mean_n = np.stack([np.bincount(fc, n[:, k], minlength=n_c) for k in range(3)], 1)
    mnorm = np.linalg.norm(mean_n, axis=1)
    mean_n = mean_n / np.maximum(mnorm, 1e-300)[:, None]
    unit = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    parallel = _group_ok(np.einsum("ij,ij->i", unit, mean_n[fc]) >= 1 - 1e-6, fc, n_c) & (mnorm > 0)
    cen = np.stack([np.bincount(vc, V[:, k], minlength=n_c) for k in range(3)], 1) / nv[:, None]
    dist = np.abs(np.einsum("ij,ij->i", V - cen[vc], mean_n[vc]))
    ext = np.maximum(np.maximum.reduceat(np.abs(V - cen[vc]).max(1), voff[:-1]), 1e-300)  # chart radius
    coplanar = parallel & _group_ok(dist <= 1e-6 * ext[vc], vc, n_c)
    if coplanar.any():
        ax = np.where(np.abs(mean_n[:, [0]]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
        x = cross(mean_n, ax)
        x /= np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-300)
        y = cross(mean_n, x)
        flat = np.stack([np.einsum("ij,ij->i", V, x[vc]), np.einsum("ij,ij->i", V, y[vc])], 1)
        flat = orient_scale(flat)
        take(flat, coplanar & valid(flat))
    todo = np.array([o is None for o in out])
    if todo.any() and (config.init == "lscm" or config.method == "lscm"):
        # one LSCM over the union of the remaining charts, two pins per chart
        sel_f = todo[fc]
        sel_v = todo[vc]
        idx = np.full(len(V), -1, np.int64)
        idx[sel_v] = np.arange(int(sel_v.sum()))
        Vs, Fs = V[sel_v], idx[F[sel_f]]
        if starts is not None and all(starts[i] is not None for i in np.flatnonzero(todo)):
            lscm_uv = np.concatenate([np.asarray(starts[i], np.float64) for i in np.flatnonzero(todo)])
        else:
            lscm_uv = lscm_union(Vs, Fs, vc[sel_v])
        if lscm_uv is not None and lscm_uv.shape == (len(Vs), 2):
            full = np.zeros((len(V), 2))
            full[sel_v] = lscm_uv
            full = orient_scale(full)
            ok = todo & valid(full)
            if config.method == "lscm" or config.iterations == 0:
                take(full, ok)
            else:
                from seamgpt.infer.backend.metrics import face_distortion

                e, _, meas = face_distortion(V, F, full[F])
                e = np.where(meas & np.isfinite(e), e, 0.0)
                chart_e = np.bincount(fc, e, minlength=n_c) / np.maximum(nf, 1)
                done_now = ok & (chart_e < config.skip_below)
                take(full, done_now)
                need = ok & ~done_now
                if need.any():
                    nsel_v = need[vc]
                    nidx = np.full(len(V), -1, np.int64)
                    nidx[nsel_v] = np.arange(int(nsel_v.sum()))
                    Vn, Fn = V[nsel_v], nidx[F[need[fc]]]
                    energy = "ARAP" if config.method == "arap" else "SYMMETRIC_DIRICHLET"
                    try:
                        sl = _slim(Vn, Fn, full[nsel_v], config.iterations, energy)
                    except Exception:
                        sl = None
                    if sl is not None and np.isfinite(sl).all():
                        opt = full.copy()
                        opt[nsel_v] = sl
                        opt = orient_scale(opt)
                        take(opt, need & valid(opt))
                    take(full, need)  # SLIM failed for these: keep the flip-free start
    rest = config if config.method != "blender" else FlattenConfig(iterations=config.iterations, skip_below=config.skip_below)
    for i in range(n_c):
        if out[i] is None:
            out[i] = _per_chart_starts(charts[i][0], charts[i][1], rest)
    return out
