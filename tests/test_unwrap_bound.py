"""The distortion bound: every chart within tau, given seams kept, merges only what still fits;
`--seams auto`; nothing folded leaves the back end (the statue case), and flipped and folded
never contradict each other."""

import numpy as np
import pytest

from seamgpt.infer.backend.bound import BoundConfig
from seamgpt.infer.backend.cut import sharp_edges
from seamgpt.infer.backend.metrics import atlas_metrics, check_orientation, orientation
from seamgpt.infer.backend.unwrap import UnwrapConfig, unwrap, written_areas
from seamgpt.infer.sources import seams_for
from seamgpt.seam_extract.mesh import Mesh
from seamgpt.seam_extract.procedural import HELD_OUT, PROCEDURAL
from seamgpt.seam_extract.seams import seam_edge_mask

SHAPES = {**PROCEDURAL, **HELD_OUT}


def _valid(mesh, r):
    assert np.array_equal(r.parent[r.faces], mesh.faces)
    assert (written_areas(r.uv, r.faces) > 0).all(), "a face folded or collapsed as written"
    mt = r.metrics
    assert mt["flipped_frac"] == 0 and mt["folded_frac"] == 0
    return mt


@pytest.mark.parametrize("name", sorted(SHAPES))
@pytest.mark.parametrize("tau", [0.05, 0.15])
def test_auto_is_within_the_bound(name, tau):
    m = SHAPES[name]()
    s = seams_for(m, "auto")
    r = unwrap(m, s.cut, UnwrapConfig(bound=BoundConfig(max_distortion=tau)), given=s.given)
    mt = _valid(m, r)
    assert r.worst_chart <= tau + 1e-9 and mt["worst_chart"] <= tau + 1e-6
    # the atlas's mean is the face-weighted mean of its charts', so it is within tau too
    assert r.distortion.mean <= tau + 1e-6


@pytest.mark.parametrize("name", sorted(PROCEDURAL))
def test_given_seams_are_kept(name):
    m = PROCEDURAL[name]()
    given = seam_edge_mask(m)
    r = unwrap(m, given, UnwrapConfig(bound=BoundConfig(max_distortion=0.05)))
    _valid(m, r)
    assert not (given & ~r.seams).any(), "a given seam was merged away"
    assert r.worst_chart <= 0.05 + 1e-9


def test_merge_puts_a_box_back_together():
    # auto cuts the cube along its 12 sharp edges (6 flat sides); the sides unfold with no
    # distortion, so merges put them back into a few charts, never across a given seam
    m = PROCEDURAL["cube"]()
    s = seams_for(m, "auto")
    assert int(s.cut.sum()) == int(sharp_edges(m).sum()) > 0
    r = unwrap(m, s.cut, UnwrapConfig(bound=BoundConfig(max_distortion=0.05)), given=s.given)
    _valid(m, r)
    assert r.n_charts <= 3 and r.bound["merges"] >= 3
    no_merge = unwrap(m, s.cut, UnwrapConfig(bound=BoundConfig(max_distortion=0.05, merge=False)), given=s.given)
    assert no_merge.n_charts == 6
    kept = unwrap(m, s.cut, UnwrapConfig(bound=BoundConfig(max_distortion=0.05)))  # the same cut, given
    assert kept.n_charts == 6


def test_bound_off_is_the_disk_guarantee_alone():
    m = PROCEDURAL["sphere"]()
    r = unwrap(m, None, UnwrapConfig(bound=BoundConfig(max_distortion=0)))
    assert r.n_charts == 1 and r.worst_chart > 0.3  # a closed sphere opened by one cut
    b = unwrap(m, None)
    assert b.n_charts > 1 and b.worst_chart <= BoundConfig().max_distortion + 1e-9


def test_config_is_validated():
    for bad in ({"max_distortion": -0.1}, {"max_distortion": float("nan")}, {"estimate": 0.5}, {"max_rounds": 0}):
        with pytest.raises(ValueError):
            BoundConfig(**bad)


def _sliver_square(eps: float) -> Mesh:
    """A flat unit square fanned around a point `eps` above its bottom edge: the face under that
    point is a sliver whose area float32 cannot hold once the atlas is packed into [0, 1]."""
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, eps, 0]], np.float64)
    f = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]], np.int64)
    return Mesh(v, f, source="sliver")


@pytest.mark.parametrize("tau", [0.0, 0.1])
def test_the_statue_case_cannot_leave(tau):
    # the statue: UVs that are flip-free in float64 but fold (or collapse) as written in
    # float32. Here a sliver: its float64 area is positive, its float32 area after packing is 0.
    m = _sliver_square(1e-10)
    from seamgpt.seam_extract.geometry import signed_uv_areas

    r = unwrap(m, None, UnwrapConfig(bound=BoundConfig(max_distortion=tau)))
    assert (signed_uv_areas(r.uv[r.faces]) > 0).all()
    _valid(m, r)
    assert r.extra_cuts["detached"] >= 1
    # and what would have been written before the check: positive in float64, zero in float32
    single = np.array([[0.25, 0.25], [0.75, 0.25], [0.5, 0.25 + 1e-10]])
    assert signed_uv_areas(single[None])[0] > 0
    assert signed_uv_areas(single.astype(np.float32).astype(np.float64)[None])[0] <= 0


def test_flipped_and_folded_definitions():
    m = PROCEDURAL["torus"]()
    r = unwrap(m, seam_edge_mask(m))
    uv = r.corner_uv.astype(np.float64)
    flipped, folded, mirrored = orientation(r.vertices, r.faces, uv, r.chart)
    assert not flipped.any() and not folded.any() and not mirrored.any()
    # mirror one chart as a whole: its faces are all flipped, none folded
    c0 = r.chart == 0
    mir = uv.copy()
    mir[c0, :, 0] *= -1
    flipped, folded, mirrored = orientation(r.vertices, r.faces, mir, r.chart)
    assert flipped[c0].all() and not folded.any() and mirrored[0]
    check_orientation(flipped, folded, mirrored, r.chart)
    # turn one face over inside its chart: flipped and folded, the same face
    one = uv.copy()
    one[5] = one[5][[0, 2, 1]]
    flipped, folded, mirrored = orientation(r.vertices, r.faces, one, r.chart)
    assert flipped[5] and folded[5] and flipped.sum() == folded.sum() == 1
    # collapse one face to zero UV area: both count it
    col = uv.copy()
    col[7] = col[7][0]
    flipped, folded, _ = orientation(r.vertices, r.faces, col, r.chart)
    assert flipped[7] and folded[7]
    mt = atlas_metrics(r.vertices, r.faces, col, r.chart)
    assert mt["flipped_frac"] == mt["folded_frac"] > 0
    with pytest.raises(AssertionError):
        check_orientation(flipped, np.zeros_like(folded), np.zeros(r.n_charts, bool), r.chart)


def test_metrics_of_the_identity():
    m = PROCEDURAL["cube"]()
    r = unwrap(m, seam_edge_mask(m))
    mt = r.metrics
    assert mt["mean"] < 1e-6 and mt["angular"] < 1e-6 and mt["area"] < 1e-6 and mt["worst_chart"] < 1e-6
    assert 0.3 < mt["packing"] <= 1.0
    assert mt["charts"] == r.n_charts


def _book() -> Mesh:
    """Three pages on one spine edge (an edge of three faces); pages 1 and 2 are bent by 90
    degrees halfway (a sharp crease: auto cuts there, then merges it back), page 3 is flat."""
    v = [[0, 0, 0], [0, 1, 0]]
    f = []
    for k, th in enumerate((0.0, 2.1, 4.2)):
        d = np.array([np.cos(th), 0, np.sin(th)])
        n = np.array([-np.sin(th), 0, np.cos(th)])
        i = len(v)
        v += [list(d), list(d + [0, 1, 0])]  # the page's middle line
        f += [[0, i, i + 1], [0, i + 1, 1]]
        far = d + (n if k < 2 else d)  # bent out of the page's plane, or straight on
        v += [list(far), list(far + [0, 1, 0])]
        f += [[i, i + 2, i + 3], [i, i + 3, i + 1]]
    return Mesh(np.array(v, float), np.array(f, np.int64), source="book")


def test_merge_never_joins_across_an_edge_of_three_faces():
    # the union of two merge trials held only two of the spine's three faces: the trial mesh
    # took the spine for a manifold edge and joined two trials' charts (a face in two charts:
    # bench_big on the quaternius buildings, cakeBirthday, Insurgent)
    m = _book()
    assert (m.topology.face_count == 3).sum() == 1
    s = seams_for(m, "auto")
    r = unwrap(m, s.cut, UnwrapConfig(bound=BoundConfig(max_distortion=0.05)), given=s.given)
    _valid(m, r)
    assert r.n_charts == 3 and r.bound["merges"] == 2


def test_an_unwrap_error_is_one_line(tmp_path, capsys, monkeypatch):
    # issue 26: `seamgpt infer MESH --seams xatlas` ended in a raw UnwrapError traceback on big
    # real meshes; a broken invariant that still occurs is one line naming the mesh and what failed
    import seamgpt.infer.inference
    from seamgpt.infer.backend.unwrap import UnwrapError
    from seamgpt.cli import main

    src = tmp_path / "big.obj"
    m = PROCEDURAL["torus"]()
    src.write_text("\n".join([f"v {x} {y} {z}" for x, y, z in m.vertices] + [f"f {a} {b} {c}" for a, b, c in m.faces + 1]) + "\n")

    def broken(*a, **k):
        raise UnwrapError("big.obj: 0 NaN UVs and 1 flipped or degenerate faces (float32, as written) after the unwrap; nothing written")

    monkeypatch.setattr(seamgpt.infer.inference, "infer_mesh", broken)
    assert main(["infer", str(src), "--seams", "auto", "-o", str(tmp_path / "o.glb"), "--no-html", "--no-previews"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "big.obj" in err[0] and "flipped or degenerate" in err[0] and "Traceback" not in err[0]


def test_infer_warns_over_the_texturable_threshold(tmp_path, capsys):
    from seamgpt.cli import main

    src = tmp_path / "sphere.obj"
    m = PROCEDURAL["sphere"]()
    src.write_text("\n".join([f"v {x} {y} {z}" for x, y, z in m.vertices] + [f"f {a} {b} {c}" for a, b, c in m.faces + 1]) + "\n")
    # the disk guarantee alone on a closed sphere, flattened conformally: one chart, over 0.5
    assert main(["infer", str(src), "--seams", "auto", "--max-distortion", "0", "--flattener", "lscm",
                 "-o", str(tmp_path / "o.glb"), "--no-html", "--no-previews"]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "over 0.5" in err
    assert main(["infer", str(src), "--seams", "auto", "-o", str(tmp_path / "b.glb"), "--no-html", "--no-previews"]) == 0
    assert "warning:" not in capsys.readouterr().err


def test_coarse_path_carries_few_charts_over():
    # auto on a big mesh decides its charts on a decimated copy; the labels carried back must not
    # fall apart into single faces (FlightHelmet x4: 128,796 charts before two tiny neighbours
    # stopped swapping labels), and the bound still holds at full resolution
    from seamgpt.seam_extract.procedural import uv_sphere

    m = uv_sphere(96, 48)
    cfg = UnwrapConfig(bound=BoundConfig(max_distortion=0.2, coarse_above=2000, coarse_faces=1000))
    s = seams_for(m, "auto")
    r = unwrap(m, s.cut, cfg, given=s.given)
    _valid(m, r)
    assert r.bound.get("coarse_faces", 0) > 0
    assert r.n_charts <= 30 and r.worst_chart <= 0.2 + 1e-9


def test_a_singular_chart_does_not_fail_the_whole_round(monkeypatch):
    # one face of zero area made the LSCM system of a whole round singular, so every chart of
    # the round was split, every round (a decimated subdivided armadillo: 10,917 charts for 20K
    # faces); now the union is solved in halves and only the chart that fails on its own does
    import igl

    from seamgpt.infer.backend.flatten import lscm_union

    m = PROCEDURAL["sphere"](24, 12)
    n = m.n_vertices
    bad_v = m.vertices + 10.0  # the second copy: the one igl refuses (as it refuses a singular system)
    real = igl.lscm

    def lscm(V, F, b, bc):
        if np.any(np.all(np.isclose(V, bad_v[0]), axis=1)):
            raise RuntimeError("singular")
        return real(V, F, b, bc)

    monkeypatch.setattr(igl, "lscm", lscm)
    V = np.concatenate([m.vertices, bad_v])
    F = np.concatenate([m.faces, m.faces + n])
    uv = lscm_union(V, F, np.repeat([0, 1], n))
    assert np.isfinite(uv[:n]).all() and np.isnan(uv[n:]).all()
    # and the bound still unwraps both copies, each within tau
    two = Mesh(V, F, source="two spheres")
    r = unwrap(two, None, UnwrapConfig(bound=BoundConfig(max_distortion=0.2)))
    _valid(two, r)
    assert r.worst_chart <= 0.2 + 1e-9 and r.n_charts <= 16


def test_a_cube_unfolds_into_one_net_by_partial_merges():
    """Its six faces as charts (auto's sharp edges): joined along whole shared seams, three faces
    around a corner make it interior and cannot flatten, so whole-seam merges end at 3 charts; one
    run of the seam at a time, split at the corners (cones), they end in one net, unstretched."""
    from seamgpt.infer.backend.bound import BoundConfig
    from seamgpt.infer.sources import seams_for
    from seamgpt.seam_extract.procedural import uv_cube

    m = uv_cube(2)
    s = seams_for(m, "auto")
    whole = unwrap(m, s.cut, UnwrapConfig(bound=BoundConfig(partial_merge=False)), given=s.given)
    net = unwrap(m, s.cut, UnwrapConfig(), given=s.given)
    assert whole.n_charts == 3 and net.n_charts == 1
    assert net.distortion.mean < 1e-6 and net.worst_chart < 1e-6
    _valid(m, net)


def test_longest_runs_stop_at_cones_and_branches():
    from seamgpt.infer.backend.bound import _longest_runs

    # trial 0: the path 0-1-2-3-4 with a cone at 2: runs {0-1, 1-2} (length 3) and {2-3, 3-4} (5)
    # trial 1: a star at vertex 5 (three edges meet: no chaining through it), the longest edge wins
    ev = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [5, 6], [5, 7], [5, 8]])
    trial = np.array([0, 0, 0, 0, 1, 1, 1])
    length = np.array([1.0, 2.0, 2.0, 3.0, 1.0, 4.0, 2.0])
    cone = np.zeros(9, bool)
    cone[2] = True
    assert _longest_runs(ev, trial, length, cone, 9).tolist() == [False, False, True, True, False, True, False]
    cone[2] = False  # no cone: the whole path is one run
    assert _longest_runs(ev, trial, length, cone, 9).tolist() == [True, True, True, True, False, True, False]


def test_middle_of_runs_keeps_the_central_fraction_of_each_chain():
    from seamgpt.infer.backend.bound import _middle_of_runs

    # trial 0: the path 0-1-...-8 of eight unit edges, listed out of order; trial 1: a closed
    # square 10-11-12-13 of unit edges; trial 2: one edge
    ev = np.array([[4, 5], [0, 1], [7, 8], [2, 3], [1, 2], [6, 7], [3, 4], [5, 6],
                   [10, 11], [11, 12], [12, 13], [13, 10], [20, 21]])
    trial = np.array([0] * 8 + [1] * 4 + [2])
    length = np.ones(len(ev))
    half = _middle_of_runs(ev, trial, length, np.array([0.5, 0.5, 0.5]))
    # the path's middle half: the edges 2-3, 3-4, 4-5, 5-6
    assert sorted(map(tuple, ev[:8][half[:8]].tolist())) == [(2, 3), (3, 4), (4, 5), (5, 6)]
    assert half[8:12].sum() == 2 and half[12]  # a loop keeps a connected half; one edge stays
    assert _middle_of_runs(ev, trial, length, np.array([1.0, 1.0, 1.0])).all()
    tiny = _middle_of_runs(ev, trial, length, np.array([0.01, 0.01, 0.01]))
    assert tiny[:8].sum() == 1 and tuple(ev[:8][tiny[:8]][0]) in {(3, 4), (4, 5)}  # at least the middle edge
    # unequal lengths: the middle is by length, not by edge count
    long_first = np.array([6.0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1])  # the edge 4-5 is 6 long
    mid = _middle_of_runs(ev, trial, long_first, np.array([0.2, 1.0, 1.0]))
    assert tuple(ev[:8][mid[:8]][0]) == (4, 5) and mid[:8].sum() == 1


def test_shorter_joins_merge_what_one_whole_run_cannot():
    """A sphere from auto (no sharp edges): the pairs that fail joined along the longest run of
    their seam are tried on its middle half, quarter and eighth (`partial_shrink`): fewer charts,
    each still within tau, every atlas valid."""
    from seamgpt.infer.backend.bound import BoundConfig
    from seamgpt.infer.sources import seams_for
    from seamgpt.seam_extract.procedural import uv_sphere

    m = uv_sphere()
    s = seams_for(m, "auto")
    one = unwrap(m, s.cut, UnwrapConfig(bound=BoundConfig(partial_shrink=0)), given=s.given)
    short = unwrap(m, s.cut, UnwrapConfig(), given=s.given)
    assert BoundConfig().partial_shrink > 0
    assert short.n_charts < one.n_charts
    tau = BoundConfig().max_distortion
    for r in (one, short):
        _valid(m, r)
        assert r.worst_chart <= tau + 1e-9
    with pytest.raises(ValueError, match="partial_shrink"):
        BoundConfig(partial_shrink=9)


@pytest.mark.parametrize("shape", ["cube", "cylinder"])
def test_sharp_edges_are_proposals_beside_given_seams(shape):
    """A short given seam (three sharp edges at one corner) on a cube or a capped cylinder with
    no UVs: the back end's own cuts start from the sharp edges (`sharp_proposals`, as auto's do)
    and merge them away where they can, so the shape unfolds into one unstretched net; without
    them the bound's splits start from the disk cut and end stretched. The given seam stays a
    seam either way. (One given edge alone would be no seam: a slit with both ends interior
    does not open.)"""
    from seamgpt.infer.backend.bound import BoundConfig
    from seamgpt.infer.backend.cut import seam_mask_from_split, sharp_edges
    from seamgpt.seam_extract.procedural import uv_cube, uv_cylinder

    src = uv_cube(2) if shape == "cube" else uv_cylinder()
    m = Mesh(src.vertices, src.faces, source=shape)
    sharp, ev = sharp_edges(m), m.topology.edges
    corner = ev[np.flatnonzero(sharp)[0]]
    given = np.zeros(len(ev), bool)
    given[np.flatnonzero(sharp & np.isin(ev, corner).any(axis=1))[:3]] = True
    off = unwrap(m, given, UnwrapConfig(bound=BoundConfig(sharp_proposals=False)))
    on = unwrap(m, given, UnwrapConfig())
    assert BoundConfig().sharp_proposals
    assert on.n_charts == 1 and on.distortion.mean < 1e-6
    assert off.distortion.mean > 0.05 and on.n_charts <= off.n_charts
    for r in (on, off):
        _valid(m, r)
        assert seam_mask_from_split(m.topology, r.faces)[given].all()
