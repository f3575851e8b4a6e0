"""Anchor adjacency (issue 9): anchors carry their mesh neighbours, and a tail's coordinates favour
the neighbours of its head's anchor. Causal, cached exactly, normalised; off at bias 0."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from seamgpt import tokenizer
from seamgpt.seam_extract.procedural import uv_cylinder, uv_torus
from seamgpt.train.config import named_model_config
from seamgpt.train.data import Record, SampleConfig, collate, make_sample, pad_anchors
from seamgpt.train.model import SeamGPT

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _mesh_inputs(mesh, degree):
    norm = tokenizer.fit_normalization(mesh.vertices)
    v = norm.apply(mesh.vertices)
    a = tokenizer.vertex_anchors(v, 4096, 0)
    return v, a, tokenizer.anchor_neighbours(a, v, mesh.faces, degree)


def test_neighbours_are_mesh_edges_both_ways_nearest_first():
    mesh = uv_torus(12, 6)
    v, a, nb = _mesh_inputs(mesh, 8)
    keys = tokenizer.vertex_keys(tokenizer.quantize(a))
    vk = tokenizer.vertex_keys(tokenizer.quantize(v))
    edges = {tuple(sorted(p)) for f in mesh.faces for p in ((vk[f[0]], vk[f[1]]), (vk[f[1]], vk[f[2]]), (vk[f[2]], vk[f[0]]))}
    n_found = 0
    for i, row in enumerate(nb):
        row = row[row >= 0]
        n_found += len(row)
        for j in row:
            assert tuple(sorted((keys[i], keys[j]))) in edges and i in nb[j]
        d = np.linalg.norm(a[row] - a[i], axis=1)
        assert np.all(np.diff(d) >= -1e-7)
    assert n_found == 2 * len(edges)  # a torus's vertices have degree 6 <= 8: none dropped
    capped = tokenizer.anchor_neighbours(a, v, mesh.faces, 2)
    assert capped.shape == (len(a), 2) and np.array_equal(capped, nb[:, :2])
    with pytest.raises(ValueError, match="degree"):
        tokenizer.anchor_neighbours(a, v, mesh.faces, 0)


def test_pad_anchors_keeps_neighbour_columns_and_pads_them_with_minus_one():
    a = np.array([[0.1, 0.2, 0.3, 1, -1], [0.0, 0.0, 0.0, 0, -1]], np.float32)
    out = pad_anchors([a, a[:1]])
    assert out.shape == (2, 2, 6)
    assert out[1, 1].tolist() == [0, 0, 0, 0, -1, -1] and out[0, 0, 4:].tolist() == [1, -1]
    assert pad_anchors([a[:, :3]]).shape == (1, 2, 4)
    with pytest.raises(ValueError, match="widths"):
        pad_anchors([a, a[:, :3]])


def _model(bias=None):
    torch.manual_seed(0)
    cfg = named_model_config("tiny")
    cfg.decoder.anchor_adjacent = 8
    m = SeamGPT(cfg).double().eval()
    if bias is not None:
        with torch.no_grad():
            m.decoder.anchor_adj_bias.fill_(bias)
    return m


def _batch(model, mesh):
    norm = tokenizer.fit_normalization(mesh.vertices)
    tok = tokenizer.tokenize_mesh(mesh, norm)
    rec = Record("m", tok.tokens, norm.apply(mesh.vertices).astype(np.float32), mesh.faces, tok.n_segments / mesh.n_vertices)
    e, d = model.cfg.encoder, model.cfg.decoder
    sc = SampleConfig(n_vertex_points=e.n_vertex_points, n_edge_points=e.n_edge_points, max_window=60, augment=False,
                      n_anchors=d.anchor_max, anchor_degree=d.anchor_adjacent)
    b = collate([make_sample(rec, sc, 0, 0), make_sample(rec, sc, 0, 1)])
    return b["tokens"], b["points"].double(), b["r"].double(), b["anchors"].double()


def test_adjacency_is_causal_cached_exactly_and_normalised():
    model = _model()
    tok, pts, r, anchors = _batch(model, uv_cylinder(10, 3))
    assert anchors.shape[-1] == 4 + 8 and (anchors[..., 4:] >= 0).any()
    length = tok.shape[1]
    with torch.no_grad():
        mem, _ = model.memory(pts, r, sample=False)
        a = model.anchors(pts, anchors)
        base = model.decoder(tok, mem, a)
        torch.testing.assert_close(base.exp().sum(-1), torch.ones(2, length, dtype=torch.float64))
        for t in range(1, length, 5):
            pert = tok.clone()
            pert[:, t] = (pert[:, t] + 7) % tokenizer.N_BINS
            torch.testing.assert_close(model.decoder(pert, mem, a)[:, :t], base[:, :t], rtol=0, atol=1e-12)
        cache = model.decoder.new_cache(mem, length, a)
        steps = torch.stack([model.decoder.step(tok[:, i], cache) for i in range(length)], dim=1)
        torch.testing.assert_close(steps, base, rtol=0, atol=1e-9)


def test_the_bias_raises_the_tail_targets_and_is_off_at_zero():
    mesh = uv_cylinder(10, 3)
    on, off = _model(bias=6.0), _model(bias=0.0)
    tok, pts, r, anchors = _batch(on, mesh)
    cfg = named_model_config("tiny")
    cfg.decoder.anchor_adjacent = 0
    plain = SeamGPT(cfg).double().eval()
    plain.load_state_dict({k: v for k, v in off.state_dict().items() if k != "decoder.anchor_adj_bias"})
    with torch.no_grad():
        lp = {}
        for name, m in (("on", on), ("off", off), ("plain", plain)):
            out, _ = m(tok, pts, r, sample=False, anchors=anchors if name != "plain" else anchors[..., :4])
            lp[name] = out.gather(-1, tok[:, 1:, None].clamp(max=tokenizer.VOCAB_SIZE - 1)).squeeze(-1)
    torch.testing.assert_close(lp["off"], lp["plain"], rtol=0, atol=1e-10)
    t = torch.arange(lp["on"].shape[1])
    tail_y = ((t % 6) == 3) & (tok[:, 1:] < tokenizer.N_BINS)  # position t predicts token t+1: a tail's y
    # every artist seam segment is a mesh edge: its tail is a neighbour of its head's anchor
    assert (lp["on"][tail_y] - lp["off"][tail_y]).mean() > 0.5
