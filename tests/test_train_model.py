"""Model invariants: causality at every hourglass level, level alignment, cache == full forward."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from seamgpt import tokenizer
from seamgpt.train.config import named_model_config
from seamgpt.train.model import DecoderConfig, EncoderConfig, ModelConfig, SeamGPT
from seamgpt.train.model.encoder import farthest_point_sample


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _model(name: str, seed: int = 0) -> SeamGPT:
    torch.manual_seed(seed)
    return SeamGPT(named_model_config(name)).double().eval()


def _inputs(model: SeamGPT, b: int, length: int, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    e = model.cfg.encoder
    tok = torch.randint(0, tokenizer.N_BINS, (b, length), generator=g)
    tok[:, 0] = tokenizer.BOS
    pts = torch.rand(b, e.n_points, 7, generator=g, dtype=torch.float64) * 2 - 1
    pts[:, : e.n_vertex_points, 6], pts[:, e.n_vertex_points :, 6] = 1.0, 0.0
    r = torch.rand(b, generator=g, dtype=torch.float64)
    return tok, pts, r


def test_vocab_matches_tokenizer():
    assert named_model_config("tiny").decoder.vocab_size == tokenizer.VOCAB_SIZE
    assert named_model_config("paper").decoder.group == tokenizer.TOKENS_PER_SEGMENT


@pytest.mark.parametrize("name", ["tiny", "flat-tiny"])
@pytest.mark.parametrize("length", [23, 38])  # not multiples of 6: partial last groups at both levels
def test_perturbing_token_t_leaves_earlier_logits_unchanged(name, length):
    model = _model(name)
    tok, pts, r = _inputs(model, 2, length)
    with torch.no_grad():
        mem, _ = model.memory(pts, r, sample=False)
        base = model.decoder(tok, mem)
        for t in range(1, length):
            pert = tok.clone()
            pert[:, t] = (pert[:, t] + 1 + t) % tokenizer.N_BINS
            out = model.decoder(pert, mem)
            torch.testing.assert_close(out[:, :t], base[:, :t], rtol=0, atol=1e-12)
            # the perturbed position itself must see its own token, or the test proves nothing
            assert (out[:, t] - base[:, t]).abs().max() > 1e-6


def _level_inputs(model: SeamGPT, tok, mem) -> list[torch.Tensor]:
    """Outputs of each shortening layer: the inputs of levels 1 and 2."""
    seen = []
    hooks = [m.register_forward_hook(lambda _m, _i, o: seen.append(o)) for m in model.decoder.shorten]
    try:
        model.decoder(tok, mem)
    finally:
        for h in hooks:
            h.remove()
    return seen


@pytest.mark.parametrize("length", [25, 31, 36])
def test_levels_are_causal_and_aligned_with_vertices_and_segments(length):
    """Level 1 position g must depend on tokens <= 3g only, and level 2 position h on tokens <= 6h;
    a token of vertex v (positions 3v+1..3v+3) first reaches level-1 group v+1, a token of segment s
    first reaches level-2 group s+1."""
    model = _model("tiny")
    tok, pts, r = _inputs(model, 1, length)
    with torch.no_grad():
        mem, _ = model.memory(pts, r, sample=False)
        base = _level_inputs(model, tok, mem)
        assert base[0].shape[1] == -(-length // 3)
        assert base[1].shape[1] == -(-base[0].shape[1] // 2)
        for t in range(1, length):
            pert = tok.clone()
            pert[:, t] = (pert[:, t] + 5) % tokenizer.N_BINS
            out = _level_inputs(model, pert, mem)
            for level, k in ((0, 3), (1, 6)):
                first = -(-t // k)  # the first group holding token t: ceil(t / k)
                diff = (out[level] - base[level]).abs().amax(dim=(0, 2))
                assert torch.all(diff[:first] == 0), (level, t)
                if first < len(diff):
                    assert diff[first] > 0, (level, t)


@pytest.mark.parametrize("name", ["tiny", "flat-tiny"])
def test_cached_steps_equal_full_forward(name):
    model = _model(name, seed=3)
    tok, pts, r = _inputs(model, 2, 29)
    with torch.no_grad():
        mem, _ = model.memory(pts, r, sample=False)
        full = model.decoder(tok, mem)
        cache = model.decoder.new_cache(mem, tok.shape[1])
        steps = torch.stack([model.decoder.step(tok[:, i], cache) for i in range(tok.shape[1])], dim=1)
    torch.testing.assert_close(steps, full, rtol=0, atol=1e-9)


def test_full_model_forward_shapes_and_kl():
    model = _model("tiny")
    tok, pts, r = _inputs(model, 3, 17)
    # anchors: the written vertices themselves, each joined to the next (so the adjacency bias
    # of a tail's coordinates is reached too)
    yzx = tok[:, 1:16].reshape(3, 5, 3)
    xyz = tokenizer.dequantize(yzx[..., [2, 0, 1]].numpy())
    nbr = np.stack([np.r_[1:5, 0], np.r_[4, 0:4]], 1).astype(np.float64)  # (5, 2) ring
    anchors = torch.from_numpy(np.concatenate([xyz, np.ones((3, 5, 1)), np.broadcast_to(nbr, (3, 5, 2))], -1))
    logits, kl = model(tok, pts, r, sample=True, anchors=anchors)
    assert logits.shape == (3, 17, tokenizer.VOCAB_SIZE)
    assert kl.ndim == 0 and float(kl.detach()) >= 0
    # with the copy/anchor head the rows are the mixture's log-probabilities: normalised over the vocabulary
    torch.testing.assert_close(torch.logsumexp(logits.detach(), -1), torch.zeros(3, 17, dtype=logits.dtype), atol=1e-6, rtol=0)
    logits.sum().backward()  # every parameter reached by the loss gets a gradient
    missing = [n for n, p in model.named_parameters() if p.grad is None]
    assert not missing, missing


def test_farthest_point_sample_picks_distinct_spread_points():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(2, 300, 3, generator=g)
    idx = farthest_point_sample(x, 40)
    assert idx.shape == (2, 40)
    for row in idx:
        assert len(set(row.tolist())) == 40
    # FPS minimum pairwise spacing beats a random subset's
    sel = x[0, idx[0]]
    rnd = x[0, torch.randperm(300, generator=g)[:40]]
    assert torch.pdist(sel).min() > torch.pdist(rnd).min()


def test_encoder_queries_keep_vertex_edge_proportion():
    model = _model("tiny")
    e = model.cfg.encoder
    _, pts, _ = _inputs(model, 1, 7)
    qi = model.encoder.query_indices(pts)
    n_vertex_queries = int((qi < e.n_vertex_points).sum())
    assert n_vertex_queries == round(e.n_latents * e.n_vertex_points / e.n_points)


def test_config_validation_and_round_trip():
    cfg = named_model_config("small")
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    flat = named_model_config("flat-small")
    assert flat.decoder.n_layers == cfg.decoder.n_layers and flat.decoder.width == cfg.decoder.width
    with pytest.raises(ValueError):
        DecoderConfig(shortening=(3,), pre=(1, 1), post=(1,))
    with pytest.raises(ValueError):
        DecoderConfig(width=64, n_heads=4, head_dim=15)
    with pytest.raises(ValueError):
        EncoderConfig(n_vertex_points=4, n_edge_points=4, n_latents=9)
    with pytest.raises(ValueError, match="unknown model config"):
        named_model_config("huge")
    paper = named_model_config("paper")
    assert (paper.decoder.pre, paper.decoder.mid, paper.decoder.post) == ((2, 4), 12, (4, 2))
    assert paper.decoder.width == 1536 and paper.decoder.n_heads * paper.decoder.head_dim == 1024
    assert paper.encoder.n_points == 61440 and paper.encoder.n_latents == 3072


def test_sequence_longer_than_max_positions_is_refused():
    model = _model("tiny")
    tok = torch.zeros(1, model.cfg.decoder.max_positions + 1, dtype=torch.long)
    with pytest.raises(ValueError, match="max_positions"):
        model.decoder(tok, torch.zeros(1, 2, model.cfg.decoder.width, dtype=torch.float64))


def test_bf16_autocast_runs_the_full_and_cached_paths():
    """The CUDA path uses bf16 autocast; CPU autocast exercises the same dtype plumbing here."""
    torch.manual_seed(0)
    model = SeamGPT(named_model_config("tiny")).eval()
    tok, pts, r = _inputs(model, 2, 20)
    pts, r = pts.float(), r.float()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        mem, kl = model.memory(pts, r, sample=False)
        full = model.decoder(tok, mem).float()
        cache = model.decoder.new_cache(mem, tok.shape[1])
        steps = torch.stack([model.decoder.step(tok[:, i], cache) for i in range(tok.shape[1])], 1).float()
    assert kl.dtype == torch.float32 and torch.isfinite(full).all()
    assert (steps - full).abs().max() < 0.05 * full.abs().max()
    # and it computes the float32 model's function, to bf16's precision
    with torch.no_grad():
        ref = model.decoder(tok, model.memory(pts, r, sample=False)[0]).float()
    assert (full - ref).abs().max() < 0.05 * ref.abs().max()
    assert (full.argmax(-1) == ref.argmax(-1)).float().mean() > 0.9


def test_forward_and_step_return_log_probabilities_with_or_without_the_copy_head():
    """One kind of output whatever the head: the decoder's rows are normalised log-probabilities
    (the token head's, or the copy/anchor mixture's), in the full forward and the cached step alike."""
    from dataclasses import replace

    base = named_model_config("tiny")
    plain = replace(base, decoder=replace(base.decoder, pointer=False, anchor_pointer=False, anchor_adjacent=0))
    for cfg in (base, plain):
        torch.manual_seed(0)
        model = SeamGPT(cfg).double().eval()
        tok, pts, r = _inputs(model, 2, 13)
        with torch.no_grad():
            whole, _ = model(tok, pts, r, sample=False)  # with the anchor head where the model has one
            mem, _ = model.memory(pts, r, sample=False)
            full = model.decoder(tok, mem)  # what the cache (built without anchors) steps through
            cache = model.decoder.new_cache(mem, tok.shape[1])
            steps = torch.stack([model.decoder.step(tok[:, i], cache) for i in range(tok.shape[1])], 1)
        for out in (whole, full, steps):
            torch.testing.assert_close(torch.logsumexp(out, -1), torch.zeros(2, 13, dtype=out.dtype), atol=1e-9, rtol=0)
        torch.testing.assert_close(steps, full, atol=1e-9, rtol=0)
