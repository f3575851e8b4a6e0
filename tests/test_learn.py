"""The model learns (issue 9): a short tiny run on a fixed procedural set ends below the offset
baseline the test fits itself; the copy and anchor heads keep causality, cache == full forward
and a normalised next-token distribution; the counting baselines are proper distributions.

    pytest tests/test_learn.py -q          # about a minute on 2 shared cores
"""

from __future__ import annotations

import sys
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import pytest
import torch

from seamgpt import tokenizer
from seamgpt.train.config import named_model_config
from seamgpt.train.model import SeamGPT

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from baselines import CopyBaseline, OffsetBaseline, score  # noqa: E402


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _inputs(model: SeamGPT, b: int, length: int, n_values: int, seed: int = 1):
    """Tokens drawn from few values, so that vertices repeat and prefixes match (the copy head
    has candidates), and points whose vertex points are the anchors."""
    g = torch.Generator().manual_seed(seed)
    e = model.cfg.encoder
    tok = torch.randint(0, n_values, (b, length), generator=g) * (tokenizer.N_BINS // n_values)
    tok[:, 0] = tokenizer.BOS
    pts = torch.rand(b, e.n_points, 7, generator=g, dtype=torch.float64) * 2 - 1
    pts[:, : e.n_vertex_points, 6], pts[:, e.n_vertex_points :, 6] = 1.0, 0.0
    return tok, pts, torch.rand(b, generator=g, dtype=torch.float64)


@pytest.mark.parametrize("name", ["tiny", "flat-tiny"])
def test_copy_and_anchor_heads_are_causal_normalised_and_cached_exactly(name):
    torch.manual_seed(0)
    model = SeamGPT(named_model_config(name)).double().eval()
    assert model.cfg.decoder.pointer and model.cfg.decoder.anchor_pointer
    length = 38
    tok, pts, r = _inputs(model, 2, length, n_values=4)
    with torch.no_grad():
        mem, _ = model.memory(pts, r, sample=False)
        anchors = model.anchors(pts)
        base = model.decoder(tok, mem, anchors)
        torch.testing.assert_close(base.exp().sum(-1), torch.ones(2, length, dtype=torch.float64))
        # the copy head is live: a repeated vertex's coordinate gets more than the token share
        assert (base.exp()[..., : tokenizer.N_BINS].amax(-1) > 0.05).any()
        for t in range(1, length):
            pert = tok.clone()
            pert[:, t] = (pert[:, t] + 7) % tokenizer.N_BINS
            out = model.decoder(pert, mem, anchors)
            torch.testing.assert_close(out[:, :t], base[:, :t], rtol=0, atol=1e-12)
            assert (out[:, t] - base[:, t]).abs().max() > 1e-9
        cache = model.decoder.new_cache(mem, length, anchors)
        steps = torch.stack([model.decoder.step(tok[:, i], cache) for i in range(length)], dim=1)
        torch.testing.assert_close(steps, base, rtol=0, atol=1e-9)
        # the anchors reach the output: other points, other distribution
        other = model.decoder(tok, mem, model.anchors(pts.flip(0)))
        assert (other - base).abs().max() > 1e-6


def _seq(segments) -> np.ndarray:
    return np.array([tokenizer.BOS, *[c for s in segments for c in s], tokenizer.EOS])


def test_baselines_are_distributions_and_the_copy_baseline_copies():
    rng = np.random.default_rng(0)
    seqs = []
    for _ in range(20):  # chains: every head after the first is the previous tail
        v = [tuple(int(x) for x in rng.integers(0, 800, 3))]  # no chain reaches the last bin
        for _ in range(8):
            v.append(tuple(int(x) for x in np.clip(np.array(v[-1]) + rng.integers(1, 20, 3), 0, 1023)))
        seqs.append(_seq([(*v[i], *v[i + 1]) for i in range(len(v) - 1)]))
    off, cp = OffsetBaseline().fit(seqs[:15]), CopyBaseline().fit(seqs[:15])
    # the per-coordinate distribution sums to 1 wherever it is used
    s = seqs[15]
    for p in range(1, len(s) - 1):
        assert abs(off.coord_dist(s, p).sum() - 1) < 1e-9
    so, sc = score(off, seqs[15:]), score(cp, seqs[15:])
    assert np.isfinite(so["ce"]) and so["n_tokens"] == sum(len(q) - 1 for q in seqs[15:])
    # every head after the first repeats the previous tail: given y1, copying z1 and x1 is nearly free
    assert cp.lam[1] > 0.5 and cp.lam[2] > 0.5
    for q in seqs[15:]:
        lp_copy, lp_off = cp.token_logprobs(q), off.token_logprobs(q)
        later_z1_x1 = np.array([p for p in range(7, len(q) - 1) if (p - 1) % 6 in (1, 2)])
        assert np.all(lp_copy[later_z1_x1 - 1] > np.log(0.9))
        assert np.all(lp_off[later_z1_x1 - 1] < np.log(0.5))
    assert sc["ce"] < so["ce"]


def test_tiny_run_beats_the_offset_baseline_it_is_measured_against(tmp_path):
    """Trains the README's tiny model briefly (60 steps) on a fixed procedural set; val CE (every
    val target) must end below the offset and copy baselines fitted on the same training split,
    and well below the untrained model's (the copy head alone starts below the offset baseline
    on such regular meshes, so that comparison alone would not show learning)."""
    from seamgpt.train.checkpoint import latest_checkpoint, load_model
    from seamgpt.train.config import named_run_config
    from seamgpt.train.data import eval_batches, open_source
    from seamgpt.train.data import SampleConfig
    from seamgpt.train.objectives import evaluate
    from seamgpt.train.trainer import train

    data = "procedural:48"
    cfg = named_run_config("tiny")
    cfg.train.max_steps, cfg.train.eval_samples, cfg.train.ckpt_every = 60, 0, 60
    train_src, val_src = open_source(data, "pretrain"), open_source(data, "val")
    assert max(len(val_src[i].tokens) for i in range(len(val_src))) <= cfg.train.max_window  # whole sequences

    train_seqs = [train_src[i].tokens for i in range(len(train_src))]
    val_seqs = [val_src[i].tokens for i in range(len(val_src))]
    offset = score(OffsetBaseline().fit(train_seqs), val_seqs)
    copy = score(CopyBaseline().fit(train_seqs), val_seqs)

    def val_ce(model) -> float:
        batches = eval_batches(val_src, SampleConfig.for_run(cfg, augment=False), n_samples=0, batch_size=4)
        total, count = evaluate(model, batches, torch.device("cpu"), nullcontext())
        assert count == offset["n_tokens"]  # the same targets as the baseline
        return total / count

    torch.manual_seed(cfg.train.seed)
    start = val_ce(SeamGPT(cfg.model))
    train(cfg, data, tmp_path / "run", progress=False)
    model, _ = load_model(latest_checkpoint(tmp_path / "run"))
    end = val_ce(model)
    assert end < offset["ce"], (end, offset["ce"])
    assert end < start - 0.3, (start, end)  # measured: 2.76 -> 2.19 (offset 4.59)
    assert end < copy["ce"], (end, copy["ce"])  # it also beats copying alone


def _canonical_tokens(n_seq: int, seed: int = 0) -> torch.Tensor:
    """BOS + the tokenizer's own sequences of random chains (sorted, tail > head), padded."""
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(n_seq):
        v = rng.integers(0, 40, (12, 3)) * 25  # few values: heads and tails repeat
        seg = np.stack([v[:-1], v[1:]], 1).astype(np.float64) / 512.0 - 1.0
        norm = tokenizer.Normalization(center=np.zeros(3), scale=1.0)
        rows.append(tokenizer.tokenize_segments(seg, norm).tokens)
    n = max(len(r) for r in rows)
    out = np.full((n_seq, n), tokenizer.PAD)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return torch.from_numpy(out)


def test_pointer_order_never_excludes_a_target_the_tokenizer_writes():
    """The order rule of the copy/anchor candidates bounds each endpoint from below; on the
    tokenizer's sequences (and every window of them on segment boundaries) the target itself is
    never below its bound, so the rule only removes endpoints the tokenizer never writes."""
    dec = SeamGPT(named_model_config("tiny")).decoder
    tok = _canonical_tokens(6)
    for start in (0, 6, 12):  # windows start one token before a segment
        w = tok[:, start:]
        keys, coords = dec._vertex_keys(w)
        t = torch.arange(w.shape[1] - 1)
        u, j = t // 3, t % 3
        thr = dec._order_threshold(coords, u)
        target = w[:, 1:]
        is_coord = target < tokenizer.N_BINS
        nv = coords.shape[1]
        # the endpoint the target completes, as the candidate of itself
        own = coords[:, u.clamp(max=nv - 1)]  # (B, T, 3)
        cur = torch.stack([w[:, (3 * u + 1 + i).clamp(max=w.shape[1] - 1)] for i in range(2)], -1)
        ck = torch.stack([dec._candidate_keys(own[:, k : k + 1], cur[:, k : k + 1], j[k : k + 1])[:, 0, 0]
                          for k in range(len(t))], 1)
        ok = (own[..., 0] >= 0) & is_coord & (u < nv)[None]
        assert ok.any()
        assert (ck[ok] >= thr[ok]).all()
        # and the rule bites: some vertex of the window is below some bound
        assert (thr > 0).any()


def test_chunked_pointer_equals_one_pass_and_vertex_anchors_are_used():
    torch.manual_seed(0)
    cfg = named_model_config("tiny")
    model = SeamGPT(cfg).double().eval()
    tok = _canonical_tokens(2, seed=3)
    pts = torch.rand(2, cfg.encoder.n_points, 7, dtype=torch.float64) * 2 - 1
    r = torch.full((2,), 0.2, dtype=torch.float64)
    verts = np.random.default_rng(0).random((50, 3)) * 2 - 1
    a = torch.from_numpy(np.stack([np.c_[tokenizer.vertex_anchors(verts, 64, s), np.ones(50)] for s in (0, 1)]))
    with torch.no_grad():
        one, _ = model(tok, pts, r, sample=False, anchors=a)
        model.decoder.cfg.pointer_chunk = 7
        chunked, _ = model(tok, pts, r, sample=False, anchors=a)
        other, _ = model(tok, pts, r, sample=False, anchors=a.flip(1)[:, :10])
    torch.testing.assert_close(chunked, one, rtol=0, atol=1e-10)
    assert (other - one).abs().max() > 1e-6
    # under autograd the chunks are recomputed in backward: same gradient as one pass
    model.train()
    grads = []
    for chunk in (7, 4096):
        model.zero_grad()
        model.decoder.cfg.pointer_chunk = chunk
        lp, _ = model(tok, pts, r, sample=False, anchors=a)
        lp[..., :5].sum().backward()
        grads.append(model.decoder.ptr_query.weight.grad.clone())
    torch.testing.assert_close(grads[0], grads[1], rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("augment", [False, True])
def test_anchors_are_the_whole_vertex_set_and_every_target_keeps_mass(augment):
    """A procedural mesh's anchors are its whole vertex set (fewer than anchor_max), augmented or
    not, and the mixture gives every coordinate target a finite log-probability: the anchor
    head's masks (prefix rule, order) never leave a target with only the token head's share at
    -inf. (Some procedural seam endpoints are no mesh vertex: sample 1 of procedural:48 has 4
    of 74 off the anchors, so "every endpoint is an anchor" is not an invariant of the data.)"""
    from seamgpt.train.config import named_run_config
    from seamgpt.train.data import collate, make_sample, open_source
    from seamgpt.train.data import SampleConfig

    cfg = named_run_config("tiny")
    src = open_source("procedural:48", "pretrain")
    sc = SampleConfig.for_run(cfg, augment=augment)
    samples = [make_sample(src[i], sc, 0, i) for i in range(6)]
    for s in samples:
        assert 0 < int((np.asarray(s["anchors"])[:, 3] > 0.5).sum()) < cfg.model.decoder.anchor_max
    batch = collate(samples)
    torch.manual_seed(0)
    model = SeamGPT(cfg.model).double().eval()
    tok, pts = batch["tokens"], batch["points"].double()
    with torch.no_grad():
        lp, _ = model(tok, pts, batch["r"].double(), sample=False, anchors=batch["anchors"].double())
    target = tok[:, 1:]
    got = lp[:, :-1].gather(-1, target[..., None])[..., 0][target < tokenizer.N_BINS]
    assert torch.isfinite(got).all()
