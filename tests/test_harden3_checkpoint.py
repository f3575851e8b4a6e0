"""Crafted checkpoints (issue 23 item 3): the header's config is estimated and refused past
--memory-mb before any model is built, its tensor shapes are checked against the config before
any tensor is read, tensors are read one at a time, the host-side cap stays on CUDA, and
`eval --ckpt` builds its model once, under the same limits."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from seamgpt.train.checkpoint import FORMAT, VERSION, CheckpointError, load_model, save_checkpoint
from seamgpt.train.config import named_run_config
from seamgpt.train.model import SeamGPT

REPO = Path(__file__).resolve().parents[1]


def _crafted(path: Path, *, encoder: dict | None = None, decoder: dict | None = None, tensors=None) -> Path:
    cfg = named_run_config("tiny").to_dict()
    cfg["model"]["encoder"].update(encoder or {})
    cfg["model"]["decoder"].update(decoder or {})
    save_file(tensors if tensors is not None else {"x": torch.zeros(1)}, str(path),
              metadata={"format": FORMAT, "version": str(VERSION), "step": "1", "config": json.dumps(cfg)})
    return path


def _probe_load(path: Path, memory_mb: int) -> tuple[str, float, int]:
    code = ("import resource, sys, time\nfrom seamgpt.train.checkpoint import CheckpointError, load_model\nt = time.time()\n"
            "try:\n    load_model(sys.argv[1], memory_mb=int(sys.argv[2])); print('loaded')\n"
            "except CheckpointError as e:\n    print('refused:', e)\n"
            "print(time.time() - t, int(next(l for l in open('/proc/self/status') if l.startswith('VmHWM')).split()[1]) // 1024)\n")
    r = subprocess.run([sys.executable, "-c", code, str(path), str(memory_mb)], capture_output=True, text=True, cwd=REPO,
                       env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=300)
    msg, tail = r.stdout.strip().rsplit("\n", 1)
    seconds, peak = tail.split()
    return msg, float(seconds), int(peak)


@pytest.mark.parametrize("what,encoder,decoder", [
    ("width 16384", {}, {"width": 16384}),
    ("10^9 points", {"n_vertex_points": 500_000_000, "n_edge_points": 500_000_000}, {}),
])
def test_a_header_config_over_the_cap_is_refused_before_building(tmp_path, what, encoder, decoder):
    """Before: the model was built first (6.7 GB and 18 s for width 16384, then a raw
    RuntimeError; 10^9 points caught only after 8 GB and 20 s)."""
    path = _crafted(tmp_path / "model.safetensors", encoder=encoder, decoder=decoder)
    msg, seconds, peak = _probe_load(path, 8192)
    assert msg.startswith(f"refused: {path}: its config") and "over the 8192 MB cap (--memory-mb); refused before building it" in msg
    assert seconds < 60 and peak < 900, (seconds, peak)


def test_absurd_layer_counts_are_refused_without_a_meta_model(tmp_path):
    path = _crafted(tmp_path / "m.safetensors", decoder={"mid": 10_000_000})
    t = time.monotonic()
    with pytest.raises(CheckpointError, match="attention blocks"):
        load_model(path, memory_mb=8192)
    assert time.monotonic() - t < 30


def test_header_shapes_are_compared_with_the_config_before_any_tensor_is_read(tmp_path, monkeypatch):
    import safetensors

    model = SeamGPT(named_run_config("tiny").model)
    state = {k: v.clone() for k, v in model.state_dict().items()}
    k0 = next(iter(state))
    bad = dict(state)
    bad[k0] = torch.zeros(3, 5)
    path = _crafted(tmp_path / "shape.safetensors", tensors=bad)
    reads = []
    real = safetensors.safe_open

    class Spy:
        def __init__(self, *a, **k):
            self.fh = real(*a, **k)

        def __enter__(self):
            self.inner = self.fh.__enter__()
            return self

        def __exit__(self, *exc):
            return self.fh.__exit__(*exc)

        def get_tensor(self, name):
            reads.append(name)
            return self.inner.get_tensor(name)

        def __getattr__(self, name):
            return getattr(self.inner, name)

    monkeypatch.setattr(safetensors, "safe_open", Spy)
    with pytest.raises(CheckpointError, match=rf"does not match its own config \(shape of {k0}: checkpoint \(3, 5\)"):
        load_model(path, memory_mb=8192)
    missing = dict(state)
    missing.pop(k0)
    with pytest.raises(CheckpointError, match=r"missing \["):
        load_model(_crafted(tmp_path / "missing.safetensors", tensors=missing), memory_mb=8192)
    assert reads == []


def test_a_real_checkpoint_loads_tensor_by_tensor_to_the_same_weights(tmp_path):
    cfg = named_run_config("tiny")
    torch.manual_seed(3)
    model = SeamGPT(cfg.model)
    save_checkpoint(tmp_path / "run", step=5, config=cfg.to_dict(), model=model)
    got, got_cfg = load_model(tmp_path / "run", memory_mb=8192)
    assert got_cfg.to_dict() == cfg.to_dict()
    for (k, a), (k2, b) in zip(model.state_dict().items(), got.state_dict().items()):
        assert k == k2 and torch.equal(a, b)
    assert not got.training


def _cube(tmp_path: Path) -> Path:
    from seamgpt.pipeline.demo import write_obj
    from seamgpt.seam_extract.procedural import uv_cube

    m = uv_cube(2)
    p = tmp_path / "cube.obj"
    write_obj(p, m.vertices, m.faces, m.corner_uv)
    return p


def test_infer_refuses_a_crafted_checkpoint_in_one_line(tmp_path, capsys):
    from seamgpt.cli import main

    ck = _crafted(tmp_path / "model.safetensors", decoder={"width": 16384})
    t = time.monotonic()
    assert main(["infer", str(_cube(tmp_path)), "--ckpt", str(ck), "-o", str(tmp_path / "o.glb"), "--no-previews",
                 "--device", "cpu"]) == 2
    err = capsys.readouterr().err
    assert "refused before building it" in err and err.count("\n") == 1 and "Traceback" not in err
    assert time.monotonic() - t < 60 and not (tmp_path / "o.glb").exists()


def test_the_host_side_cap_stays_on_cuda(tmp_path, monkeypatch):
    """Before: `--device cuda` dropped the memory cap altogether."""
    import seamgpt.infer.cli
    import seamgpt.seam_extract.limits

    seen = []
    real = seamgpt.seam_extract.limits.resource_limits

    def spy(what, timeout_s, memory_mb, **kw):
        seen.append((memory_mb, kw.get("memory_mode", "as")))
        return real(what, timeout_s, 0)

    monkeypatch.setattr(seamgpt.seam_extract.limits, "resource_limits", spy)
    monkeypatch.setattr(seamgpt.infer.cli, "_model_on_gpu", lambda device: True)
    monkeypatch.setattr(seamgpt.infer.cli, "_infer_body", lambda args: 0)
    import seamgpt.train.generate

    monkeypatch.setattr(seamgpt.train.generate, "preload_model", lambda *a, **k: None)
    from seamgpt.cli import main

    assert main(["infer", str(_cube(tmp_path)), "--ckpt", "some.ckpt", "--device", "cuda", "-o", str(tmp_path / "o.glb")]) == 0
    assert seen == [(8192, "rss")]


def test_eval_builds_the_model_once_under_the_cap(tmp_path, capsys, monkeypatch):
    """Before: no limits, and a model that failed to build was rebuilt for every mesh (9.9 GB, 110 s)."""
    import seamgpt.train.checkpoint
    import seamgpt.train.generate
    from seamgpt.cli import main

    bench = tmp_path / "bench"
    bench.mkdir()
    for name in ("a.obj", "b.obj"):
        _cube(tmp_path).rename(bench / name)
    ck = _crafted(tmp_path / "model.safetensors", decoder={"width": 16384})
    t = time.monotonic()
    assert main(["eval", str(bench), "--out", str(tmp_path / "ev"), "--methods", "disk-only", "--ckpt", str(ck),
                 "--no-html", "--device", "cpu"]) == 2
    err = capsys.readouterr().err
    assert "refused before building it" in err and "Traceback" not in err and time.monotonic() - t < 60
    # a healthy checkpoint: built once for both meshes
    cfg = named_run_config("tiny")
    save_checkpoint(tmp_path / "run", step=1, config=cfg.to_dict(), model=SeamGPT(cfg.model))
    calls = []
    real = seamgpt.train.checkpoint.load_model
    monkeypatch.setattr(seamgpt.train.checkpoint, "load_model", lambda *a, **k: calls.append(k) or real(*a, **k))
    seamgpt.train.generate._MODELS.clear()
    assert main(["eval", str(bench), "--out", str(tmp_path / "ev2"), "--methods", "disk-only", "--ckpt", str(tmp_path / "run"),
                 "--no-html", "--device", "cpu", "--max-tokens", "40"]) == 0
    assert len(calls) == 1 and calls[0]["memory_mb"] == 8192
    rows = (tmp_path / "ev2" / "results.csv").read_text().splitlines()
    assert sum(",model," in r for r in rows) + sum(",model" in r for r in (tmp_path / "ev2" / "errors.csv").read_text().splitlines()) == 2
    capsys.readouterr()


def test_eval_stops_a_method_at_its_time_limit_and_goes_on(tmp_path, capsys, monkeypatch):
    import seamgpt.infer.evaluate
    from seamgpt.cli import main

    bench = tmp_path / "bench"
    bench.mkdir()
    for name in ("a.obj", "b.obj"):
        _cube(tmp_path).rename(bench / name)
    real = seamgpt.infer.evaluate.run_ours

    def slow(mesh, cut, cfg, *a):
        if Path(mesh.source).name == "a.obj":
            time.sleep(120)
        return real(mesh, cut, cfg, *a)

    monkeypatch.setattr(seamgpt.infer.evaluate, "run_ours", slow)
    t = time.monotonic()
    assert main(["eval", str(bench), "--out", str(tmp_path / "ev"), "--methods", "disk-only", "--no-html", "--timeout", "1"]) == 0
    assert time.monotonic() - t < 60
    errors = (tmp_path / "ev" / "errors.csv").read_text()
    assert "a.obj: disk-only: over the 1 s time limit (--timeout)" in errors
    assert "b.obj,disk-only" in (tmp_path / "ev" / "results.csv").read_text()
    capsys.readouterr()
