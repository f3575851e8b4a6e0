"""The unwrap writes no flipped or NaN UVs, keeps the input's faces, and packs into [0, 1]^2."""

import numpy as np
import pytest

from seamgpt.infer.backend.bound import BoundConfig
from seamgpt.infer.backend.flatten import FlattenConfig, flatten_chart, is_valid
from seamgpt.seam_extract.geometry import signed_uv_areas
from seamgpt.infer.backend.metrics import distortion
from seamgpt.infer.backend.pack import PackConfig
from seamgpt.infer.backend.unwrap import UnwrapConfig, unwrap
from seamgpt.seam_extract.mesh import Mesh
from seamgpt.seam_extract.procedural import PROCEDURAL
from seamgpt.seam_extract.seams import seam_edge_mask, uv_islands


def _check(mesh, r):
    assert np.isfinite(r.uv).all()
    assert (signed_uv_areas(r.uv[r.faces]) > 0).all(), "a flipped UV face"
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
    assert r.worst_chart <= BoundConfig().max_distortion + 1e-9
    if seams == "artist":
        # the given seams are all kept; the bound may add cuts
        assert not (seam_edge_mask(m) & ~r.seams).any()
        off = unwrap(m, cut, UnwrapConfig(bound=BoundConfig(max_distortion=0)))
        _check(m, off)
        assert off.n_charts == int(uv_islands(m).max()) + 1
        # without the bound, the atlas's seams are exactly the artist's
        assert np.array_equal(off.seams, seam_edge_mask(m))


@pytest.mark.parametrize("method", ["slim", "arap", "lscm"])
def test_flatteners_and_packers(method):
    m = PROCEDURAL["torus"]()
    for packer in ("skyline", "xatlas", "shelf"):
        cfg = UnwrapConfig(flatten=FlattenConfig(method=method), pack=PackConfig(packer=packer, margin=0.01))
        r = unwrap(m, seam_edge_mask(m), cfg)
        _check(m, r)
        assert r.packer == packer


def test_slim_improves_on_its_start():
    # the bound off: the same charts both ways (the bound decides charts by what the flattener
    # gives, so with it on the two runs would compare different atlases)
    m = PROCEDURAL["sphere"](24, 12)
    off = BoundConfig(max_distortion=0.0)
    base = unwrap(m, seam_edge_mask(m), UnwrapConfig(flatten=FlattenConfig(iterations=0), bound=off))
    slim = unwrap(m, seam_edge_mask(m), UnwrapConfig(bound=off))
    assert slim.n_charts == base.n_charts
    assert slim.distortion.mean < 0.9 * base.distortion.mean


def test_random_cuts_never_flip():
    m = PROCEDURAL["torus"](24, 12)
    rng = np.random.default_rng(3)
    for _ in range(3):
        cut = (rng.random(len(m.topology.edges)) < 0.1) & m.topology.interior
        _check(m, unwrap(m, cut))


def _overlap_pixels(uv, faces, chart, size=512):
    """Pixels covered by more than one chart (faces shrunk by a pixel: shared edges don't count)."""
    from PIL import Image, ImageDraw

    count = np.zeros((size, size), np.int32)
    for c in np.unique(chart):
        img = Image.new("L", (size, size), 0)
        d = ImageDraw.Draw(img)
        for t in uv[faces[chart == c]] * (size - 1):
            d.polygon([tuple(p) for p in t], fill=1)
        count += np.asarray(img, np.int32)
    return int((count > 1).sum())


@pytest.mark.parametrize("packer", ["skyline", "xatlas", "shelf"])
def test_packing_is_rigid_and_overlap_free(packer):
    """Packing moves whole charts (rotation, translation, one common scale): distortion is the
    same as before packing, and no two charts share a pixel."""
    m = PROCEDURAL["torus"](24, 12)
    rng = np.random.default_rng(5)
    cut = (rng.random(len(m.topology.edges)) < 0.35) & m.topology.interior
    r = unwrap(m, cut, UnwrapConfig(pack=PackConfig(packer=packer)))
    assert r.packer == packer and r.n_charts > 5
    # per chart, the packed UVs are a similarity of a fresh flattening of the same chart
    from seamgpt.infer.backend.flatten import flatten_charts

    for c in range(r.n_charts):
        f = r.faces[r.chart == c]
        used, local = np.unique(f, return_inverse=True)
        local = local.reshape(-1, 3)
        ref = flatten_charts([(r.vertices[used], local)])[0]
        got = r.uv[used]
        A, res, _, _ = np.linalg.lstsq(np.c_[ref, np.ones(len(ref))], got, rcond=None)
        sv = np.linalg.svd(A[:2], compute_uv=False)
        assert sv[0] / sv[1] == pytest.approx(1, abs=2e-3) and np.linalg.det(A[:2]) > 0
    assert _overlap_pixels(r.uv, r.faces, r.chart) == 0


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


def test_a_pinched_chart_is_no_disk_and_never_reaches_libigl():
    """Two fans joined at one vertex: a boundary that touches itself. Its walk repeats vertices,
    which crashed libigl's harmonic map (a segfault in `seamgpt infer --seams auto` on a 40-face
    Decentraland button); it is refused as no disk, so the caller splits it."""
    import pytest

    from seamgpt.infer.backend.flatten import FlattenConfig, _boundary_loop, _per_chart_starts

    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [-1, 0, 0], [-1, -1, 0]], float)
    f = np.array([[0, 1, 2], [0, 3, 4]])
    with pytest.raises(ValueError, match="not one simple loop"):
        _boundary_loop(f)
    assert _per_chart_starts(v, f, FlattenConfig()) is None


def test_faces_a_flattener_squeezes_to_nothing_leave_as_their_own_charts(monkeypatch):
    """The trophy of the corpus's test split: bound off, the flattener left faces of area 1e-20 of
    their chart's; a repack moved some of them across zero in float32. Every face within 1e12 of
    the atlas's area leaves its chart, and what is written has no face of non-positive float32 area."""
    import seamgpt.infer.backend.unwrap as U

    real = U.flatten_charts
    squeezed = {}

    def squeezing(items, cfg):
        uvs = real(items, cfg)
        for k, u in enumerate(uvs):
            if u is None or k in squeezed:
                continue
            faces = items[k][1]
            # shrink one face to 1e-5 of its size about its centroid: legs of a few float32 ulps in
            # the packed atlas, positive in float64 and maybe in float32, flat after some repack
            for f in faces[:20]:
                u2 = u.copy()
                c = u[f].mean(0)
                u2[f] = c + (u[f] - c) * 1e-5
                if (signed_uv_areas(u2[faces]) > 0).all():
                    uvs[k] = u2
                    squeezed[k] = f
                    break
        return uvs

    monkeypatch.setattr(U, "flatten_charts", squeezing)
    m = PROCEDURAL["cylinder"]()
    r = unwrap(m, seam_edge_mask(m), UnwrapConfig(bound=BoundConfig(max_distortion=0)))
    assert squeezed, "the squeeze never applied: the test tests nothing"
    area32 = signed_uv_areas(r.uv.astype(np.float32).astype(np.float64)[r.faces])
    assert (area32 > 0).all()
    a64 = signed_uv_areas(r.uv[r.faces])
    assert (a64 > 1e-12 * a64.sum()).all()
    assert r.extra_cuts["detached"] > 0
    _check(m, r)
