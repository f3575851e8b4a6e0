"""Packing flattened charts into [0, 1]^2.

xatlas is used as a packer only: the charts arrive with their UVs (`use_input_mesh_uvs`), so
xatlas neither re-cuts nor re-flattens them, it translates and scales them into one atlas
(we rotate them beforehand: xatlas's own rotation can mirror a chart). Its output UVs are
normalised by atlas width and height separately; we undo that and scale both axes by the
larger side, so a chart keeps its aspect ratio. Everything before and after the xatlas call
is one array computation over all charts (no per-chart loop: meshes with a thousand charts are
common). If xatlas does not keep our charts (a different chart count, a flipped face), a simple
shelf packer of our own places them instead.

    python -c "from infer.pack import *; import numpy as np; \
print(shelf_pack([np.array([[0,0],[1,0],[0,1.]])], [np.array([[0,1,2]])], 0.01)[0])"
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from seam_extract.geometry import signed_uv_areas


MIN_TEXELS = 2.0  # charts narrower than this in the atlas are enlarged for xatlas (see xatlas_pack)


@dataclass(frozen=True)
class PackConfig:
    packer: str = "xatlas"  # xatlas | shelf
    margin: float = 0.004  # gap around each chart, as a fraction of the atlas side
    # xatlas atlas size in texels (margin in texels = margin * resolution); 512 packs about 3x
    # faster than 1024 and fills the square within a few percent of it (spot, Duck, barracks)
    resolution: int = 512
    rotate: bool = True  # pre-rotate charts to their minimum-area rectangle before packing
    brute_force: bool = False

    def __post_init__(self) -> None:
        if self.packer not in ("xatlas", "shelf"):
            raise ValueError(f"packer must be xatlas or shelf, got {self.packer!r}")
        if not (0 <= self.margin < 0.25):
            raise ValueError(f"margin must be in [0, 0.25), got {self.margin}")
        if not (16 <= self.resolution <= 16384):
            raise ValueError(f"resolution must be in [16, 16384], got {self.resolution}")

    def to_dict(self) -> dict:
        return asdict(self)


def shelf_pack(uvs: list[np.ndarray], faces: list[np.ndarray] | None, margin: float) -> list[np.ndarray]:
    """Place each chart's bounding box on shelves in a square; returns the moved UVs in [0, 1]^2.

    uvs : list of (n_i, 2) float64; faces : unused (kept for the packers' common signature)
    margin : gap around each chart as a fraction of the final side
    """
    if not uvs:
        return []
    lo = np.array([u.min(0) for u in uvs])
    size = np.maximum(np.array([u.max(0) for u in uvs]) - lo, 1e-12)  # (C, 2)
    order = np.argsort(-size[:, 1], kind="stable")
    side = float(np.sqrt(size.prod(axis=1).sum())) * 1.1
    for _ in range(3):  # the gap depends on the side it produces: settle it in a few passes
        gap = margin * side
        width = max(side, float(size[:, 0].max()) + 2 * gap)
        pos = np.zeros((len(uvs), 2))
        x = y = gap
        shelf_h = 0.0
        for i in order:
            w, h = size[i]
            if x + w + gap > width and x > gap:
                x = gap
                y += shelf_h + gap
                shelf_h = 0.0
            pos[i] = (x, y)
            x += w + gap
            shelf_h = max(shelf_h, h)
        new_side = max(width, y + shelf_h + gap)
        if abs(new_side - side) <= 0.01 * side:
            side = new_side
            break
        side = new_side
    side = max(side, float((pos + size).max()) + gap)
    return [(u - l + p) / side for u, l, p in zip(uvs, lo, pos)]


def _boundary_vertices(faces: np.ndarray, n: int) -> np.ndarray:
    """(n,) bool: vertices on an edge that only one face uses (the convex hull of a flattened
    disk lies on its boundary, so the rotation search needs only these)."""
    e = np.sort(np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
    key, count = np.unique(e[:, 0] * n + e[:, 1], return_counts=True)
    key = key[count == 1]
    out = np.zeros(n, bool)
    out[key // n] = True
    out[key % n] = True
    return out


def _rotate_all(uv: np.ndarray, faces: np.ndarray, vc: np.ndarray, n_c: int) -> np.ndarray:
    """Every chart rotated (never mirrored) so that its minimum-area bounding rectangle is
    axis-aligned, long side along u: xatlas then packs it without rotating it itself.

    uv : (N, 2) float64 all charts' UVs, vertices grouped by chart; faces : (F, 3) int64 into uv
    vc : (N,) int64 chart of each vertex, ascending; returns (N, 2) float64, each chart centred

    All charts at once, no per-chart hull: the box area is scanned over 24 angles in [0, 90)
    degrees on the boundary vertices, then refined twice around the best (to ~0.06 degrees; the
    exact optimum, a hull edge's direction, is at most that far off).
    """
    cnt = np.bincount(vc, minlength=n_c)
    cen = np.stack([np.bincount(vc, uv[:, 0], minlength=n_c), np.bincount(vc, uv[:, 1], minlength=n_c)], 1)
    c = uv - (cen / np.maximum(cnt, 1)[:, None])[vc]
    on_b = _boundary_vertices(faces, len(uv))
    has_b = np.bincount(vc[on_b], minlength=n_c) > 0
    on_b |= ~has_b[vc]  # no boundary found (cannot happen for a disk): every vertex counts
    cb, vb = c[on_b], vc[on_b]
    starts = np.searchsorted(vb, np.arange(n_c))

    def box(theta: np.ndarray):  # theta (C, K) -> widths, heights (C, K)
        cos, sin = np.cos(theta)[vb], np.sin(theta)[vb]  # (nb, K)
        x = cb[:, [0]] * cos + cb[:, [1]] * sin
        y = -cb[:, [0]] * sin + cb[:, [1]] * cos
        w = np.maximum.reduceat(x, starts, axis=0) - np.minimum.reduceat(x, starts, axis=0)
        h = np.maximum.reduceat(y, starts, axis=0) - np.minimum.reduceat(y, starts, axis=0)
        return w, h

    step = np.pi / 2 / 24
    theta = np.broadcast_to(np.arange(24) * step, (n_c, 24))
    rows = np.arange(n_c)
    for k in range(3):
        w, h = box(theta)
        best = np.argmin(w * h, axis=1)
        t_best = theta[rows, best]
        if k < 2:
            theta = t_best[:, None] + np.linspace(-step, step, 17)[None, :]
            step = step / 8
    t = t_best[vc]
    x = c[:, 0] * np.cos(t) + c[:, 1] * np.sin(t)
    y = -c[:, 0] * np.sin(t) + c[:, 1] * np.cos(t)
    tall = (h[rows, best] > w[rows, best])[vc]
    return np.stack([np.where(tall, -y, x), np.where(tall, x, y)], axis=1)  # a quarter turn where tall


def _spread(uv: np.ndarray, vc: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """(N, 2) the charts translated apart, none touching another: rows of sqrt(C) charts by
    decreasing size. xatlas merges charts whose corners coincide in position and UV, which
    happens when many tiny charts all sit at the origin (chair_model.obj: 12747 one-face charts
    came back as 12696); only the translation changes, so the layout stays compact and float32
    keeps the small charts' shapes."""
    lo, hi = np.minimum.reduceat(uv, starts, axis=0), np.maximum.reduceat(uv, starts, axis=0)
    ext = hi - lo  # (C, 2)
    n_c = len(ext)
    gap = 0.05 * float(ext.max(1).mean()) + 1e-9 * float(ext.max()) + 1e-30
    order = np.argsort(-ext.max(1), kind="stable")
    per_row = max(1, int(np.ceil(np.sqrt(n_c))))
    row = np.arange(n_c) // per_row
    w = ext[order, 0] + gap
    x_end = np.cumsum(w)
    row_start = np.flatnonzero(np.r_[True, np.diff(row) > 0])
    x = x_end - w - np.repeat(x_end[row_start] - w[row_start], np.diff(np.r_[row_start, n_c]))
    row_h = np.maximum.reduceat(ext[order, 1], row_start) + gap
    y = (np.cumsum(row_h) - row_h)[row]
    pos = np.zeros((n_c, 2))
    pos[order] = np.stack([x, y], 1)
    return uv - lo[vc] + pos[vc]


def xatlas_pack(positions: list[np.ndarray], uvs: list[np.ndarray], faces: list[np.ndarray], config: PackConfig) -> list[np.ndarray] | None:
    """Pack with xatlas; None when xatlas did not keep our charts as they are.

    positions are not used (xatlas is shown the flat charts, see below); kept for the packers'
    common signature.

    xatlas's own chart rotation may transpose a chart (a mirror image: every face flipped), so
    charts are pre-rotated here (minimum-area rectangle) and xatlas only translates and scales.
    """
    import xatlas

    n_c = len(uvs)
    nv = np.array([len(u) for u in uvs])
    offs = np.concatenate([[0], np.cumsum(nv)])
    starts = offs[:-1]
    vc = np.repeat(np.arange(n_c), nv)
    idx = np.concatenate([f + o for f, o in zip(faces, starts)]).astype(np.int64)
    uv = np.concatenate(uvs).astype(np.float64)
    if config.rotate:
        uv = _rotate_all(uv, idx, vc, n_c)
    # resolution 0 asks xatlas for exactly one atlas (with a resolution it opens a second one
    # when the charts do not fit, e.g. thousands of one-face charts); texels per unit are set
    # so that the charts fill about 60% of a resolution x resolution square
    total = float(np.abs(signed_uv_areas(uv[idx])).sum())
    tpu = float(config.resolution * np.sqrt(0.6 / max(total, 1e-300)))
    plo, phi = np.minimum.reduceat(uv, starts, axis=0), np.maximum.reduceat(uv, starts, axis=0)
    pc = (plo + phi) / 2
    # a chart under MIN_TEXELS wide or high goes to xatlas stretched along that side (one-face
    # charts and needles of chair_model.obj came back with zero area, or merged); its true-size
    # copy is put in the middle of the slot xatlas gives it
    grow = np.maximum(1.0, MIN_TEXELS / np.maximum((phi - plo) * tpu, 1e-300))  # (C, 2)
    grown = (grow > 1).any(1)
    big = pc[vc] + (uv - pc[vc]) * grow[vc]
    # xatlas sees the spread charts as both positions and UVs, in units where the atlas is
    # about 1e6 square units: it scales a chart by its 3D over UV area (1 here, as for the
    # real charts, flattened at their 3D area) and takes faces of small absolute 3D area for
    # degenerate (chair_model.obj: 32 faces of ~3e-8 came back at UV 0, in no chart)
    unit = 1e3 / max(np.sqrt(total), 1e-300)
    spread = _spread(big, vc, starts) * unit
    tpu /= unit
    flat = np.concatenate([spread, np.zeros((len(spread), 1))], axis=1).astype(np.float32)
    atlas = xatlas.Atlas()
    atlas.add_mesh(flat, idx.astype(np.uint32), uvs=spread.astype(np.float32))
    co = xatlas.ChartOptions()
    co.use_input_mesh_uvs = True
    po = xatlas.PackOptions()
    po.resolution = 0
    po.texels_per_unit = tpu
    padding = int(round(config.margin * config.resolution))
    po.padding = padding
    po.rotate_charts = False
    po.rotate_charts_to_axis = False
    po.bruteForce = config.brute_force
    atlas.generate(co, po)
    if atlas.atlas_count != 1 or atlas.chart_count != n_c:
        return None
    vmap, out_idx, out_uv = atlas[0]
    if not np.array_equal(vmap[out_idx].astype(np.int64), idx):
        return None
    side = float(max(atlas.width, atlas.height))
    out_uv = out_uv.astype(np.float64) * np.array([atlas.width, atlas.height]) / side
    # per original vertex: every copy xatlas made carries the same UV inside one chart
    q = np.zeros_like(uv)
    q[vmap.astype(np.int64)] = out_uv
    if not np.isfinite(q).all():
        return None
    # xatlas scales each chart by its own texel-rounded factor per axis (up to ~1.5% apart at
    # 512 texels on small charts). Put every chart back to one common, isotropic scale about
    # its box centre: that moves a point by at most about one texel, so it is done only where
    # the move stays under half the padding (no chart can reach a neighbour).
    qlo, qhi = np.minimum.reduceat(q, starts, axis=0), np.maximum.reduceat(q, starts, axis=0)
    span = (phi - plo) * grow
    scale = np.where(span > 0, (qhi - qlo) / np.maximum(span, 1e-300), np.inf)
    s = scale.min(axis=1)
    s_common = float(np.median(s[np.isfinite(s)])) if np.isfinite(s).any() else 1.0
    s_common = min(s_common, float(s[np.isfinite(s)].min())) if np.isfinite(s).any() else 1.0
    qc = (qlo + qhi) / 2
    r = qc[vc] + (uv - pc[vc]) * s_common
    move = np.maximum.reduceat(np.linalg.norm(r - q, axis=1), starts) * side  # texels
    # an enlarged chart's true-size copy lies inside its slot, whatever the move
    keep = ((move <= 0.5 * padding) | grown)[vc]
    out = np.where(keep[:, None], r, q)
    if not (signed_uv_areas(out[idx]) > 0).all():
        return None
    return _into_unit_square(np.split(out, offs[1:-1]))


def _into_unit_square(uvs: list[np.ndarray]) -> list[np.ndarray]:
    """One uniform shift and scale of the whole atlas so that it lies in [0, 1]^2."""
    allp = np.concatenate(uvs)
    lo, hi = allp.min(0), allp.max(0)
    if lo.min() >= 0 and hi.max() <= 1:
        return uvs
    shift = np.minimum(lo, 0)
    span = max(float((hi - shift).max()), 1e-300)
    k = min(1.0, 1.0 / span)
    return [(u - shift) * k for u in uvs]


def pack_charts(positions: list[np.ndarray], uvs: list[np.ndarray], faces: list[np.ndarray], config: PackConfig = PackConfig()) -> tuple[list[np.ndarray], str]:
    """Pack charts into [0, 1]^2; returns (packed UVs per chart, packer actually used)."""
    if config.packer == "xatlas":
        try:
            out = xatlas_pack(positions, uvs, faces, config)
        except ImportError as exc:
            raise ImportError("xatlas is needed for packing: pip install 'xatlas>=0.0.9,<0.1'") from exc
        if out is not None:
            return out, "xatlas"
    return shelf_pack(uvs, faces, config.margin), "shelf"
