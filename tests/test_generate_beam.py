"""Segment beam search: the cache's row selection is exact, k = 1 is greedy, a forced tail is
avoided, and what beam search writes passes the order and on-mesh masks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from seamgpt.seam_extract.procedural import uv_cube, uv_torus
from seamgpt.tokenizer import BOS, EOS, N_BINS, PAD, VOCAB_SIZE, decode, fit_normalization, sample_point_condition, vertex_keys
from seamgpt.train.config import named_model_config
from seamgpt.train.decoding import SeamConstraint, mesh_keys, sequence_admitted
from seamgpt.train.data import pad_anchors
from seamgpt.train.generate import GenerateConfig, _segment_beam, generate_tokens, mesh_anchors
from seamgpt.train.model import SeamGPT

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _model(seed=0):
    torch.manual_seed(seed)
    m = SeamGPT(named_model_config("tiny")).eval()
    with torch.no_grad():
        m.decoder.head.weight[EOS] = 0.0  # untrained: keep EOS unlikely so sequences run long
    return m.double()


def _points(model, mesh):
    e = model.cfg.encoder
    norm = fit_normalization(mesh.vertices)
    return sample_point_condition(mesh, e.n_vertex_points, e.n_edge_points, 0, norm).as_array(), norm


def test_cache_row_selection_equals_recomputing_the_selected_sequences():
    model = _model()
    pts, _ = _points(model, uv_torus())
    p = torch.as_tensor(pts, dtype=torch.float64)[None].expand(3, -1, -1)
    gen = torch.Generator().manual_seed(0)
    tok = torch.cat([torch.full((3, 1), BOS), torch.randint(0, N_BINS, (3, 20), generator=gen)], 1)
    with torch.no_grad():
        mem, _ = model.memory(p, torch.full((3,), 0.2, dtype=torch.float64), sample=False)
        anchors = model.anchors(p)
        cache = model.decoder.new_cache(mem, 40, anchors)
        for t in range(14):  # mid-segment, mid-vertex: every level holds a partial group
            model.decoder.step(tok[:, t], cache)
        rows = torch.tensor([2, 0, 2])
        cache.select(rows)
        tok = tok[rows]
        stepped = torch.stack([model.decoder.step(tok[:, t], cache) for t in range(14, 21)], 1)
        full = model.decoder(tok, mem, anchors)[:, 14:21]
    assert torch.allclose(stepped, full, atol=1e-9)


@pytest.mark.parametrize("on_mesh", [False, True])
def test_beam_of_one_is_token_wise_greedy(on_mesh):
    model = _model(seed=3)
    pts, norm = _points(model, uv_cube())
    keys = mesh_keys(norm.apply(uv_cube().vertices)) if on_mesh else None
    cfg = GenerateConfig(max_tokens=50, on_mesh=on_mesh)
    greedy, _ = generate_tokens(model, pts, 0.2, cfg, keys=keys)
    p = torch.as_tensor(pts, dtype=torch.float64)[None]
    with torch.no_grad():
        mem, _ = model.memory(p, torch.tensor([0.2], dtype=torch.float64), sample=False)
        a = pad_anchors([mesh_anchors(model, pts[pts[:, 6] > 0.5, :3])])  # what generate_tokens passes
        cache = model.decoder.new_cache(mem, 50, model.anchors(p, torch.as_tensor(a, dtype=torch.float64)))
        seq = torch.full((1, 50), PAD)
        seq[:, 0] = BOS
        n = _segment_beam(model, cache, SeamConstraint(1, keys), seq, 1, "cpu", segment_eos=False)
    row = seq[0, :n].numpy()
    stop = np.flatnonzero(row == EOS)
    row = row[: stop[0] + 1] if len(stop) else row[row != PAD]
    assert len(greedy[0]) > 13 and np.array_equal(row, greedy[0])


@pytest.mark.parametrize("on_mesh", [False, True])
def test_beam_output_passes_the_masks(on_mesh):
    model = _model(seed=5)
    mesh = uv_cube()
    pts, norm = _points(model, mesh)
    keys = mesh_keys(norm.apply(mesh.vertices))
    cfg = GenerateConfig(max_tokens=62, on_mesh=on_mesh, beam=3, n_samples=2, segment_eos=False)  # untrained: runs long
    seqs, _ = generate_tokens(model, pts, 0.2, cfg, keys=keys)
    assert len(seqs) == 2 and np.array_equal(seqs[0], seqs[1])  # greedy: samples agree
    for s in seqs:
        assert len(s) > 13 and sequence_admitted(s, keys if on_mesh else None)
        if on_mesh:
            assert np.isin(vertex_keys(decode(s)).reshape(-1), keys).all()


def test_beam_needs_greedy_cached_decoding():
    with pytest.raises(ValueError, match="temperature 0"):
        GenerateConfig(beam=2, temperature=1.0)
    with pytest.raises(ValueError, match="beam must be"):
        GenerateConfig(beam=0)


class _TrapDecoder:
    """A stand-in decoder whose next-token law is a table over the tokens written so far.

    Segment 1 is (10,10,10)-(20,20,20). At the next head, repeating (10,10,10) is likelier (0.6)
    than (30,30,30) (0.4), but a repeated head's likely tail is (20,20,20) again, which the order
    mask forbids: the allowed tails have 1e-3 of the mass between them. After (30,30,30) the tail
    (40,40,40) is near certain. Then EOS."""

    def __init__(self) -> None:
        self.hist: list[list[int]] = []

    def new_cache(self, rows):
        cache = _TrapCache()
        cache.hist = [[] for _ in range(rows)]
        return cache

    def step(self, tok, cache):
        out = torch.full((len(cache.hist), VOCAB_SIZE), 1e-9, dtype=torch.float64)
        for i, (h, t) in enumerate(zip(cache.hist, tok.tolist())):
            if t != BOS:
                h.append(t)
            c = [x for x in h if x < N_BINS]
            n = len(c)
            if n < 6:
                out[i, (10, 10, 10, 20, 20, 20)[n]] = 1.0
            elif n == 6:
                out[i, 10], out[i, 30] = 0.6, 0.4
            elif n < 9:
                out[i, c[6]] = 1.0  # finish the head begun
            elif n < 12 and c[6] == 10:
                out[i, 20] = 1.0 - 1e-3  # the repeat's tail wants (20, 20, 20) again
                out[i, 21:N_BINS] = 1e-3 / (N_BINS - 21)
            elif n < 12:
                out[i, 40] = 1.0
            else:
                out[i, EOS] = 1.0
        return out.log()


class _TrapCache:
    def select(self, rows):
        self.hist = [list(self.hist[int(r)]) for r in rows]


def test_beam_avoids_a_head_whose_likely_tails_the_order_forbids():
    dec = _TrapDecoder()
    model = type("M", (), {"decoder": dec})()

    def run(k):
        cache = dec.new_cache(k)
        seq = torch.full((k, 40), PAD)
        seq[:, 0] = BOS
        n = _segment_beam(model, cache, SeamConstraint(k), seq, k, "cpu", segment_eos=False)
        return decode(seq[0, :n].numpy())

    greedy, beam = run(1), run(2)
    assert greedy[1, 0].tolist() == [10, 10, 10] and greedy[1, 1].tolist() != [40, 40, 40]  # trapped
    assert beam.tolist() == [[[10, 10, 10], [20, 20, 20]], [[30, 30, 30], [40, 40, 40]]]


class _StopDecoder(_TrapDecoder):
    """Segment 1 is (10,10,10)-(20,20,20). At the next boundary EOS has 0.3 and head (30,30,30)
    0.7, so token-wise greedy goes on. `good`: the tail (40,40,40) is then certain; otherwise
    the tail's mass is spread over ~1,000 bins (what a model that wants to stop writes)."""

    def __init__(self, good: bool) -> None:
        super().__init__()
        self.good = good

    def step(self, tok, cache):
        out = torch.full((len(cache.hist), VOCAB_SIZE), 1e-12, dtype=torch.float64)
        for i, (h, t) in enumerate(zip(cache.hist, tok.tolist())):
            if t != BOS:
                h.append(t)
            n = len([x for x in h if x < N_BINS])
            if n < 6:
                out[i, (10, 10, 10, 20, 20, 20)[n]] = 1.0
            elif n == 6:
                out[i, EOS], out[i, 30] = 0.3, 0.7
            elif n < 9:
                out[i, 30] = 1.0
            elif n < 12 and self.good:
                out[i, 40] = 1.0
            elif n < 12:
                out[i, 31:N_BINS] = 1.0 / (N_BINS - 31)
            else:
                out[i, EOS] = 1.0
        return out.log()


@pytest.mark.parametrize("good", [False, True])
def test_beam_ends_where_eos_is_likelier_than_the_whole_next_segment(good):
    dec = _StopDecoder(good)
    model = type("M", (), {"decoder": dec})()

    def run(k, segment_eos):
        cache = dec.new_cache(k)
        seq = torch.full((k, 40), PAD)
        seq[:, 0] = BOS
        n = _segment_beam(model, cache, SeamConstraint(k), seq, k, "cpu", segment_eos=segment_eos)
        row = seq[0, :n].numpy()
        assert (row == EOS).sum() == 1 and row[np.flatnonzero(row == EOS)[0] + 1 :].tolist() == [PAD] * (
            n - 1 - np.flatnonzero(row == EOS)[0])
        return decode(row)

    token_rule = run(2, False)
    assert len(token_rule) == 2 and token_rule[1, 0].tolist() == [30, 30, 30]  # goes on either way
    for k in (1, 2):
        assert len(run(k, True)) == (2 if good else 1)  # a stray segment (log-prob ~ -21 < log 0.3) is not written


def test_seam_edge_match_counts_edges_through_the_vertices_within_one_bin():
    from seamgpt.train.generate import seam_edge_match

    v = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0]])
    ref = np.array([[v[0], v[1]], [v[1], v[2]], [v[2], v[3]]])
    gen = np.array([[v[1] + [1, 0, -1], v[0]],  # reversed and one bin off: still edge 0-1
                    [v[2], v[3] + [0, 2, 0]],  # two bins off vertex 3: no vertex, no match
                    [v[0], v[2]]])  # between vertices, not a reference edge
    m = seam_edge_match(gen, ref, v)
    assert (m["matched"], m["generated"], m["reference"]) == (1, 3, 3)
    assert m["precision"] == pytest.approx(1 / 3) and m["recall"] == pytest.approx(1 / 3)
    empty = seam_edge_match(np.zeros((0, 2, 3), np.int64), ref, v)
    assert empty["precision"] is None and empty["recall"] == 0.0


def test_min_segments_holds_eos_back_until_the_floor():
    con = SeamConstraint(2, min_segments=2)
    assert not con.allowed()[:, EOS].any()  # nothing written yet
    seg = np.array([10, 10, 10, 20, 20, 20])
    for tok in seg:
        con.update(np.array([tok, tok]))
    assert not con.allowed()[:, EOS].any()  # one segment: still below the floor
    for tok in seg + 20:
        con.update(np.array([tok, tok]))
    assert con.allowed()[:, EOS].all()  # two: EOS is allowed again
    con.select([1, 1])
    assert con.segments.tolist() == [2, 2]
    # a floor the mesh cannot reach: when the order mask has no segment left, EOS ends it
    keys = vertex_keys(np.array([[0, 0, 0], [1, 0, 0]]))  # tokens (y, z, x): (0, 0, 0), (0, 0, 1)
    con = SeamConstraint(1, keys, min_segments=5)
    for tok in (0, 0, 0, 0, 0, 1):
        con.update(np.array([tok]))
    allowed = con.allowed()[0]
    assert allowed[EOS] and allowed.sum() == 1
    with pytest.raises(ValueError, match="min_segments"):
        SeamConstraint(1, min_segments=-1)


def test_beam_writes_on_to_the_floor_where_it_would_have_stopped():
    dec = _StopDecoder(False)
    model = type("M", (), {"decoder": dec})()
    for floor, want in ((0, 1), (2, 2)):
        cache = dec.new_cache(2)
        seq = torch.full((2, 40), PAD)
        seq[:, 0] = BOS
        n = _segment_beam(model, cache, SeamConstraint(2, min_segments=floor), seq, 2, "cpu")
        assert len(decode(seq[0, :n].numpy())) == want


def test_min_length_is_a_floor_on_the_segments_r_asks_for():
    from seamgpt.train.generate import generate_seams, min_segments

    model = _model()
    step = model.decoder.step

    def eager_to_stop(tok, cache):  # an untrained model that wants to stop at once
        out = step(tok, cache).clone()
        out[:, EOS] += 50.0
        return out

    model.decoder.step = eager_to_stop
    mesh = uv_torus(8, 4)
    # off-mesh: the order mask alone never runs out of segments (on-mesh, a walk up the sorted
    # vertex keys can, and then EOS ends the sample below the floor)
    for beam in (1, 2):
        _, info = generate_seams(mesh, None, model=model, r=0.5, min_length=0.0, beam=beam)
        assert info["n_segments"] == 0 and info["min_segments"] == 0
        _, info = generate_seams(mesh, None, model=model, r=0.5, min_length=0.5, beam=beam)
        assert info["min_segments"] == min_segments(0.5, mesh.n_vertices, 0.5) == 8
        assert info["n_segments"] == 8  # EOS the moment the floor lets it
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="min_length"):
            generate_seams(mesh, None, model=model, min_length=bad)
