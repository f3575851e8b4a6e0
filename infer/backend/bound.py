"""The distortion bound: split what stretches, merge what fits.

After the disk guarantee, every chart is flattened and measured by the bound's metric
(`infer.backend.metrics.chart_distortion`: the mean per-face |log s1| + |log s2| of the chart at its own
3D area). A chart over the bound tau is split and its pieces flattened again, until every chart
is within tau; then neighbouring charts are merged wherever the merged chart is a disk that
still flattens within tau with no flipped face, small charts first. Seam edges the caller
marks as given (the user's, the model's, xatlas's) are never merged away; only cuts the back
end added, and all of `--seams auto`'s, are.

    python -m seamgpt.infer.backend.bound          # CPU smoke run: a sphere with no seams, within the bound

How a chart is split: the conformal map (LSCM, one linear solve for all charts of a round)
measures where the surface has to shrink or grow to lie flat: the log of each face's area
scale. Its two-class threshold (Otsu's, area-weighted, on the values between their 2nd and 98th
percentiles; the weighted median where Otsu's leaves under 15% of the area on one side)
separates a limb, a cap or a handle (shrunk) from the body (grown); the two sides are smoothed
over face neighbours, and any component of a side under 5% of the chart joins the other side,
so a round peels off every limb at once and no speck. A chart the threshold cannot split is
halved in breadth-first order.

The order of work, for speed (`bound_charts`): split while a chart's LSCM figure is over
`estimate` x tau (LSCM costs about 1/15 of a 5-iteration SLIM flatten; SLIM takes about half of
LSCM's figure off: 0.44-0.60 of it in a median chart of the shared meshes); flatten every chart
once with the real flattener; split again, verified by the flattener, what it left over tau;
merge (a union whose LSCM figure is within tau is taken and flattened once after the last
round, one within `merge_estimate` x tau is flattened to decide); split again what the merges
left over tau.

How a pair is joined: first along the whole seam it shares; if that fails, along the longest run
of it that passes no cone (`partial_merge`), the rest left a slit; then along that run's middle
half, quarter and eighth (`partial_shrink`): a shorter join leaves the union freer to lie flat.
Each retry is a merge round of its own, hence the rounds (`merge_rounds`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from seamgpt.infer.backend.cut import seam_mask_from_split
from seamgpt.infer.backend.disk import CONE_DEFECT, Chart, angle_defects, charts_from_cut, ensure_disks
from seamgpt.infer.backend.flatten import FlattenConfig, flatten_charts, lscm_union
from seamgpt.infer.backend.metrics import chart_distortion
from seamgpt.seam_extract.geometry import triangle_areas
from seamgpt.seam_extract.mesh import EdgeTopology, edge_topology


@dataclass(frozen=True)
class BoundConfig:
    # tau on the per-chart metric; 0 turns the bound off (charts are only made disks)
    # 0.175 chosen by bench_bound with shrinking partial merges (bench/RESULTS.md): on the artist
    # set the fewest charts (27, xatlas / 5) at a distortion under xatlas's (0.18: 27 at 0.0826)
    max_distortion: float = 0.175
    merge: bool = True  # merge neighbours that still flatten within tau (never across given seams)
    estimate: float = 2.0  # a chart whose LSCM figure is over estimate * tau is split unflattened
    merge_estimate: float = 3.0  # a merge whose LSCM figure is over merge_estimate * tau is not tried
    max_rounds: int = 24  # split rounds; what is left after them is kept as flattened
    merge_rounds: int = 24  # the retries on shorter joins take rounds: 8 -> 24 on the artist set, 36 -> 27 charts
    # a pair whose union along their whole shared seam fails is tried once more joined along one
    # run of it only, split at cone vertices (`_longest_runs`): a box's faces unfold into a net
    partial_merge: bool = True
    # a pair that fails joined along that run too is tried again joined along its middle half,
    # then its middle quarter, ... this many times (a shorter join leaves the union more freedom)
    partial_shrink: int = 3
    # the mesh's sharp edges (over 60 degrees) are added to any seams as proposals, merged away
    # where the union flattens within tau, as `auto` starts from them: the splits start where the
    # surface already bends (artist seams + bound on the artist set: 1.04x -> 1.02x the islands,
    # distortion 0.058 -> 0.046)
    sharp_proposals: bool = True
    # with nothing given (auto) on a mesh over coarse_above faces, the charts are decided on a
    # copy decimated to coarse_faces and carried over (infer.backend.unwrap.coarse_charts); 0: never
    coarse_above: int = 150000
    coarse_faces: int = 20000

    def __post_init__(self) -> None:
        if not (self.max_distortion >= 0 and np.isfinite(self.max_distortion)):
            raise ValueError(f"max_distortion must be a finite number >= 0, got {self.max_distortion}")
        if not (1.0 <= self.estimate <= 10.0) or not (1.0 <= self.merge_estimate <= 10.0):
            raise ValueError(f"estimate and merge_estimate must be in [1, 10], got {self.estimate}, {self.merge_estimate}")
        if not (0 <= self.partial_shrink <= 8):
            raise ValueError(f"partial_shrink must be in [0, 8], got {self.partial_shrink}")
        if not (1 <= self.max_rounds <= 64) or not (0 <= self.merge_rounds <= 64):
            raise ValueError("max_rounds must be in [1, 64] and merge_rounds in [0, 64]")
        if self.coarse_above < 0 or not (1000 <= self.coarse_faces <= 1_000_000):
            raise ValueError(f"coarse_above must be >= 0 and coarse_faces in [1000, 1e6], got {self.coarse_above}, {self.coarse_faces}")

    @property
    def on(self) -> bool:
        return self.max_distortion > 0

    def to_dict(self) -> dict:
        return asdict(self)


def _union(charts: list[Chart]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Charts as one mesh: (faces (M, 3) into the stacked vertices, parent (N,), face_ids (M,),
    face chart (M,), vertex chart (N,))."""
    nv = np.array([len(c.parent) for c in charts], np.int64)
    nf = np.array([len(c.faces) for c in charts], np.int64)
    offs = np.concatenate([[0], np.cumsum(nv)])
    faces = np.concatenate([c.faces + o for c, o in zip(charts, offs[:-1])]).astype(np.int64)
    parent = np.concatenate([c.parent for c in charts]).astype(np.int64)
    face_ids = np.concatenate([c.face_ids for c in charts]).astype(np.int64)
    return faces, parent, face_ids, np.repeat(np.arange(len(charts)), nf), np.repeat(np.arange(len(charts)), nv)


def estimate(vertices: np.ndarray, charts: list[Chart]) -> tuple[np.ndarray, list[np.ndarray], list]:
    """LSCM of every chart in one solve: (figure (C,) (area-weighted), inf where the solve failed;
    log area scale per face of each chart, for the split; the LSCM maps, to start the real
    flattener from, None where the map turns a face over inside its chart: a fold says nothing
    of a flip-free flatten, which the flattener's chain then looks for)."""
    if not charts:
        return np.zeros(0), [], []
    faces, parent, _, fc, vc = _union(charts)
    V = vertices[parent]
    uv = lscm_union(V, faces, vc)
    n_c = len(charts)
    if uv is None:
        return np.full(n_c, np.inf), [np.zeros(len(c.faces)) for c in charts], [None] * n_c
    failed = np.bincount(vc, ~np.isfinite(uv).all(1), minlength=n_c) > 0  # charts LSCM could not solve
    uv = np.where(np.isfinite(uv), uv, 0.0)
    _, energy, _ = chart_distortion(V, faces, uv[faces], fc, n_c)
    from seamgpt.seam_extract.geometry import signed_uv_areas

    a3 = triangle_areas(V[faces])
    # area-weighted: LSCM blows a sliver up (a decimated scan has dozens), SLIM does not; the
    # flattener's figure, a plain mean, is checked after the real flatten anyway
    w = np.where(np.isfinite(energy), a3, 0.0)
    mean = np.bincount(fc, w * np.nan_to_num(energy), minlength=n_c) / np.maximum(np.bincount(fc, w, minlength=n_c), 1e-300)
    sa = signed_uv_areas(uv[faces])
    # a map with a face turned over inside its chart (LSCM may come out mirrored as a whole:
    # that is no fold) is no estimate of a flip-free flatten
    sign = np.sign(np.bincount(fc, sa, minlength=n_c))[fc]
    folded = np.bincount(fc, (sa * sign <= 0) & (a3 > 0), minlength=n_c) > 0
    auv = np.abs(sa)
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = 0.5 * np.log(np.maximum(auv, 1e-300) / np.maximum(a3, 1e-300))
    bounds = np.concatenate([[0], np.cumsum([len(c.faces) for c in charts])])
    vb = np.concatenate([[0], np.cumsum([len(c.parent) for c in charts])])
    mean = np.where(failed, np.inf, mean)
    starts = [None if folded[i] or failed[i] else uv[vb[i]:vb[i + 1]] for i in range(n_c)]
    return np.where(np.isfinite(mean), mean, np.inf), [sigma[bounds[i]:bounds[i + 1]] for i in range(n_c)], starts


def _bfs_halves(faces: np.ndarray) -> np.ndarray:
    """(m,) bool side per face: the second half of the faces in breadth-first order."""
    from scipy.sparse.csgraph import breadth_first_order

    topo = edge_topology(faces)
    e, fa, fb = topo.manifold_pairs()
    m = len(faces)
    g = coo_matrix((np.ones(len(e), np.int8), (fa, fb)), shape=(m, m))
    order = breadth_first_order(g, 0, directed=False, return_predecessors=False)
    side = np.ones(m, bool)
    side[order[: max(1, len(order) // 2)]] = False
    return side


def _group_quantile(x: np.ndarray, w: np.ndarray, group: np.ndarray, n: int, q: float) -> np.ndarray:
    """(n,) the weighted q-quantile of x within each group (groups 0..n-1, each non-empty)."""
    order = np.lexsort((x, group))
    g, xs, ws = group[order], x[order], w[order]
    cum = np.cumsum(ws)
    start = np.searchsorted(g, np.arange(n))
    base = np.where(start > 0, cum[np.maximum(start - 1, 0)], 0.0)
    tot = np.bincount(g, ws, minlength=n)
    # first element of each group whose cumulative weight reaches q of the group's total
    target = base + q * tot
    pos = np.searchsorted(cum, target, side="left")
    end = np.r_[start[1:], len(xs)] - 1
    return xs[np.clip(pos, start, end)]


def _otsu_groups(x: np.ndarray, w: np.ndarray, group: np.ndarray, n: int, bins: int = 64) -> np.ndarray:
    """(n,) per group, the threshold maximising the weighted between-class variance of x."""
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    np.minimum.at(lo, group, x)
    np.maximum.at(hi, group, x)
    span = np.maximum(hi - lo, 1e-300)
    b = np.clip(((x - lo[group]) / span[group] * bins).astype(np.int64), 0, bins - 1)
    h = np.bincount(group * bins + b, w, minlength=n * bins).reshape(n, bins)
    c = lo[:, None] + (np.arange(bins) + 0.5)[None, :] * (span / bins)[:, None]
    w0 = np.cumsum(h, 1)
    m0 = np.cumsum(h * c, 1)
    w1 = w0[:, -1:] - w0
    with np.errstate(divide="ignore", invalid="ignore"):
        between = np.where((w0 > 0) & (w1 > 0), (m0 / w0 - (m0[:, -1:] - m0) / w1) ** 2 * w0 * w1, -1.0)
    k = np.argmax(between, 1)
    return lo + (k + 1) * span / bins


def _drop_specks(side: np.ndarray, which: bool, fa: np.ndarray, fb: np.ndarray, area: np.ndarray, fc: np.ndarray,
                 n: int, frac: float = 0.05) -> np.ndarray:
    """`side` with the components of side `which` under `frac` of their chart's area (all but
    the chart's largest on that side, if none is that big) moved to the other side."""
    from scipy.sparse.csgraph import connected_components

    m = len(side)
    on = side == which
    if not on.any():
        return side
    keep = on[fa] & on[fb]
    g = coo_matrix((np.ones(int(keep.sum()), np.int8), (fa[keep], fb[keep])), shape=(m, m))
    _, lab = connected_components(g, directed=False)
    n_l = int(lab.max()) + 1
    size = np.bincount(lab[on], area[on], minlength=n_l)
    comp_chart = np.zeros(n_l, np.int64)
    comp_chart[lab] = fc
    chart_area = np.bincount(fc, area, minlength=n)
    big = size >= frac * chart_area[comp_chart]
    # the largest component of each chart on this side stays too
    has = np.flatnonzero(np.bincount(lab[on], minlength=n_l) > 0)
    order = np.lexsort((-size[has], comp_chart[has]))
    first = np.r_[True, comp_chart[has][order][1:] != comp_chart[has][order][:-1]]
    big[has[order][first]] = True
    out = side.copy()
    out[on & ~big[lab]] = not which
    return out


def split_sides_all(vertices: np.ndarray, charts: list[Chart], sigmas: list[np.ndarray]) -> list[np.ndarray]:
    """(m_i,) bool per chart: the two sides of each chart's split (see the module docstring),
    all charts at once."""
    faces, parent, _, fc, _ = _union(charts)
    n = len(charts)
    a3 = triangle_areas(vertices[parent][faces])
    s = np.concatenate(sigmas).astype(np.float64)
    bad = ~np.isfinite(s)
    if bad.any():
        med = np.zeros(n)
        good = ~bad
        if good.any():
            med[np.unique(fc[good])] = _group_quantile(s[good], np.ones(int(good.sum())), np.searchsorted(np.unique(fc[good]), fc[good]),
                                                       len(np.unique(fc[good])), 0.5)
        s = np.where(bad, med[fc], s)
    w = np.maximum(a3, 1e-300)
    # Otsu on the bulk of the values (a tip shrunk to nothing must not set the range); a lopsided
    # answer (under 15% of the area on one side) falls back to the weighted median
    lo = _group_quantile(s, w, fc, n, 0.02)
    hi = _group_quantile(s, w, fc, n, 0.98)
    s = np.clip(s, lo[fc], hi[fc])
    thr = _otsu_groups(s, w, fc, n)
    tot = np.bincount(fc, w, minlength=n)
    frac = np.bincount(fc, w * (s > thr[fc]), minlength=n) / tot
    lop = ~((frac > 0.15) & (frac < 0.85))
    thr = np.where(lop, _group_quantile(s, w, fc, n, 0.5), thr)
    side = s > thr[fc]
    # smooth the two sides over face neighbours (a few majority votes): no noise specks
    topo = edge_topology(faces)
    e, fa, fb = topo.manifold_pairs()
    m = len(faces)
    adj = coo_matrix((np.ones(2 * len(e)), (np.r_[fa, fb], np.r_[fb, fa])), shape=(m, m)).tocsr()
    deg = np.asarray(adj.sum(1)).ravel() + 1
    for _ in range(3):
        side = (adj @ side.astype(np.float64) + side) / deg > 0.5
    # pieces, not a scatter: a component of one side under 5% of its chart's area joins the
    # other side (so a round peels off every limb at once, and no speck)
    for which in (True, False):
        side = _drop_specks(side, which, fa, fb, w, fc, n)
    frac = np.bincount(fc, w * side, minlength=n) / tot
    bounds = np.concatenate([[0], np.cumsum([len(c.faces) for c in charts])])
    out = []
    for i, c in enumerate(charts):
        if not (0.02 < frac[i] < 0.98) and len(c.faces) >= 2:
            out.append(_bfs_halves(c.faces))
        else:
            out.append(side[bounds[i]:bounds[i + 1]])
    return out


def _pieces(vertices: np.ndarray, charts: list[Chart], sides: list[np.ndarray]) -> tuple[list[Chart], dict]:
    """Cut each chart between its two sides, then make every piece a disk."""
    faces, parent, face_ids, fc, _ = _union(charts)
    side = np.concatenate(sides)
    topo = edge_topology(faces)
    e, fa, fb = topo.manifold_pairs()
    cut = np.zeros(len(topo.edges), bool)
    cut[e] = side[fa] != side[fb]
    pieces = charts_from_cut(vertices, faces, cut, face_ids=face_ids, parent=parent, topology=topo)
    disks, extra = ensure_disks(pieces, vertices)
    extra["split"] = {"cuts": len(charts), "edges": int(cut.sum())}
    return disks, extra


def _flatten(vertices: np.ndarray, charts: list[Chart], config: FlattenConfig, starts: list | None = None) -> tuple[list, np.ndarray, np.ndarray]:
    """The real flattener on charts (from their LSCM `starts` when given): (uvs, figure (C,),
    ok (C,) flip-free and finite)."""
    if not charts:
        return [], np.zeros(0), np.zeros(0, bool)
    cfg = config if config.method != "blender" else FlattenConfig()
    uvs = flatten_charts([(vertices[c.parent], c.faces) for c in charts], cfg, starts)
    fig, ok = _measure(vertices, charts, uvs)
    return uvs, fig, ok


def _add(extra: dict, more: dict) -> None:
    for k, v in more.items():
        extra.setdefault(k, {"cuts": 0, "edges": 0})
        extra[k]["cuts"] += v["cuts"]
        extra[k]["edges"] += v["edges"]


def _split_round(vertices: np.ndarray, pending: list[Chart], sig: list[np.ndarray] | None, extra: dict) -> list[Chart]:
    """Every pending chart split in two (by its LSCM area scale `sig`, solved here when None),
    the pieces made disks."""
    if sig is None:
        _, sig, _ = estimate(vertices, pending)
    sides = split_sides_all(vertices, pending, sig)
    pieces, more = _pieces(vertices, pending, sides)
    _add(extra, more)
    return pieces


def split_by_estimate(vertices: np.ndarray, charts: list[Chart], config: BoundConfig, extra: dict,
                      factor: float | None = None) -> tuple[list[Chart], list]:
    """Split until every chart's LSCM figure is within `factor` x tau (`config.estimate` by
    default), all charts of a round in one LSCM solve. returns (charts, their LSCM maps; None
    where the solve failed)."""
    tau = config.max_distortion * (config.estimate if factor is None else factor)
    out_c: list[Chart] = []
    out_s: list = []
    pending = list(charts)
    for round_ in range(config.max_rounds):
        if not pending:
            break
        est, sig, st = estimate(vertices, pending)
        ok = (est <= tau) | np.array([len(c.faces) <= 2 for c in pending]) | (round_ == config.max_rounds - 1)
        out_c += [c for c, k in zip(pending, ok) if k]
        out_s += [x for x, k in zip(st, ok) if k]
        rest = np.flatnonzero(~ok)
        if not len(rest):
            return out_c, out_s
        pending = _split_round(vertices, [pending[i] for i in rest], [sig[i] for i in rest], extra)
    return out_c + pending, out_s + [None] * len(pending)


def bound_charts(vertices: np.ndarray, faces: np.ndarray, topo: EdgeTopology, keep: np.ndarray, charts: list[Chart],
                 config: BoundConfig, flatten: FlattenConfig, extra: dict) -> tuple[list[Chart], list, dict]:
    """The bound on disk charts of a mesh: split by estimate, merge by estimate, flatten once,
    then split and flatten again whatever the real flattener left over tau.

    vertices (V, 3), faces (F, 3) of the mesh, topo its EdgeTopology; keep (E,) bool seams that
    are never merged away. returns (charts, UVs (None where no flattener got the chart
    flip-free: the caller's fallback), {"merges", "split_cuts", "resplit"})
    """
    tau = config.max_distortion
    info = {"merges": 0, "resplit": 0}
    charts, starts = split_by_estimate(vertices, charts, config, extra)
    uvs, fig, ok = _flatten(vertices, charts, flatten, starts)
    charts, uvs, fig, ok = _resplit(vertices, charts, uvs, fig, ok, config, flatten, extra, info)
    uvs = [u if k else None for u, k in zip(uvs, ok)]
    if config.merge:
        charts, uvs, info["merges"] = merge_within_bound(vertices, faces, topo, keep, charts, uvs, config, flatten)
        fig, ok = _measure(vertices, charts, uvs)
        charts, uvs, fig, ok = _resplit(vertices, charts, uvs, fig, ok, config, flatten, extra, info)
        uvs = [u if k else None for u, k in zip(uvs, ok)]
    info["split_cuts"] = extra.get("split", {}).get("cuts", 0)
    return charts, uvs, info


def _measure(vertices: np.ndarray, charts: list[Chart], uvs: list) -> tuple[np.ndarray, np.ndarray]:
    """(figure (C,), ok (C,)) of charts and their UVs (None: not ok)."""
    ok = np.array([u is not None and bool(np.isfinite(u).all()) for u in uvs], bool)
    fig = np.full(len(charts), np.inf)
    idx = np.flatnonzero(ok)
    if len(idx):
        sub = [charts[i] for i in idx]
        f, parent, _, fc, _ = _union(sub)
        uv = np.concatenate([uvs[i] for i in idx])
        mean, _, flipped = chart_distortion(vertices[parent], f, uv[f], fc, len(sub))
        fig[idx] = np.where(flipped, np.inf, np.nan_to_num(mean, nan=0.0))
        ok[idx] &= ~flipped
    return fig, ok


def _resplit(vertices, charts, uvs, fig, ok, config: BoundConfig, flatten: FlattenConfig, extra: dict, info: dict):
    """Charts the real flattener left over tau (or not flip-free) split on, verified by it."""
    tau = config.max_distortion
    for _ in range(8):
        over = [i for i in np.flatnonzero(~ok | (fig > tau)).tolist() if len(charts[i].faces) > 1]
        if not over:
            break
        info["resplit"] = info.get("resplit", 0) + len(over)
        pieces = _split_round(vertices, [charts[i] for i in over], None, extra)
        pieces, pst = split_by_estimate(vertices, pieces, config, extra)
        pu, pf, po = _flatten(vertices, pieces, flatten, pst)
        drop = set(over)
        keep_i = [i for i in range(len(charts)) if i not in drop]
        charts = [charts[i] for i in keep_i] + pieces
        uvs = [uvs[i] for i in keep_i] + pu
        fig = np.r_[fig[keep_i], pf]
        ok = np.r_[ok[keep_i], po]
    return charts, uvs, fig, ok


def _cones(vertices: np.ndarray, faces: np.ndarray, topo: EdgeTopology) -> np.ndarray:
    """(V,) bool: interior vertices whose angle defect is over CONE_DEFECT (a merge that made one
    interior would have to stretch around it)."""
    on_boundary = np.zeros(len(vertices), bool)
    on_boundary[topo.edges[topo.face_count != 2].reshape(-1)] = True
    return ~on_boundary & (angle_defects(vertices, faces) > CONE_DEFECT)


def _longest_runs(ev: np.ndarray, trial: np.ndarray, length: np.ndarray, cone: np.ndarray, n_v: int) -> np.ndarray:
    """(m,) bool: of each trial's shared seam edges (vertex pairs ev (m, 2), trial (m,), lengths
    (m,)) its longest run, edges chained through the vertices where exactly two of them meet and
    which are no cone. Joined along one run, two disks make a disk, and no cone turns interior."""
    m = len(ev)
    keys = (trial[:, None] * n_v + ev).reshape(-1)  # (2m,) one node per (trial, vertex)
    _, inv, cnt = np.unique(keys, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    through = np.flatnonzero((cnt[inv] == 2) & ~cone[ev.reshape(-1)])
    pairs = through[np.argsort(inv[through], kind="stable")] // 2  # the two edges of each node, adjacent
    g = coo_matrix((np.ones(len(pairs) // 2), (pairs[0::2], pairs[1::2])), shape=(m, m))
    _, comp = connected_components(g, directed=False)
    clen = np.bincount(comp, length)
    ct = np.zeros(len(clen), np.int64)
    ct[comp] = trial
    o = np.lexsort((-clen, ct))
    best = np.zeros(len(clen), bool)
    best[o[np.r_[True, ct[o][1:] != ct[o][:-1]]]] = True  # per trial its longest component
    return best[comp]


def _middle_of_runs(ev: np.ndarray, trial: np.ndarray, length: np.ndarray, frac: np.ndarray) -> np.ndarray:
    """(m,) bool: of each trial's run (edges ev (m, 2) forming one chain per trial, lengths (m,))
    the edges whose middle lies within the central `frac[trial]` of the chain's length; at least
    the chain's middle edge."""
    keep = np.zeros(len(ev), bool)
    order_t = np.argsort(trial, kind="stable")
    starts = np.flatnonzero(np.r_[True, trial[order_t][1:] != trial[order_t][:-1]])
    for idx in np.split(order_t, starts[1:]):
        f = float(frac[trial[idx[0]]])
        if f >= 1.0 or len(idx) < 2:
            keep[idx] = True
            continue
        nbr: dict = {}
        for k in idx.tolist():
            for v in ev[k].tolist():
                nbr.setdefault(v, []).append(k)
        ends = [v for v, ks in nbr.items() if len(ks) == 1]
        v = ends[0] if ends else int(ev[idx[0], 0])  # a closed run: start anywhere
        order, seen = [], set()
        while True:
            nxt = [k for k in nbr[v] if k not in seen]
            if not nxt:
                break
            k = nxt[0]
            seen.add(k)
            order.append(k)
            a, b = ev[k].tolist()
            v = b if a == v else a
        order = np.asarray(order, np.int64)
        cum = np.cumsum(length[order])
        mid = (cum - 0.5 * length[order]) / max(cum[-1], 1e-300)
        inside = np.abs(mid - 0.5) <= 0.5 * f
        if not inside.any():
            inside[np.argmin(np.abs(mid - 0.5))] = True
        keep[order[inside]] = True
    return keep


def _split_faces(mesh_faces: np.ndarray, charts: list[Chart]) -> np.ndarray:
    """(F, 3) the mesh's faces with each chart's own vertex copies (ids unique per chart)."""
    out = np.zeros_like(mesh_faces)
    off = 0
    for c in charts:
        out[c.face_ids] = c.faces + off
        off += len(c.parent)
    return out


def merge_within_bound(vertices: np.ndarray, faces: np.ndarray, topo: EdgeTopology, keep: np.ndarray,
                       charts: list[Chart], uvs: list, config: BoundConfig, flatten: FlattenConfig) -> tuple[list[Chart], list, int]:
    """Merge neighbouring charts across seams not in `keep`, where the union is a disk that the
    real flattener gets within tau with no flipped face (tried only where its LSCM figure is
    within merge_estimate x tau); each round pairs every chart with at most one neighbour, the
    charts with the shortest boundary first, each with the neighbour it shares the longest seam
    with. Charts with a None UV (the caller's fallback) take no part. A pair that fails is tried
    again (`partial_merge`) joined along the longest run of their shared seam that passes no cone
    (`_longest_runs`), the rest of it left a slit; a pair that fails that too is not tried again.
    returns (charts, their UVs, merges made)."""
    tau = config.max_distortion
    lim = tau * config.merge_estimate
    e_id, fa, fb = topo.manifold_pairs()
    elen = np.linalg.norm(vertices[topo.edges[:, 0]] - vertices[topo.edges[:, 1]], axis=1)
    n_v = len(vertices)
    gkey = topo.edges[:, 0] * n_v + topo.edges[:, 1]
    bnd = topo.face_count == 1
    bf = topo.edge_face_idx[topo.edge_face_ptr[:-1][bnd]]
    rejected: set = set()
    # pairs whose whole-seam union failed, and how often since: next time one run of the seam,
    # then its middle half, its middle quarter, ... (`partial_shrink`)
    failed: dict = {}
    last_level = 1 + config.partial_shrink if config.partial_merge else 0
    cone = _cones(vertices, faces, topo) if config.partial_merge else None
    merges = 0
    charts, uvs = list(charts), list(uvs)
    start = [False] * len(charts)  # uvs[i] is an LSCM map still to be flattened
    for _ in range(config.merge_rounds):
        n_c = len(charts)
        if n_c < 2:
            break
        label = np.zeros(len(faces), np.int64)
        for i, c in enumerate(charts):
            label[c.face_ids] = i
        cut = seam_mask_from_split(topo, _split_faces(faces, charts))
        la, lb = label[fa], label[fb]
        movable = cut[e_id] & ~keep[e_id] & (la != lb)
        if not movable.any():
            break
        # perimeter per chart: its seam and open-boundary length
        ce = cut[e_id]
        per = np.bincount(la[ce], elen[e_id][ce], minlength=n_c) + np.bincount(lb[ce], elen[e_id][ce], minlength=n_c)
        per += np.bincount(label[bf], elen[bnd], minlength=n_c)
        pa, pb = np.minimum(la[movable], lb[movable]), np.maximum(la[movable], lb[movable])
        uk, inv = np.unique(pa * n_c + pb, return_inverse=True)
        shared = np.bincount(inv.reshape(-1), elen[e_id][movable])
        ca, cb = uk // n_c, uk % n_c
        order = np.lexsort((-shared, np.minimum(per[ca], per[cb])))
        used = np.array([u is None for u in uvs])
        trial = []
        for i in order.tolist():
            a, b = int(ca[i]), int(cb[i])
            if used[a] or used[b]:
                continue
            sig = (int(charts[a].face_ids.min()), len(charts[a].face_ids), int(charts[b].face_ids.min()), len(charts[b].face_ids))
            if sig in rejected:
                continue
            used[a] = used[b] = True
            trial.append((a, b, sig))
        if not trial:
            break
        # every trial union as one mesh: uncut the movable seam between each pair, nothing else
        pair_of = np.full(n_c, -1, np.int64)
        for t, (a, b, _) in enumerate(trial):
            pair_of[a] = pair_of[b] = t
        ids = np.concatenate([np.concatenate([charts[a].face_ids, charts[b].face_ids]) for a, b, _ in trial])
        joined = movable.copy()
        joined[movable] = (pair_of[la[movable]] >= 0) & (pair_of[la[movable]] == pair_of[lb[movable]])
        level = np.array([failed.get(sig, 0) for _, _, sig in trial], np.int64)
        partial = level > 0
        if partial.any():
            pos = np.flatnonzero(joined)
            pos = pos[partial[pair_of[la[pos]]]]
            run = _longest_runs(topo.edges[e_id[pos]], pair_of[la[pos]], elen[e_id[pos]], cone, n_v)
            joined[pos[~run]] = False
            pos = pos[run]
            if (level > 1).any():
                mid = _middle_of_runs(topo.edges[e_id[pos]], pair_of[la[pos]], elen[e_id[pos]], 0.5 ** (level - 1.0))
                joined[pos[~mid]] = False
        # an edge with more than two faces in the mesh may have two in the union: never join there
        sub_cut = cut | (topo.face_count != 2)
        sub_cut[e_id[joined]] = False
        sub_faces = faces[ids]
        sub_topo = edge_topology(sub_faces)
        g = np.searchsorted(gkey, sub_topo.edges[:, 0] * n_v + sub_topo.edges[:, 1])  # sub-mesh edge -> mesh edge
        merged = charts_from_cut(vertices, sub_faces, sub_cut[g], face_ids=ids, parent=np.arange(n_v), topology=sub_topo)
        # a trial is good if it gave one disk
        piece_t = pair_of[label[np.array([m.face_ids[0] for m in merged])]]
        count = np.bincount(piece_t, minlength=len(trial))
        size = {t: len(charts[a].face_ids) + len(charts[b].face_ids) for t, (a, b, _) in enumerate(trial)}
        good = [(m, int(t)) for m, t in zip(merged, piece_t) if count[t] == 1 and m.is_disk and len(m.face_ids) == size[int(t)]]
        est, _, st = estimate(vertices, [m for m, _ in good]) if good else (np.zeros(0), [], [])
        # within tau already as a conformal map: taken as it is, flattened once after the last
        # round (SLIM lowers the figure); between tau and lim: flattened now to decide
        easy = [j for j, e in enumerate(est) if e <= tau and st[j] is not None]
        easy_set = set(easy)
        cand = [j for j, e in enumerate(est) if e <= lim and j not in easy_set]
        u, f, o = _flatten(vertices, [good[j][0] for j in cand], flatten, [st[j] for j in cand])
        acc = [(good[j][0], good[j][1], u[k], False) for k, j in enumerate(cand) if o[k] and f[k] <= tau]
        acc += [(good[j][0], good[j][1], st[j], True) for j in easy]
        accepted = {t for _, t, _, _ in acc}
        for t in set(range(len(trial))) - accepted:
            sig = trial[t][2]
            if level[t] >= last_level:
                rejected.add(sig)
            else:
                failed[sig] = int(level[t]) + 1
        if not accepted:
            continue
        drop = {i for t in accepted for i in trial[t][:2]}
        keep_i = [i for i in range(n_c) if i not in drop]
        charts = [charts[i] for i in keep_i] + [m for m, _, _, _ in acc]
        uvs = [uvs[i] for i in keep_i] + [x for _, _, x, _ in acc]
        start = [start[i] for i in keep_i] + [p for _, _, _, p in acc]
        merges += len(accepted)
    polish = [i for i, p in enumerate(start) if p]
    if polish:
        u, f, o = _flatten(vertices, [charts[i] for i in polish], flatten, [uvs[i] for i in polish])
        for k, i in enumerate(polish):
            uvs[i] = u[k] if o[k] else None  # None: the caller's fallback
    return charts, uvs, merges


if __name__ == "__main__":
    from seamgpt.infer.backend.bound import BoundConfig as Bound  # the module's own class, not __main__'s
    from seamgpt.infer.backend.unwrap import UnwrapConfig, unwrap
    from seamgpt.seam_extract.procedural import uv_sphere

    m = uv_sphere()
    for tau in (0.0, 0.2, 0.1):
        r = unwrap(m, None, UnwrapConfig(bound=Bound(max_distortion=tau)))
        print(f"tau {tau}: {r.n_charts} charts, mean {r.distortion.mean:.4f}, worst chart {r.worst_chart:.4f}")
