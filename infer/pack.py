"""Packing flattened charts into [0, 1]^2.

xatlas is used as a packer only: the charts arrive with their UVs (`use_input_mesh_uvs`), so
xatlas neither re-cuts nor re-flattens them, it rotates, translates and scales them into one
atlas. Its output UVs are normalised by atlas width and height separately; we undo that and
scale both axes by the larger side, so a chart keeps its aspect ratio. If xatlas does not give
one rigid placement per chart (it found a different chart count, or a face flipped), a simple
shelf packer of our own places the charts instead.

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
    rotate: bool = True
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


def shelf_pack(uvs: list[np.ndarray], faces: list[np.ndarray], margin: float) -> list[np.ndarray]:
    """Place each chart's bounding box on shelves in a square; returns the moved UVs in [0, 1]^2.

    uvs : list of (n_i, 2) float64; faces : list of (m_i, 3) int64 (unused, kept for symmetry)
    """
    if not uvs:
        return []
    lo = [u.min(0) for u in uvs]
    size = np.array([u.max(0) - l for u, l in zip(uvs, lo)])  # (C, 2)
    size = np.maximum(size, 1e-12)
    total = float((size + 0).prod(axis=1).sum())
    gap = margin * np.sqrt(total) * 1.2  # margin is relative to the final side, estimate it
    width = max(np.sqrt(total) * 1.15, float(size[:, 0].max()) + 2 * gap)
    order = np.argsort(-size[:, 1], kind="stable")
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
    side = max(width, y + shelf_h + gap)
    return [(u - l + p) / side for u, l, p in zip(uvs, lo, pos)]


def xatlas_pack(positions: list[np.ndarray], uvs: list[np.ndarray], faces: list[np.ndarray], config: PackConfig) -> list[np.ndarray] | None:
    """Pack with xatlas; None when xatlas did not keep our charts as they are."""
    import xatlas

    offs = np.cumsum([0] + [len(u) for u in uvs])
    pos = np.concatenate(positions).astype(np.float32)
    uv = np.concatenate(uvs)
    # xatlas works in float32: shift each chart near the origin first to keep precision
    uv32 = np.concatenate([u - u.min(0) for u in uvs]).astype(np.float32)
    idx = np.concatenate([f + o for f, o in zip(faces, offs[:-1])]).astype(np.uint32)
    atlas = xatlas.Atlas()
    atlas.add_mesh(pos, idx, uvs=uv32)
    co = xatlas.ChartOptions()
    co.use_input_mesh_uvs = True
    po = xatlas.PackOptions()
    po.resolution = config.resolution
    po.padding = int(round(config.margin * config.resolution))
    po.rotate_charts = config.rotate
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
    packed = np.zeros_like(uv)
    packed[vmap.astype(np.int64)] = out_uv
    if not np.isfinite(packed).all():
        return None
    # xatlas's placement is a similarity up to its texel rounding and a small aspect error in
    # its normalisation; fitting the similarity p -> q per chart (least squares, as complex
    # numbers) and applying it to our own UVs keeps each chart's shape exact. All charts at
    # once: vertices of chart i are offs[i]:offs[i+1], so per-chart sums are bincounts.
    n_c = len(uvs)
    vc = np.repeat(np.arange(n_c), np.diff(offs))
    fc = np.repeat(np.arange(n_c), [len(f) for f in faces])
    allf = idx.astype(np.int64)
    count = np.diff(offs).astype(np.float64)

    def per_chart(x):
        return np.bincount(vc, x, minlength=n_c)

    mirrored = np.bincount(fc, signed_areas(packed, allf), minlength=n_c) < 0  # xatlas mirrors some
    pc = np.stack([per_chart(uv[:, 0]), per_chart(uv[:, 1])], 1) / count[:, None]
    qc = np.stack([per_chart(packed[:, 0]), per_chart(packed[:, 1])], 1) / count[:, None]
    zp = (uv[:, 0] - pc[vc, 0]) + 1j * (uv[:, 1] - pc[vc, 1])
    zq = (packed[:, 0] - qc[vc, 0]) + 1j * (packed[:, 1] - qc[vc, 1])
    zp = np.where(mirrored[vc], np.conj(zp), zp)
    num = np.conj(zp) * zq
    a = (per_chart(num.real) + 1j * per_chart(num.imag)) / np.maximum(per_chart(np.abs(zp) ** 2), 1e-300)
    z = a[vc] * zp
    r = np.stack([z.real + qc[vc, 0], z.imag + qc[vc, 1]], axis=1)
    starts = offs[:-1]
    lo = np.minimum.reduceat(r, starts, axis=0)
    hi = np.maximum.reduceat(r, starts, axis=0)
    # undo xatlas's mirror inside the chart's own bounding box: stays overlap-free
    r[:, 0] = np.where(mirrored[vc], lo[vc, 0] + hi[vc, 0] - r[:, 0], r[:, 0])
    area_r = signed_areas(r, allf)
    if not (area_r > 0).all():
        return None
    # xatlas rounds each chart's scale to its texel grid (0.1-0.2% apart at 512 texels): shrink
    # every chart about its own centre to the smallest common scale, which keeps the charts'
    # relative sizes exact and cannot create an overlap
    scale = np.sqrt(np.bincount(fc, area_r, minlength=n_c) / np.maximum(np.bincount(fc, signed_areas(uv, allf), minlength=n_c), 1e-300))
    k = scale.min() / scale
    c = (lo + hi) / 2
    r = c[vc] + (r - c[vc]) * k[vc, None]
    return _into_unit_square([r[offs[i] : offs[i + 1]] for i in range(n_c)])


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
