"""Cached generation equals uncached generation; sampling controls; on-mesh output; generate_seams."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from seamgpt.train.decoding import mesh_keys, sequence_admitted
from seamgpt.train.generate import GenerateConfig, generate_seams, generate_tokens
from seamgpt.seam_extract.procedural import uv_cube, uv_torus
from seamgpt.tokenizer import BOS, EOS, decode, fit_normalization, quantize, sample_point_condition, vertex_keys
from seamgpt.train.config import named_model_config
from seamgpt.train.model import SeamGPT


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _model(name="tiny", seed=0, double=True):
    torch.manual_seed(seed)
    m = SeamGPT(named_model_config(name)).eval()
    # no training: push EOS down so random models write long sequences across many groups
    with torch.no_grad():
        m.decoder.head.weight[EOS] = 0.0  # logit 0 loses to the max of 1024 random coordinate logits
    return m.double() if double else m


def _points(model, mesh=None):
    mesh = mesh or uv_torus()
    e = model.cfg.encoder
    norm = fit_normalization(mesh.vertices)
    return sample_point_condition(mesh, e.n_vertex_points, e.n_edge_points, 0, norm).as_array(), mesh, norm


@pytest.mark.parametrize("name", ["tiny", "flat-tiny"])
@pytest.mark.parametrize("order_mask", [True, False])
def test_cached_equals_uncached_at_temperature_zero(name, order_mask):
    model = _model(name)
    pts, _, _ = _points(model)
    cfg = dict(temperature=0.0, n_samples=2, max_tokens=44, order_mask=order_mask)
    a, _ = generate_tokens(model, pts, 0.2, GenerateConfig(use_cache=True, **cfg))
    b, _ = generate_tokens(model, pts, 0.2, GenerateConfig(use_cache=False, **cfg))
    assert len(a[0]) > 13  # crosses several vertex (3) and segment (6) group boundaries
    for x, y in zip(a, b):
        assert np.array_equal(x, y)


def test_cached_equals_uncached_with_sampling_and_on_mesh():
    model = _model(seed=4)
    pts, mesh, norm = _points(model, uv_cube())
    keys = mesh_keys(norm.apply(mesh.vertices))
    cfg = dict(temperature=1.0, top_p=0.9, n_samples=3, seed=7, max_tokens=38, on_mesh=True)
    a, _ = generate_tokens(model, pts, 0.3, GenerateConfig(use_cache=True, **cfg), keys=keys)
    b, _ = generate_tokens(model, pts, 0.3, GenerateConfig(use_cache=False, **cfg), keys=keys)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
    for seq in a:
        assert seq[0] == BOS and sequence_admitted(seq, keys)
        q = decode(seq)
        assert np.isin(vertex_keys(q).reshape(-1), keys).all()  # every endpoint is a mesh vertex


def test_sampling_is_seeded_and_samples_differ():
    model = _model(double=False)
    pts, _, _ = _points(model)
    cfg = dict(temperature=1.5, top_p=1.0, n_samples=3, max_tokens=30)
    a, _ = generate_tokens(model, pts, 0.2, GenerateConfig(seed=1, **cfg))
    b, _ = generate_tokens(model, pts, 0.2, GenerateConfig(seed=1, **cfg))
    c, _ = generate_tokens(model, pts, 0.2, GenerateConfig(seed=2, **cfg))
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))
    assert not np.array_equal(a[0], a[1])  # diversity within one batch
    g, _ = generate_tokens(model, pts, 0.2, GenerateConfig(temperature=0.0, n_samples=2, max_tokens=30))
    assert np.array_equal(g[0], g[1])  # greedy samples of one mesh agree


def test_length_control_reaches_the_decoder():
    model = _model()
    pts, _, _ = _points(model)
    p = torch.as_tensor(pts, dtype=torch.float64)[None].expand(2, -1, -1)
    with torch.no_grad():
        mem, _ = model.memory(p, torch.tensor([0.1, 0.3], dtype=torch.float64), sample=False)
        tok = torch.full((2, 7), BOS)
        logits = model.decoder(tok, mem)
    assert (logits[0] - logits[1]).abs().max() > 1e-6


def test_generate_seams_from_a_checkpoint_in_the_input_frame(tmp_path):
    from seamgpt.train.checkpoint import save_checkpoint
    from seamgpt.train.config import named_run_config

    cfg = named_run_config("tiny")
    torch.manual_seed(0)
    model = SeamGPT(cfg.model)
    with torch.no_grad():  # an untrained model could stop at once: push EOS down so segments come out
        model.decoder.head.weight[EOS] = 0.0
    save_checkpoint(tmp_path, step=1, config=cfg.to_dict(), model=model)
    mesh = uv_cube()
    mesh = mesh.with_(vertices=mesh.vertices * 10.0 + 3.0)  # far from [-1, 1]
    seg, info = generate_seams(mesh, tmp_path / "checkpoints" / "step_00000001" / "model.safetensors",
                               r=0.2, n_samples=2, temperature=1.0, seed=3, on_mesh=True, max_tokens=40,
                               device="cpu")
    assert seg.ndim == 3 and seg.shape[1:] == (2, 3) and seg.dtype == np.float64
    assert info["n_segments"] == len(seg) and len(info["samples"]) == 2
    assert info["tokens_per_s"] > 0 and info["seconds"] > 0 and info["r_target"] == 0.2
    assert len(seg) >= 2  # the assertions below always run
    # on-mesh endpoints land within half a bin of a vertex, in the input frame
    d = np.linalg.norm(seg.reshape(-1, 1, 3) - mesh.vertices[None], axis=2).min(1)
    assert d.max() <= np.sqrt(3) * (mesh.bbox_diagonal / np.sqrt(3)) / 1024 + 1e-9
    assert info["endpoint_on_vertex_fraction"] == 1.0
    # and each endpoint is exactly a quantised mesh vertex: it falls back into that vertex's bins
    norm = fit_normalization(mesh.vertices)
    vq = {tuple(q) for q in quantize(norm.apply(mesh.vertices))}
    eq = quantize(norm.apply(seg.reshape(-1, 3)))
    assert all(tuple(q) in vq for q in eq)
    with pytest.raises(ValueError, match="R must be"):
        generate_seams(mesh, tmp_path, r=-1.0)
