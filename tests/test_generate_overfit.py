"""End to end: the tiny model overfits a few procedural meshes until greedy decoding reproduces
their seam tokens exactly, and `seamgpt infer` turns the generated seams into the artist charts.

Slow (a few minutes on 2 shared cores): `pytest -m slow tests/test_generate_overfit.py`.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from seamgpt.train.generate import GenerateConfig, generate_tokens
from seamgpt.seam_extract.procedural import uv_cube, uv_sphere, uv_torus
from test_train_trainer import _write_fake_out
from seamgpt.tokenizer import fit_normalization, sample_points, tokenize_mesh
from seamgpt.train.checkpoint import load_model
from seamgpt.train.config import named_run_config
from seamgpt.train.data import Record
from seamgpt.train.trainer import train


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_tiny_model_overfits_and_regenerates_seams_that_unwrap_to_the_artist_charts(tmp_path):
    meshes = {"cube": uv_cube(), "sphere": uv_sphere(), "torus": uv_torus()}
    records = []
    for name, m in meshes.items():
        norm = fit_normalization(m.vertices)
        tok = tokenize_mesh(m, norm)
        rec = Record(name, tok.tokens, norm.apply(m.vertices).astype(np.float32), m.faces,
                     tok.n_segments / m.n_vertices)
        records.append((rec, ("pretrain", "val")))
    _write_fake_out(tmp_path / "data", records)

    cfg = named_run_config("tiny")
    t = cfg.train
    t.max_steps, t.batch_size, t.lr, t.warmup_steps = 300, 6, 4e-3, 20
    t.scale_range, t.rotate, t.jitter, t.mask_prob = (1.0, 1.0), "none", 0.0, 0.0  # memorise, not generalise
    t.eval_every, t.ckpt_every, t.log_every, t.eval_samples = 100, 300, 50, 3
    train(cfg, str(tmp_path / "data"), tmp_path / "run", progress=False)
    rows = [json.loads(ln) for ln in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    vals = [r["val_loss"] for r in rows if "val_loss" in r]
    assert vals[-1] < vals[0]

    model, _ = load_model(tmp_path / "run")
    e = cfg.model.encoder
    for rec, _ in records:
        # points never seen in training: the condition is resampled
        pts = sample_points(rec.vertices, rec.faces, e.n_vertex_points, e.n_edge_points, 12345).as_array()
        (seq,), _ = generate_tokens(model, pts, rec.r, GenerateConfig(max_tokens=len(rec.tokens) + 12))
        assert np.array_equal(seq, rec.tokens), rec.asset_id

    from seamgpt.infer.inference import InferConfig, infer_mesh
    from seamgpt.infer.sources import ModelOptions

    ckpt = tmp_path / "run" / "checkpoints" / "step_00000300" / "model.safetensors"
    for name, mesh in meshes.items():
        want = infer_mesh(mesh, tmp_path / f"{name}_artist.glb", InferConfig(seams="artist", previews=False))
        got = infer_mesh(mesh, tmp_path / f"{name}_model.glb",
                         InferConfig(seams="model", ckpt=str(ckpt), previews=False,
                                     generate=ModelOptions(r=records[list(meshes).index(name)][0].r)))
        assert got["charts"] == want["charts"] and got["seam_edges"] == want["seam_edges"], name
