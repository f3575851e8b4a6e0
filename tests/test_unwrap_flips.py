"""The unwrap writes no flipped or NaN UVs, keeps the input's faces, and packs into [0, 1]^2."""

import numpy as np
import pytest

from infer.flatten import FlattenConfig, flatten_chart, is_valid, signed_areas
from infer.metrics import distortion
from infer.pack import PackConfig
from infer.unwrap import UnwrapConfig, unwrap
from seam_extract.mesh import Mesh
from seam_extract.procedural import PROCEDURAL
from seam_extract.seams import seam_edge_mask, uv_islands


def _check(mesh, r):
    assert np.isfinite(r.uv).all()
    assert (signed_areas(r.uv, r.faces) > 0).all(), "a flipped UV face"
    assert r.distortion.flipped_frac == 0
    assert r.uv.min() >= -1e-9 and r.uv.max() <= 1 + 1e-9
    # same faces, same corners in 3D: vertices were only split, never moved or reordered
    assert np.array_equal(r.parent[r.faces], mesh.faces)
    assert np.allclose(r.vertices[r.faces], mesh.vertices[mesh.faces])
    assert r.n_charts == int(r.chart.max()) + 1


@pytest.mark.parametrize("name", sorted(PROCEDURAL))
@pytest.mark.parametrize("seams", ["artist", "none"])
def test_no_flips_on_procedural(name, seams):
    m = PROCEDURAL[name]()
    cut = seam_edge_mask(m) if seams == "artist" else None
    r = unwrap(m, cut)
    _check(m, r)
    if seams == "artist":
        assert r.n_charts == int(uv_islands(m).max()) + 1
        # the atlas's seams are exactly the artist's
        assert np.array_equal(r.seams, seam_edge_mask(m))


@pytest.mark.parametrize("method", ["slim", "arap", "lscm"])
def test_flatteners_and_packers(method):
    m = PROCEDURAL["torus"]()
    for packer in ("xatlas", "shelf"):
        cfg = UnwrapConfig(flatten=FlattenConfig(method=method), pack=PackConfig(packer=packer, margin=0.01))
        r = unwrap(m, seam_edge_mask(m), cfg)
        _check(m, r)
        assert r.packer == packer


def test_slim_improves_on_its_start():
    m = PROCEDURAL["sphere"](24, 12)
    base = unwrap(m, seam_edge_mask(m), UnwrapConfig(flatten=FlattenConfig(iterations=0)))
    slim = unwrap(m, seam_edge_mask(m))
    assert slim.distortion.mean < base.distortion.mean


def test_random_cuts_never_flip():
    m = PROCEDURAL["torus"](24, 12)
    rng = np.random.default_rng(3)
    for _ in range(3):
        cut = (rng.random(len(m.topology.edges)) < 0.1) & m.topology.interior
        _check(m, unwrap(m, cut))


def test_packing_keeps_relative_scale():
    """Packing is rigid per chart plus one global scale: distortion does not change."""
    m = PROCEDURAL["cylinder"]()
    r = unwrap(m, seam_edge_mask(m), UnwrapConfig(pack=PackConfig(packer="shelf")))
    r2 = unwrap(m, seam_edge_mask(m), UnwrapConfig(pack=PackConfig(packer="xatlas")))
    assert r.distortion.mean == pytest.approx(r2.distortion.mean, abs=2e-3)


def test_nearly_degenerate_chart_is_split_or_flattened():
    # a fan of needle triangles: harmonic maps flip on these; the chain must still end flip-free
    n = 40
    ang = np.linspace(0, np.pi, n)
    rim = np.stack([np.cos(ang), np.sin(ang) * 1e-3, np.zeros(n)], 1)
    v = np.concatenate([[[0.0, 0.0, 0.5]], rim])
    f = np.stack([np.zeros(n - 1, np.int64), np.arange(1, n), np.arange(2, n + 1)], 1)
    m = Mesh(v, f, source="needles")
    _check(m, unwrap(m))


def test_flatten_chart_single_triangle_is_isometric():
    v = np.array([[0.0, 0, 0], [2, 0, 0], [0.5, 1.5, 0.3]])
    f = np.array([[0, 1, 2]])
    uv = flatten_chart(v, f)
    assert is_valid(uv, f)
    assert distortion(v, f, uv[f], normalize=False).mean == pytest.approx(0, abs=1e-9)


def test_empty_mesh_is_refused():
    with pytest.raises(ValueError, match="no faces"):
        unwrap(Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), source="empty.obj"))
