"""Specks: the slivers a model's snapped seams enclose join a neighbour (`absorb_specks`)."""

import numpy as np
import pytest

import seamgpt.train.generate
from seamgpt.infer.backend.cut import chart_labels
from seamgpt.infer.backend.snap import MIN_CHART_AREA, absorb_specks, edge_lookup
from seamgpt.infer.sources import seams_for
from seamgpt.seam_extract.mesh import Mesh

N = 20  # a 20 x 20 grid of unit cells: one cell is 1/400 of it, under MIN_CHART_AREA


def grid(n: int = N, offset=(0.0, 0.0)) -> Mesh:
    ij = np.stack(np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij"), -1).reshape(-1, 2)
    v = np.c_[ij + np.asarray(offset), np.zeros(len(ij))].astype(np.float64)
    vid = lambda i, j: i * (n + 1) + j  # noqa: E731
    f = []
    for i in range(n):
        for j in range(n):
            a, b, c, d = vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)
            f += [(a, b, c), (a, c, d)]
    return Mesh(v, np.asarray(f, np.int64), source="grid")


def cut_of(m: Mesh, pairs) -> np.ndarray:
    eid = edge_lookup(m.topology.edges, m.n_vertices, np.asarray(pairs, np.int64))
    assert (eid >= 0).all()
    cut = np.zeros(len(m.topology.edges), bool)
    cut[eid] = True
    return cut


def vid(i, j, n=N):
    return i * (n + 1) + j


def n_charts(m: Mesh, cut: np.ndarray) -> int:
    return int(chart_labels(m.faces, m.topology, cut).max()) + 1


def test_a_cell_inside_one_chart_becomes_a_slit_along_one_side():
    m = grid()
    i, j = 7, 9  # the four edges round one cell: a 2-face chart inside the rest
    ring = [(vid(i, j), vid(i + 1, j)), (vid(i + 1, j), vid(i + 1, j + 1)), (vid(i + 1, j + 1), vid(i, j + 1)), (vid(i, j + 1), vid(i, j))]
    cut = cut_of(m, ring)
    assert n_charts(m, cut) == 2
    out, info = absorb_specks(m, cut)
    assert n_charts(m, out) == 1
    assert info == {"specks": 1, "edges": 2}
    # what stays cut is a path of two of the ring's edges between opposite corners: the seam, once
    kept = m.topology.edges[out]
    assert out.sum() == 2 and (out <= cut).all()
    deg = np.bincount(kept.reshape(-1), minlength=m.n_vertices)
    assert sorted(deg[deg > 0].tolist()) == [1, 1, 2]


def test_a_strip_of_specks_between_two_charts_keeps_them_apart():
    """The seam drawn twice, a cell apart, with cross cuts: the cells between are specks that
    join the left or the right half, and the two halves stay two charts."""
    m = grid()
    a, b = 9, 10  # vertical lines x = 9 and x = 10, cross cuts at every row
    pairs = [(vid(a, j), vid(a, j + 1)) for j in range(N)] + [(vid(b, j), vid(b, j + 1)) for j in range(N)]
    pairs += [(vid(a, j), vid(b, j)) for j in range(1, N)]
    cut = cut_of(m, pairs)
    assert n_charts(m, cut) == 2 + N
    out, info = absorb_specks(m, cut)
    lab = chart_labels(m.faces, m.topology, out)
    assert lab.max() + 1 == 2 and info["specks"] == N
    x = m.vertices[m.faces].mean(1)[:, 0]
    assert len(set(lab[x < a].tolist())) == 1 and len(set(lab[x > b].tolist())) == 1 and lab[x < a][0] != lab[x > b][0]


def test_big_charts_a_small_part_and_a_zero_threshold_are_left_alone():
    m = grid()
    # a straight cut across the middle: two halves, no speck
    cut = cut_of(m, [(vid(10, j), vid(10, j + 1)) for j in range(N)])
    out, info = absorb_specks(m, cut)
    assert np.array_equal(out, cut) and info["specks"] == 0
    # a small separate part cut in two: each half is under 1/200 of the mesh, but half of its part
    small = grid(2, offset=(50.0, 0.0))
    both = Mesh(np.r_[m.vertices, small.vertices], np.r_[m.faces, small.faces + m.n_vertices], source="two parts")
    off = m.n_vertices
    cut2 = cut_of(both, [(off + vid(1, j, 2), off + vid(1, j + 1, 2)) for j in range(2)])
    out2, info2 = absorb_specks(both, cut2)
    assert np.array_equal(out2, cut2) and info2["specks"] == 0
    # min_area 0: every chart as the seams make it
    i, j = 3, 3
    ring = cut_of(m, [(vid(i, j), vid(i + 1, j)), (vid(i + 1, j), vid(i + 1, j + 1)), (vid(i + 1, j + 1), vid(i, j + 1)), (vid(i, j + 1), vid(i, j))])
    out3, info3 = absorb_specks(m, ring, 0.0)
    assert np.array_equal(out3, ring) and info3 == {"specks": 0, "edges": 0}


@pytest.fixture
def ring_model(monkeypatch):
    """A stand-in model whose seams are the ring round one cell of the grid, plus a cut across."""
    m = grid()
    i, j = 4, 4
    ring = [(vid(i, j), vid(i + 1, j)), (vid(i + 1, j), vid(i + 1, j + 1)), (vid(i + 1, j + 1), vid(i, j + 1)), (vid(i, j + 1), vid(i, j))]
    across = [(vid(15, k), vid(15, k + 1)) for k in range(N)]
    seg = m.vertices[np.asarray(ring + across)]

    def fake_generate_seams(mesh, ckpt_path, **kw):
        return seg, {"R": 0.0, "stand_in": True}

    def fake_generate_seam_sets(mesh, ckpt_path, **kw):
        n = kw.get("n_samples", 1)
        one = {"n_tokens": 6 * len(seg) + 2, "n_segments": len(seg), "r": 0.0, "ended": True,
               "endpoint_on_vertex_fraction": 1.0, "tokens": [0]}
        return [seg] * n, {"R": 0.0, "generation_seconds": 0.0, "samples": [one] * n}

    monkeypatch.setattr(seamgpt.train.generate, "generate_seams", fake_generate_seams)
    monkeypatch.setattr(seamgpt.train.generate, "generate_seam_sets", fake_generate_seam_sets)
    monkeypatch.setattr(seamgpt.train.generate, "preload_model", lambda *a, **k: None)
    return m


def test_the_model_source_joins_its_specks_and_the_flag_keeps_them(ring_model, tmp_path):
    m = ring_model
    s = seams_for(m, "model", ckpt="unused")
    assert n_charts(m, s.cut) == 2 and s.snap.extra["specks"] == {"specks": 1, "edges": 2}
    s0 = seams_for(m, "model", ckpt="unused", min_chart_area=0.0)
    assert n_charts(m, s0.cut) == 3 and s0.snap.extra["specks"]["specks"] == 0
    # artist and file seams are snapped as they are: only the model's are the snapper's to mend
    from seamgpt.infer.backend.snap import snap_segments

    assert "specks" not in snap_segments(m, m.vertices[m.topology.edges[s0.cut]]).extra
    # through infer, with several sets judged (the judge's snaps) and with one
    from seamgpt.infer.inference import InferOptions, infer_mesh

    for samples in (1, 2):
        for frac, charts in ((MIN_CHART_AREA, 2), (0.0, 3)):
            opts = InferOptions(ckpt="unused", samples=samples, min_chart_area=frac, max_distortion=0, previews=False, html=False)
            rep = infer_mesh(m, tmp_path / f"g{samples}_{frac}.glb", opts.config("model"))
            assert rep["charts"] == charts, (samples, frac)
            assert rep["snap"]["extra"]["specks"]["specks"] == (1 if frac else 0)


def test_min_chart_area_is_checked():
    from seamgpt.infer.sources import ModelOptions

    with pytest.raises(ValueError, match="min_chart_area"):
        ModelOptions(min_chart_area=1.5)
    with pytest.raises(ValueError, match="min_chart_area"):
        ModelOptions(min_chart_area=-0.1)
