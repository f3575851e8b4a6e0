"""PNG previews: views fill their quadrants, carry labels and a legend, and colour faces by the
report's per-face distortion; the UV layout outlines charts and colours by distortion too."""

import numpy as np
import pytest
from PIL import Image

from seamgpt.infer.outputs.preview import LEGEND_H, STRETCH_MAX, mesh_views_png, stretch_rgb, uv_layout_png
from seamgpt.seam_extract.procedural import uv_torus
from seamgpt.seam_extract.seams import seam_segments


def test_stretch_colours():
    c = stretch_rgb(np.array([0.0, STRETCH_MAX / 2, STRETCH_MAX, 10 * STRETCH_MAX, np.nan]))
    assert np.allclose(c[0], 1) and np.allclose(c[2], c[3]) and np.allclose(c[4], 0.6)
    assert c[0, 2] > c[1, 2] > c[2, 2]  # blue falls as distortion rises: white -> yellow -> red
    assert c[2, 0] > 2 * c[2, 1]  # the top of the scale is red


def _reddish(a):
    a = a.astype(int)
    return (a[..., 0] - a[..., 2] > 80) & (a[..., 1] < 150)


@pytest.fixture(scope="module")
def torus():
    return uv_torus()


def test_views_fill_quadrants_label_and_legend(tmp_path, torus):
    size = 256
    seg = seam_segments(torus)
    low, high = tmp_path / "low.png", tmp_path / "high.png"
    mesh_views_png(torus.vertices, torus.faces, seg, low, size=size, energy=np.zeros(torus.n_faces), legend="mean 0.0000")
    mesh_views_png(torus.vertices, torus.faces, seg, high, size=size, energy=np.full(torus.n_faces, 2.0), legend="mean 2")
    a = np.asarray(Image.open(low).convert("RGB"))
    assert a.shape == (2 * size + LEGEND_H, 2 * size, 3)
    for k in range(4):
        q = a[(k // 2) * size + 24: (k // 2 + 1) * size - 2, (k % 2) * size + 2: (k % 2 + 1) * size - 2]
        ink = (q < 245).any(-1)
        ys, xs = np.nonzero(ink)
        # the mesh fills its quadrant in at least one direction (the other follows its aspect)
        assert max(np.ptp(xs) / q.shape[1], np.ptp(ys) / q.shape[0]) > 0.85, k
        label = a[(k // 2) * size + 2: (k // 2) * size + 20, (k % 2) * size + 4: (k % 2) * size + 120]
        assert (label.sum(-1) < 200).sum() > 20, f"no label in view {k}"
    legend = a[2 * size:]
    assert (legend.sum(-1) < 200).sum() > 50  # its text
    b = np.asarray(Image.open(high).convert("RGB"))
    # distortion colouring: a high-distortion mesh is red where a zero-distortion one is not
    assert _reddish(b[: 2 * size]).mean() > 0.05 > 10 * _reddish(a[: 2 * size]).mean()


def test_uv_layout_distortion_and_chart_outlines(tmp_path, torus):
    from seamgpt.infer.backend.unwrap import unwrap

    r = unwrap(torus)
    uv_layout_png(r.uv, r.faces, r.chart, tmp_path / "a.png", size=256, energy=np.zeros(len(r.faces)), legend="x")
    uv_layout_png(r.uv, r.faces, r.chart, tmp_path / "b.png", size=256, energy=np.full(len(r.faces), 2.0))
    a = np.asarray(Image.open(tmp_path / "a.png").convert("RGB"))
    b = np.asarray(Image.open(tmp_path / "b.png").convert("RGB"))
    assert a.shape == (256 + LEGEND_H, 256, 3) and b.shape == (256, 256, 3)
    assert _reddish(b).mean() > 0.05 > 10 * _reddish(a[:256]).mean()
    assert ((a[1:255, 1:255].sum(-1) < 200)).sum() > 100  # chart boundary lines
