"""The xatlas packer keeps every chart, also tiny and needle-thin ones among big ones, and its
array-wide rotation finds each chart's minimum-area rectangle."""

import numpy as np
import pytest

from seamgpt.seam_extract.geometry import signed_uv_areas
from seamgpt.infer.backend.pack import PackConfig, _rotate_all, pack_charts

pytest.importorskip("xatlas")


def _rect(w: float, h: float, angle: float, at=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """A w x h rectangle (two faces, counter-clockwise) turned by angle."""
    p = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    c, s = np.cos(angle), np.sin(angle)
    return p @ np.array([[c, s], [-s, c]]) + np.asarray(at), np.array([[0, 1, 2], [0, 2, 3]])


def _overlap(packed: list[np.ndarray], faces: list[np.ndarray], size: int = 1024) -> int:
    from PIL import Image, ImageDraw

    count = np.zeros((size, size), np.int32)
    for u, f in zip(packed, faces):
        img = Image.new("L", (size, size), 0)
        d = ImageDraw.Draw(img)
        for t in u[f] * (size - 1):
            d.polygon([tuple(p) for p in t], fill=1)
        count += np.asarray(img, np.int32)
    return int((count > 1).sum())


def test_rotation_finds_the_minimum_area_rectangle():
    rng = np.random.default_rng(0)
    charts = [_rect(w, h, a) for w, h, a in zip(rng.uniform(0.2, 3, 40), rng.uniform(0.2, 3, 40), rng.uniform(0, 2 * np.pi, 40))]
    nv = [len(u) for u, _ in charts]
    starts = np.concatenate([[0], np.cumsum(nv)])
    uv = np.concatenate([u for u, _ in charts])
    faces = np.concatenate([f + o for (_, f), o in zip(charts, starts[:-1])])
    vc = np.repeat(np.arange(len(charts)), nv)
    r = _rotate_all(uv, faces, vc, len(charts))
    for i, (u, f) in enumerate(charts):
        q = r[starts[i]:starts[i + 1]]
        w, h = np.ptp(q, axis=0)
        side = sorted([np.linalg.norm(u[1] - u[0]), np.linalg.norm(u[3] - u[0])])
        assert w >= h - 1e-9  # long side along u
        assert w * h == pytest.approx(side[0] * side[1], rel=2e-3)  # rotated back to axis-aligned
        assert (signed_uv_areas(q[f]) > 0).all()  # turned, never mirrored


def test_tiny_and_needle_charts_are_packed_by_xatlas_without_overlap():
    rng = np.random.default_rng(1)
    uvs, faces = [], []
    for k in range(300):  # one big chart, many tiny ones and needles 100x longer than wide
        if k == 0:
            w, h = 10.0, 8.0
        elif k % 3 == 0:
            w, h = 0.3, 0.003
        else:
            w, h = rng.uniform(1e-3, 5e-3, 2)
        u, f = _rect(0.01 * w, 0.01 * h, rng.uniform(0, np.pi))  # a small mesh, as chair_model.obj
        uvs.append(u)
        faces.append(f)
    positions = [np.c_[u, np.zeros(len(u))] for u in uvs]
    packed, packer = pack_charts(positions, uvs, faces, PackConfig(packer="xatlas"))
    assert packer == "xatlas"  # not the shelf fallback
    for u, p, f in zip(uvs, packed, faces):
        assert (signed_uv_areas(p[f]) > 0).all()
        assert np.isfinite(p).all() and p.min() >= -1e-9 and p.max() <= 1 + 1e-9
    # one common scale for every chart (packing is rigid up to a single scale)
    k = [np.sqrt(np.abs(signed_uv_areas(p[f])).sum() / np.abs(signed_uv_areas(u[f])).sum()) for u, p, f in zip(uvs, packed, faces)]
    assert np.ptp(k) / np.median(k) < 1e-6
    assert _overlap(packed[:60], faces[:60]) == 0


def _box_overlaps_and_gap(packed: list[np.ndarray]) -> tuple[int, float]:
    """Pairs of chart bounding boxes that overlap, and the smallest gap between two boxes."""
    lo = np.array([p.min(0) for p in packed])
    hi = np.array([p.max(0) for p in packed])
    # separation along the better axis for every pair (negative: the boxes overlap)
    sep = np.maximum(np.maximum(lo[:, None, 0] - hi[None, :, 0], lo[None, :, 0] - hi[:, None, 0]),
                     np.maximum(lo[:, None, 1] - hi[None, :, 1], lo[None, :, 1] - hi[:, None, 1]))
    np.fill_diagonal(sep, np.inf)
    return int((sep < 0).sum() // 2), float(sep.min())


def test_skyline_is_rigid_gapped_and_overlap_free():
    rng = np.random.default_rng(2)
    uvs, faces = [], []
    for k in range(400):  # big charts, tiny specks (tiled) and needles, turned at random
        w, h = (rng.uniform(1, 5, 2) if k < 40 else rng.uniform(1e-3, 5e-2, 2)) if k % 7 else (3.0, 0.01)
        u, f = _rect(w, h, rng.uniform(0, 2 * np.pi), at=rng.uniform(-9, 9, 2))
        uvs.append(u)
        faces.append(f)
    margin = 0.004
    packed, packer = pack_charts(None, uvs, faces, PackConfig(margin=margin))
    assert packer == "skyline"
    allp = np.concatenate(packed)
    assert allp.min() >= -1e-12 and allp.max() <= 1 + 1e-12
    for u, p, f in zip(uvs, packed, faces):
        assert (signed_uv_areas(p[f]) > 0).all()  # turned, never mirrored
    k = [np.sqrt(np.abs(signed_uv_areas(p[f])).sum() / np.abs(signed_uv_areas(u[f])).sum()) for u, p, f in zip(uvs, packed, faces)]
    assert np.ptp(k) / np.median(k) < 1e-9  # one common scale
    overlaps, gap = _box_overlaps_and_gap(packed)
    assert overlaps == 0
    assert gap >= 0.9 * margin  # the margin, within the side's settling tolerance
    assert allp.min() >= 0.9 * margin  # and around the atlas


def test_skyline_fills_a_square_better_than_shelves():
    rng = np.random.default_rng(4)
    charts = [_rect(w, h, rng.uniform(0, np.pi)) for w, h in zip(rng.uniform(0.1, 2, 150), rng.uniform(0.1, 2, 150))]
    uvs, faces = [u for u, _ in charts], [f for _, f in charts]

    def fill(packed):
        area = sum(np.abs(signed_uv_areas(p[f])).sum() for p, f in zip(packed, faces))
        p = np.concatenate(packed)
        return area / np.ptp(p, axis=0).max() ** 2

    sky, _ = pack_charts(None, uvs, faces, PackConfig(margin=0.002))
    shelf, _ = pack_charts(None, uvs, faces, PackConfig(packer="shelf", margin=0.002))
    assert fill(sky) > 0.7 and fill(sky) > fill(shelf)
    w, h = np.ptp(np.concatenate(sky), axis=0)
    assert min(w, h) / max(w, h) > 0.85  # about square: a texture is
