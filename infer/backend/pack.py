"""Packing flattened charts into [0, 1]^2.

Packers (`PackConfig.packer`):
    best     the default: the skyline and xatlas's packer on the same charts, the atlas with the
             higher packing efficiency (UV area over the UVs' bounding rectangle) kept. On auto's
             few, irregular charts xatlas's bitmap packer nests them tighter (FAM, tau 0.15:
             median 0.48 against the skyline's 0.40); on many small charts the skyline wins.
    skyline  ours: each chart turned to its minimum-area rectangle, the rectangles
             placed bottom-left on a skyline (a quarter turn allowed), the strip width chosen so
             that the atlas comes out square. A Python loop over charts with array work inside:
             on the shared meshes about 5 ms for 10 charts, 25 ms for 160 and 60 ms for 1,000,
             where the xatlas packing call took 50-120, 140 and 200-400 ms for the same charts.
    xatlas   xatlas's bitmap packer (below)
    shelf    rows of bounding boxes, the simplest fallback

xatlas is used as a packer only: the charts arrive with their UVs (`use_input_mesh_uvs`), so
xatlas neither re-cuts nor re-flattens them, it translates and scales them into one atlas
(we rotate them beforehand: xatlas's own rotation can mirror a chart). Its output UVs are
normalised by atlas width and height separately; we undo that and scale both axes by the
larger side, so a chart keeps its aspect ratio. Everything before and after the xatlas call
is one array computation over all charts (no per-chart loop: meshes with a thousand charts are
common). If xatlas does not keep our charts (a different chart count, a flipped face), a simple
shelf packer of our own places them instead.

    python -c "from seamgpt.infer.backend.pack import *; import numpy as np; \
print(skyline_pack([np.array([[0,0],[1,0],[0,1.]])], [np.array([[0,1,2]])], 0.01)[0])"
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from seamgpt.seam_extract.geometry import signed_uv_areas


PACKERS = ("best", "skyline", "xatlas", "shelf")
FEW = 8  # charts with at most this many boundary vertices get the exact rotation (see _rotate_all)
MIN_TEXELS = 2.0  # charts narrower than this in the atlas are enlarged for xatlas (see xatlas_pack)


@dataclass(frozen=True)
class PackConfig:
    packer: str = "best"  # best | skyline | xatlas | shelf
    margin: float = 0.004  # gap around each chart, as a fraction of the atlas side
    # xatlas atlas size in texels (margin in texels = margin * resolution); 512 packs about 3x
    # faster than 1024 and fills the square within a few percent of it (spot, Duck, barracks)
    resolution: int = 512
    rotate: bool = True  # pre-rotate charts to their minimum-area rectangle before packing
    brute_force: bool = False

    def __post_init__(self) -> None:
        if self.packer not in PACKERS:
            raise ValueError(f"packer must be one of {PACKERS}, got {self.packer!r}")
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
    axis-aligned, long side along u: a packer then places it as a box.

    uv : (N, 2) float64 all charts' UVs, vertices grouped by chart; faces : (F, 3) int64 into uv
    vc : (N,) int64 chart of each vertex, ascending; returns (N, 2) float64, each chart centred

    All charts at once, no per-chart hull. The optimum is aligned with a hull edge, so a chart
    with at most `FEW` boundary vertices (triangles, quads: most charts of a many-chart mesh)
    tries the direction of every pair of them, exactly. Larger charts scan 24 angles in [0, 90)
    degrees, then refine twice around the best (to ~0.06 degrees), on the boundary vertices
    extreme along one of 32 directions (the hull's corners, or next to them: a vertex missed
    there could only shift the angle found, never let a chart out of its box, which comes from
    all vertices).
    """
    cnt = np.bincount(vc, minlength=n_c)
    cen = np.stack([np.bincount(vc, uv[:, 0], minlength=n_c), np.bincount(vc, uv[:, 1], minlength=n_c)], 1)
    c = uv - (cen / np.maximum(cnt, 1)[:, None])[vc]
    on_b = _boundary_vertices(faces, len(uv))
    has_b = np.bincount(vc[on_b], minlength=n_c) > 0
    on_b |= ~has_b[vc]  # no boundary found (cannot happen for a disk): every vertex counts
    n_b = np.bincount(vc[on_b], minlength=n_c)
    t_best = np.zeros(n_c)
    tall = np.zeros(n_c, bool)

    few = n_b <= FEW
    lo_b = 0
    for size in (3, 4, 6, FEW):  # buckets by boundary size: a triangle tries 3 pairs, not 28
        bucket = few & (n_b > lo_b) & (n_b <= size)
        lo_b = size
        if not bucket.any():
            continue
        # dense (C', size) boundary points, short charts padded with their first point
        sel = on_b & bucket[vc]
        pts, ch = c[sel], vc[sel]
        ids = np.flatnonzero(bucket)
        row = np.searchsorted(ids, ch)
        first = np.searchsorted(ch, ids)
        dense = np.repeat(pts[first][:, None, :], size, axis=1)
        dense[row, np.arange(len(ch)) - first[row]] = pts
        i, j = np.triu_indices(size, 1)
        d = dense[:, j] - dense[:, i]  # (C', P, 2) every pair's direction
        theta = np.mod(np.arctan2(d[..., 1], d[..., 0]), np.pi / 2)
        cos, sin = np.cos(theta)[..., None], np.sin(theta)[..., None]  # (C', P, 1)
        x = dense[:, None, :, 0] * cos + dense[:, None, :, 1] * sin  # (C', P, size)
        y = dense[:, None, :, 1] * cos - dense[:, None, :, 0] * sin
        w = x.max(2) - x.min(2)
        h = y.max(2) - y.min(2)
        best = np.argmin(w * h, axis=1)
        r = np.arange(len(ids))
        t_best[ids] = theta[r, best]
        tall[ids] = h[r, best] > w[r, best]

    many = np.flatnonzero(~few)
    if len(many):
        sel = on_b & ~few[vc]
        cb, vb = c[sel], np.searchsorted(many, vc[sel])  # chart ids 0..len(many)-1
        m = len(many)
        starts = np.searchsorted(vb, np.arange(m))
        ang = np.arange(16) * (np.pi / 16)
        proj = np.cos(ang)[:, None] * cb[:, 0] + np.sin(ang)[:, None] * cb[:, 1]  # (16, nb)
        hi = np.maximum.reduceat(proj, starts, axis=1)[:, vb]
        lo = np.minimum.reduceat(proj, starts, axis=1)[:, vb]
        ext = ((proj == hi) | (proj == lo)).any(0)
        cb, vb = cb[ext], vb[ext]
        starts = np.searchsorted(vb, np.arange(m))
        cx, cy = cb[:, 0], cb[:, 1]

        def box(theta: np.ndarray):  # theta (m, K) -> widths, heights (m, K)
            cos, sin = np.cos(theta).T[:, vb], np.sin(theta).T[:, vb]  # (K, nb)
            x = cx * cos + cy * sin
            y = cy * cos - cx * sin
            w = np.maximum.reduceat(x, starts, axis=1) - np.minimum.reduceat(x, starts, axis=1)
            h = np.maximum.reduceat(y, starts, axis=1) - np.minimum.reduceat(y, starts, axis=1)
            return w.T, h.T

        step = np.pi / 2 / 24
        theta = np.broadcast_to(np.arange(24) * step, (m, 24))
        rows = np.arange(m)
        for k in range(3):
            w, h = box(theta)
            best = np.argmin(w * h, axis=1)
            tb = theta[rows, best]
            if k < 2:
                theta = tb[:, None] + np.linspace(-step, step, 17)[None, :]
                step = step / 8
        t_best[many] = tb
        tall[many] = h[rows, best] > w[rows, best]
    t = t_best[vc]
    x = c[:, 0] * np.cos(t) + c[:, 1] * np.sin(t)
    y = -c[:, 0] * np.sin(t) + c[:, 1] * np.cos(t)
    tall = tall[vc]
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


def _skyline(size: np.ndarray, width: float, turnable: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Bottom-left skyline placement of boxes in a strip of `width`.

    size : (C, 2) float64 box sizes (gaps included), each fitting the strip in an allowed
    orientation; turnable : (C,) bool, may be placed a quarter-turned. Boxes go largest side
    first; each takes, over its orientations, the position where its top ends lowest (then
    leftmost). returns (pos (C, 2) lower-left corners, turned (C,) bool, height)
    """
    n_c = len(size)
    pos = np.zeros((n_c, 2))
    turned = np.zeros(n_c, bool)
    # skyline segment k spans [xs[k], xs[k + 1]) (the last one to width) at height ys[k]
    xs, ys = [0.0], [0.0]
    order = np.lexsort((-size.min(1), -size.max(1)))
    eps = 1e-12 * width
    for i, a, b, t in zip(order.tolist(), size[order, 0].tolist(), size[order, 1].tolist(), turnable[order].tolist()):
        best_top, best = np.inf, None
        for w, h, turn in ((a, b, False), (b, a, True)) if (t and a != b) else ((a, b, False),):
            k = len(xs)
            for s in range(k):
                x_end = xs[s] + w
                if x_end > width + eps:
                    break  # starts only grow
                y, j = ys[s], s
                while j + 1 < k and xs[j + 1] < x_end - eps:
                    j += 1
                    if ys[j] > y:
                        y = ys[j]
                if y + h < best_top - eps:
                    best_top, best = y + h, (s, j, w, h, turn)
        s, j, w, h, turn = best
        x0, x1 = xs[s], xs[s] + w
        pos[i] = (x0, best_top - h)
        turned[i] = turn
        seg_end = xs[j + 1] if j + 1 < len(xs) else width
        nx, ny = [x0], [best_top]
        if x1 < seg_end - eps:  # the last covered segment sticks out on the right
            nx.append(x1)
            ny.append(ys[j])
        if s > 0 and ys[s - 1] == best_top:  # merge with an equal left neighbour
            nx, ny = nx[1:], ny[1:]
        xs[s : j + 1] = nx
        ys[s : j + 1] = ny
    height = float((pos[:, 1] + np.where(turned, size[:, 0], size[:, 1])).max()) if n_c else 0.0
    return pos, turned, height


def _tiles(size: np.ndarray, small: np.ndarray, tile: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Small boxes gathered into tiles of width `tile` by rows (tallest first), so that the
    skyline places a few tiles instead of thousands of specks (chair_model.obj: 12747 charts).

    size : (C, 2) box sizes; small : (C,) bool, the boxes to gather (each at most `tile` wide)
    returns (tile of each box (C,) int64, -1 for the others; offset of each box in its tile
    (C, 2); tile sizes (T, 2))
    """
    which = np.full(len(size), -1, np.int64)
    off = np.zeros((len(size), 2))
    idx = np.flatnonzero(small)
    idx = idx[np.argsort(-size[idx, 1], kind="stable")]
    tiles = []
    x = y = row_h = width = 0.0
    for i, w, h in zip(idx.tolist(), size[idx, 0].tolist(), size[idx, 1].tolist()):
        if x + w > tile:  # next row
            y += row_h
            x = row_h = 0.0
        if y + h > tile and y > 0:  # next tile
            tiles.append((width, y + row_h if x > 0 else y))
            x = y = row_h = width = 0.0
        which[i] = len(tiles)
        off[i] = (x, y)
        x += w
        row_h = max(row_h, h)
        width = max(width, x)
    if len(idx):
        tiles.append((width, y + row_h))
    return which, off, np.array(tiles, np.float64).reshape(-1, 2)


def skyline_pack(uvs: list[np.ndarray], faces: list[np.ndarray], margin: float, rotate: bool = True) -> list[np.ndarray]:
    """Our packer: charts turned to their minimum-area rectangle (`_rotate_all`), then placed on
    a skyline (`_skyline`) in a strip whose width is searched so that the atlas is about square;
    charts much smaller than the atlas go in tiles first (`_tiles`).

    uvs : list of (n_i, 2) float64; faces : list of (m_i, 3) int64
    margin : gap between charts and around the atlas, as a fraction of the final side
    returns the moved UVs in [0, 1]^2: a rotation and translation per chart, one common scale
    """
    n_c = len(uvs)
    if n_c == 0:
        return []
    nv = np.array([len(u) for u in uvs])
    offs = np.concatenate([[0], np.cumsum(nv)])
    starts = offs[:-1]
    vc = np.repeat(np.arange(n_c), nv)
    uv = np.concatenate(uvs).astype(np.float64)
    if rotate:
        idx = np.concatenate([f + o for f, o in zip(faces, starts)]).astype(np.int64)
        uv = _rotate_all(uv, idx, vc, n_c)
    lo = np.minimum.reduceat(uv, starts, axis=0)
    ext = np.maximum(np.maximum.reduceat(uv, starts, axis=0) - lo, 0.0)  # (C, 2)
    side = max(np.sqrt(float(ext.prod(1).sum())) / 0.8, float(ext.min(1).max()), 1e-300)
    best = None
    # the gap is a fraction of the side it produces, and the side depends on the strip width:
    # up to three passes, each from the last one's side and aspect, the smallest atlas kept
    width = None
    gap = None
    for _ in range(3):
        if gap is None or abs(margin * side - gap) > 0.1 * gap:  # else the last pass's tiles still do
            gap = margin * side
            size = ext + gap
            tile = side / 8
            small = size.max(1) <= tile / 3
            if small.sum() < 32:
                small[:] = False
            which, t_off, t_size = _tiles(size, small, tile)
        n_big = int((~small).sum())
        boxes = np.concatenate([size[~small], t_size])
        turnable = np.r_[np.ones(n_big, bool), np.zeros(len(t_size), bool)]
        width = max(width or side - gap, float(np.where(turnable, boxes.min(1), boxes[:, 0]).max()))
        b_pos, b_turn, height = _skyline(boxes, width, turnable)
        new_side = max(width, height) + gap
        pos = np.zeros((n_c, 2))
        turned = np.zeros(n_c, bool)
        pos[~small] = b_pos[:n_big]
        turned[~small] = b_turn[:n_big]
        pos[small] = b_pos[n_big:][which[small]] + t_off[small]
        if best is None or new_side < best[0]:
            best = (new_side, gap, pos, turned)
        # square within 5%, and the gap within 10% of what the side asks for
        if abs(height - width) <= 0.05 * width and abs(margin * new_side - gap) <= 0.1 * gap:
            break
        width = float(np.sqrt(width * height))
        side = new_side
    side, gap, pos, turned = best
    local = uv - lo[vc]
    t = turned[vc]
    # a quarter turn (x, y) -> (h - y, x) keeps the box at the origin and never mirrors
    local = np.where(t[:, None], np.stack([ext[vc, 1] - local[:, 1], local[:, 0]], 1), local)
    out = (local + pos[vc] + gap) / side
    return np.split(out, offs[1:-1])


def _rigid(before: list[np.ndarray], after: list[np.ndarray], faces: list[np.ndarray], tol: float = 1e-5) -> bool:
    """Every chart moved by a rotation, a translation and one common scale (no chart scaled on
    its own, none sheared): the bound's figures hold in the packed atlas."""
    f = np.concatenate([fc + o for fc, o in zip(faces, np.cumsum([0] + [len(u) for u in before])[:-1])])
    a, b = np.concatenate(before), np.concatenate(after)
    la = np.linalg.norm(a[f[:, [1, 2, 0]]] - a[f], axis=2)
    lb = np.linalg.norm(b[f[:, [1, 2, 0]]] - b[f], axis=2)
    ok = la > 1e-12 * max(float(la.max()), 1e-300)
    r = lb[ok] / la[ok]
    return bool(len(r) == 0 or (r.max() - r.min()) <= tol * r.max())


def pack_charts(positions: list[np.ndarray] | None, uvs: list[np.ndarray], faces: list[np.ndarray], config: PackConfig = PackConfig()) -> tuple[list[np.ndarray], str]:
    """Pack charts into [0, 1]^2; returns (packed UVs per chart, packer actually used).

    positions (the charts' 3D vertices) are read by no packer: None is fine."""
    if config.packer == "best":
        from dataclasses import replace

        from seamgpt.infer.backend.metrics import packing_efficiency

        sky = skyline_pack(uvs, faces, config.margin, config.rotate)
        try:
            xa = xatlas_pack(positions, uvs, faces, replace(config, packer="xatlas"))
        except ImportError:
            xa = None
        if xa is None or not _rigid(uvs, xa, faces):
            return sky, "skyline"

        def eff(packed):
            return packing_efficiency(np.concatenate([p[f] for p, f in zip(packed, faces)]))

        return (xa, "xatlas") if eff(xa) > eff(sky) else (sky, "skyline")
    if config.packer == "skyline":
        return skyline_pack(uvs, faces, config.margin, config.rotate), "skyline"
    if config.packer == "xatlas":
        try:
            out = xatlas_pack(positions, uvs, faces, config)
        except ImportError as exc:
            raise ImportError("xatlas is needed for packing: pip install 'xatlas>=0.0.9,<0.1'") from exc
        if out is not None:
            return out, "xatlas"
    return shelf_pack(uvs, faces, config.margin), "shelf"
