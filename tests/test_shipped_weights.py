"""The package's weights: a run exported to fp16 weights-only loads like any checkpoint, keeps
its config and provenance, and scores like the run it came from."""

from __future__ import annotations

import json

import pytest
import torch

from seamgpt.cli import main
from seamgpt.train.checkpoint import load_checkpoint, load_model, save_checkpoint
from seamgpt.train.config import named_run_config
from seamgpt.train.model import SeamGPT
from seamgpt.train.shipped import MAX_SHIPPED_BYTES, SHIPPED, export_weights, shipped_info, shipped_weights  # noqa: F401

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_export_fp16_round_trip(tmp_path):
    cfg = named_run_config("tiny")
    torch.manual_seed(0)
    model = SeamGPT(cfg.model).eval()
    run = tmp_path / "run"
    save_checkpoint(run, step=7, config=cfg.to_dict(), model=model)
    out = tmp_path / "w.safetensors"
    info = export_weights(run, out, provenance={"data": "unit test", "steps": 7})
    full = load_checkpoint(run, weights_only=True)
    assert info["step"] == 7 and info["params"] == sum(v.numel() for v in full.model_state.values())
    half = load_checkpoint(out, weights_only=True)
    assert half.config == full.config and half.step == 7
    assert all(v.dtype == torch.float16 for v in half.model_state.values() if v.is_floating_point())
    assert out.stat().st_size < 0.6 * (run / "checkpoints" / "step_00000007" / "model.safetensors").stat().st_size
    m2, cfg2 = load_model(out)
    for (k, a), (_, b) in zip(model.state_dict().items(), m2.state_dict().items()):
        assert b.dtype == a.dtype  # loaded into the model's own float32 parameters
        assert torch.allclose(a, b, atol=2e-3, rtol=2e-3), k
    with pytest.raises(ValueError, match="dtype"):
        export_weights(run, out, dtype="int8")
    # the CLI, with provenance from a file
    prov = tmp_path / "prov.json"
    prov.write_text(json.dumps({"repositories": 3}))
    assert main(["export-weights", str(run), "-o", str(tmp_path / "c.safetensors"), "--provenance", str(prov)]) == 0
    assert main(["export-weights", str(tmp_path / "nope"), "-o", str(tmp_path / "d.safetensors")]) == 2


def test_shipped_weights_fit_the_package_and_load():
    p = shipped_weights()
    if p is None:
        pytest.skip(f"no shipped weights in this build ({SHIPPED})")
    assert p.stat().st_size <= MAX_SHIPPED_BYTES
    model, cfg = load_model(p)
    assert sum(x.numel() for x in model.parameters()) > 0
    info = shipped_info()
    assert info.get("pretrain") and info.get("finetune"), "the shipped file names the data it was trained on"


# what a preset may set: the model's size; every other option is the configs' default
SIZE_FIELDS = {"encoder": {"n_vertex_points", "n_edge_points", "n_latents", "width", "n_heads", "n_self_layers",
                           "latent_dim", "n_freqs"},
               "decoder": {"width", "n_heads", "head_dim", "shortening", "pre", "mid", "post", "max_positions",
                           "mlp_ratio", "anchor_max"}}


def test_the_defaults_are_the_shipped_model_and_presets_set_only_sizes():
    from dataclasses import asdict

    from seamgpt.train.config import PRESETS, named_model_config
    from seamgpt.train.model import DecoderConfig, EncoderConfig

    for name, preset in PRESETS.items():
        for part in ("encoder", "decoder"):
            assert set(preset[part]) <= SIZE_FIELDS[part], (name, part, set(preset[part]) - SIZE_FIELDS[part])
    p = shipped_weights()
    if p is None:
        pytest.skip(f"no shipped weights in this build ({SHIPPED})")
    _, cfg = load_model(p)
    assert cfg.model.to_dict() == named_model_config(cfg.model.name).to_dict()
    for part, default in (("encoder", EncoderConfig()), ("decoder", DecoderConfig())):
        shipped = asdict(getattr(cfg.model, part))
        options = {k: v for k, v in asdict(default).items() if k not in SIZE_FIELDS[part]}
        assert options == {k: shipped[k] for k in options}, part


def test_model_source_without_ckpt_uses_the_shipped_weights(tmp_path, monkeypatch, capsys):
    import seamgpt.train.shipped as shipped
    from seamgpt.seam_extract.procedural import uv_cylinder
    from test_infer_cli import write_obj_with_uv

    mesh = tmp_path / "cyl.obj"
    write_obj_with_uv(mesh, uv_cylinder(12, 3))
    # a build without weights: one line saying what to pass
    monkeypatch.setattr(shipped, "SHIPPED", tmp_path / "none.safetensors")
    assert main(["infer", str(mesh), "--seams", "model", "-o", str(tmp_path / "a.glb"), "--no-html", "--no-previews"]) == 2
    assert "no shipped weights" in capsys.readouterr().err
    # with weights in the package: no --ckpt needed, for infer and for eval
    cfg = named_run_config("tiny")
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "run", step=1, config=cfg.to_dict(), model=SeamGPT(cfg.model))
    export_weights(tmp_path / "run", tmp_path / "w.safetensors")
    monkeypatch.setattr(shipped, "SHIPPED", tmp_path / "w.safetensors")
    assert main(["infer", str(mesh), "--seams", "model", "--on-mesh", "--max-tokens", "61", "-o", str(tmp_path / "b.glb"),
                 "--no-html", "--no-previews"]) == 0
    assert (tmp_path / "b.glb").is_file()
    (tmp_path / "bench").mkdir()
    write_obj_with_uv(tmp_path / "bench" / "cyl.obj", uv_cylinder(12, 3))
    assert main(["eval", str(tmp_path / "bench"), "--out", str(tmp_path / "ev"), "--methods", "model", "--on-mesh",
                 "--max-tokens", "61", "--no-html"]) == 0
    assert "model" in (tmp_path / "ev" / "results.csv").read_text()


def test_eval_corpus_bench_smoke(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    out = tmp_path / "evc.json"
    r = subprocess.run([sys.executable, str(repo / "bench" / "eval_corpus.py"), "--smoke", "--json", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    got = json.loads(out.read_text())
    assert got["summary"]["evaluated"] == 2 and set(got["summary"]["targets"]) and "model seams, bound on" in r.stdout
    for m in got["meshes"]:
        assert m["artist_off"]["f1"] == 1.0  # the artist's seams, unbounded, are the artist's seams
        # infer's default decoding: 4 seam sets, each row keeping the cheapest atlas of its own config
        for key in ("model_off", "model_on"):
            assert len(m[key]["costs"]) == 4 and m[key]["costs"][m[key]["chosen"]] == min(m[key]["costs"])
