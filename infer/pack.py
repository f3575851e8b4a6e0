"""Packing flattened charts into [0, 1]^2.

xatlas is used as a packer only: the charts arrive with their UVs (`use_input_mesh_uvs`), so
xatlas neither re-cuts nor re-flattens them, it translates and scales them into one atlas
(we rotate them beforehand: xatlas's own rotation can mirror a chart). Its output UVs are
normalised by atlas width and height separately; we undo that and scale both axes by the
larger side, so a chart keeps its aspect ratio. If xatlas does not keep our charts (a
different chart count, a flipped face), a simple shelf packer of our own places them instead.

    python -c "from infer.pack import *; import numpy as np; \
print(shelf_pack([np.array([[0,0],[1,0],[0,1.]])], [np.array([[0,1,2]])], 0.01)[0])"
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from infer.flatten import signed_areas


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


def _min_area_rotation(uv: np.ndarray) -> np.ndarray:
    """The chart rotated (never mirrored) so its minimum-area bounding rectangle is axis-aligned,
    long side along u: xatlas then packs it without rotating it itself."""
    from scipy.spatial import ConvexHull, QhullError

    c = uv - uv.mean(0)
    try:
        hull = c[ConvexHull(c).vertices]
    except (QhullError, ValueError):
        return c
    e = np.roll(hull, -1, axis=0) - hull
    angles = np.unique(np.mod(np.arctan2(e[:, 1], e[:, 0]), np.pi / 2))
    cos, sin = np.cos(angles), np.sin(angles)
    # hull in every candidate frame at once: (A, H)
    x = hull[:, 0][None] * cos[:, None] + hull[:, 1][None] * sin[:, None]
    y = -hull[:, 0][None] * sin[:, None] + hull[:, 1][None] * cos[:, None]
    w, h = np.ptp(x, axis=1), np.ptp(y, axis=1)
    k = int(np.argmin(w * h))
    rot = np.array([[cos[k], sin[k]], [-sin[k], cos[k]]])
    r = c @ rot.T
    if h[k] > w[k]:
        r = np.stack([-r[:, 1], r[:, 0]], axis=1)  # a quarter turn
    return r


def _rotate_small(uvs: list[np.ndarray], k: int) -> list[np.ndarray]:
    """`_min_area_rotation` for many charts of <= k vertices in one array computation: the
    candidate directions are all vertex pairs (a superset of the hull edges)."""
    n = np.array([len(u) for u in uvs])
    flat = np.concatenate(uvs)
    start = np.concatenate([[0], np.cumsum(n)[:-1]])
    # pad each chart to k points by repeating its first vertex (extents do not change)
    slot = np.arange(k)[None, :]
    c = flat[np.where(slot < n[:, None], start[:, None] + slot, start[:, None])]  # (C, k, 2)
    c = c - c.mean(axis=1, keepdims=True)
    i, j = np.triu_indices(k, 1)
    d = c[:, j] - c[:, i]  # (C, P, 2)
    ang = np.mod(np.arctan2(d[..., 1], d[..., 0]), np.pi / 2)
    cos, sin = np.cos(ang), np.sin(ang)
    x = c[:, None, :, 0] * cos[..., None] + c[:, None, :, 1] * sin[..., None]  # (C, P, k)
    y = -c[:, None, :, 0] * sin[..., None] + c[:, None, :, 1] * cos[..., None]
    w, h = np.ptp(x, axis=2), np.ptp(y, axis=2)
    best = np.argmin(w * h, axis=1)
    rows = np.arange(len(uvs))
    cb, sb = cos[rows, best], sin[rows, best]
    # rotate every vertex by its chart's best angle (plus a quarter turn where the box is tall)
    ch = np.repeat(rows, n)
    v = flat - np.repeat(flat[start], n, axis=0)
    x = v[:, 0] * cb[ch] + v[:, 1] * sb[ch]
    y = -v[:, 0] * sb[ch] + v[:, 1] * cb[ch]
    tall = (h[rows, best] > w[rows, best])[ch]
    r = np.stack([np.where(tall, -y, x), np.where(tall, x, y)], axis=1)
    return np.split(r, np.cumsum(n)[:-1])


def _rotate_all(uvs: list[np.ndarray], small: int = 8) -> list[np.ndarray]:
    out: list[np.ndarray | None] = [None] * len(uvs)
    few = [i for i, u in enumerate(uvs) if len(u) <= small]
    if few:
        for i, r in zip(few, _rotate_small([uvs[i] for i in few], small)):
            out[i] = r
    for i, u in enumerate(uvs):
        if out[i] is None:
            out[i] = _min_area_rotation(u)
    return out


def xatlas_pack(positions: list[np.ndarray], uvs: list[np.ndarray], faces: list[np.ndarray], config: PackConfig) -> list[np.ndarray] | None:
    """Pack with xatlas; None when xatlas did not keep our charts as they are.

    xatlas's own chart rotation may transpose a chart (a mirror image: every face flipped), so
    charts are pre-rotated here (minimum-area rectangle) and xatlas only translates and scales.
    """
    import xatlas

    if config.rotate:
        uvs = _rotate_all(uvs)
    offs = np.cumsum([0] + [len(u) for u in uvs])
    pos = np.concatenate(positions).astype(np.float32)
    uv = np.concatenate(uvs)
    # the charts go in already apart (a shelf layout, scaled back to their own units): xatlas
    # merges charts whose corners coincide in position and UV, which happens when many tiny
    # charts all start at the origin (chair_model.obj: 12747 one-face charts came back as 12696)
    spread = shelf_pack(uvs, faces, 0.2 / np.sqrt(len(uvs) + 1))  # apart, never touching
    side = max(float(np.sqrt(sum(np.ptp(u, axis=0).prod() for u in uvs))), 1e-12) * 2
    uv32 = (np.concatenate(spread) * side).astype(np.float32)
    idx = np.concatenate([f + o for f, o in zip(faces, offs[:-1])]).astype(np.uint32)
    atlas = xatlas.Atlas()
    atlas.add_mesh(pos, idx, uvs=uv32)
    co = xatlas.ChartOptions()
    co.use_input_mesh_uvs = True
    po = xatlas.PackOptions()
    # resolution 0 asks xatlas for exactly one atlas (with a resolution it opens a second one
    # when the charts do not fit, e.g. thousands of one-face charts); texels per unit are set
    # so that the charts fill about 60% of a resolution x resolution square
    po.resolution = 0
    total = float(sum(np.abs(signed_areas(u, f)).sum() for u, f in zip(uvs, faces)))
    po.texels_per_unit = float(config.resolution * np.sqrt(0.6 / max(total, 1e-300)))
    padding = int(round(config.margin * config.resolution))
    po.padding = padding
    po.rotate_charts = False
    po.rotate_charts_to_axis = False
    po.bruteForce = config.brute_force
    atlas.generate(co, po)
    if atlas.atlas_count != 1 or atlas.chart_count != len(uvs):
        return None
    vmap, out_idx, out_uv = atlas[0]
    if not np.array_equal(vmap[out_idx].astype(np.int64), idx.astype(np.int64)):
        return None
    side = float(max(atlas.width, atlas.height))
    out_uv = out_uv.astype(np.float64) * np.array([atlas.width, atlas.height]) / side
    # per original vertex: every copy xatlas made carries the same UV inside one chart
    q = np.zeros_like(uv)
    q[vmap.astype(np.int64)] = out_uv
    allf = idx.astype(np.int64)
    if not np.isfinite(q).all() or not (signed_areas(q, allf) > 0).all():
        return None
    # xatlas scales each chart by its own texel-rounded factor per axis (up to ~1.5% apart at
    # 512 texels on small charts). Put every chart back to one common, isotropic scale about
    # its box centre: that moves a point by at most about one texel, so it is done only where
    # the move stays under half the padding (no chart can reach a neighbour).
    n_c = len(uvs)
    starts = offs[:-1]
    plo, phi = np.minimum.reduceat(uv, starts, axis=0), np.maximum.reduceat(uv, starts, axis=0)
    qlo, qhi = np.minimum.reduceat(q, starts, axis=0), np.maximum.reduceat(q, starts, axis=0)
    span = phi - plo
    scale = np.where(span > 0, (qhi - qlo) / np.maximum(span, 1e-300), np.inf)
    s = scale.min(axis=1)
    s_common = float(np.median(s[np.isfinite(s)])) if np.isfinite(s).any() else 1.0
    s_common = min(s_common, float(s[np.isfinite(s)].min())) if np.isfinite(s).any() else 1.0
    vc = np.repeat(np.arange(n_c), np.diff(offs))
    pc, qc = (plo + phi) / 2, (qlo + qhi) / 2
    r = qc[vc] + (uv - pc[vc]) * s_common
    move = np.maximum.reduceat(np.linalg.norm(r - q, axis=1), starts) * side  # texels
    keep = (move <= 0.5 * padding)[vc]
    out = np.where(keep[:, None], r, q)
    return _into_unit_square([out[offs[i] : offs[i + 1]] for i in range(n_c)])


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
