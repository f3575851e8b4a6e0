"""The lesser items of issue 23 and the small ones of issue 26: a lock on the build folder,
full disks, distinct eval viewers, hand-made manifests with relative paths, 3D-FUTURE models
without metadata, the face limit as a spec key with its own reason, and what a rerun prints."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from seamgpt.pipeline.demo import write_obj
from seamgpt.seam_extract.procedural import uv_cube
from seamgpt.cli import main

REPO = Path(__file__).resolve().parents[1]


def _spec(tmp_path: Path, assets: Path, extra: str = "") -> Path:
    spec = tmp_path / "spec.toml"
    spec.write_text(f"name = 't'\n[[sources]]\nkind = 'folder'\nroot = '{assets}'\n[build]\nshard_rows = 8\nrow_group_rows = 8\n{extra}")
    return spec


def _assets(folder: Path, n: int = 3) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        m = uv_cube(2 + i)
        write_obj(folder / f"c{i}.obj", m.vertices, m.faces, m.corner_uv)
    return folder


def test_a_second_build_into_the_same_folder_is_refused(tmp_path, capsys):
    """Before: the second died on the first one's shared temporary files (or removed them)."""
    from seamgpt.pipeline.plan import build_lock

    spec = _spec(tmp_path, _assets(tmp_path / "a"))
    out = tmp_path / "out"
    with build_lock(out):
        assert main(["data", "build", str(spec), "-o", str(out), "--no-ray", "--quiet"]) == 2
        err = capsys.readouterr().err
        assert f"{out}: another `seamgpt data build` (pid {os.getpid()}" in err and err.count("\n") == 1
        assert not (out / "manifest.parquet").exists()
    assert main(["data", "build", str(spec), "-o", str(out), "--no-ray", "--quiet"]) == 0
    first = capsys.readouterr().out
    assert "CPU this run:" in first
    # a rerun builds nothing, and says so of its own CPU time (before: the first run's, under "this run: 0")
    assert main(["data", "build", str(spec), "-o", str(out), "--no-ray", "--quiet"]) == 0
    again = capsys.readouterr().out
    assert "this run: 0 shard(s)" in again and "CPU this run: 0 s in workers and children; the whole build:" in again


def test_a_face_count_over_the_spec_key_has_its_own_reason(tmp_path):
    from seamgpt.pipeline.build import run_build
    from seamgpt.pipeline.spec import load_spec

    spec = _spec(tmp_path, _assets(tmp_path / "a", 1), "max_file_faces = 10\n")
    out = tmp_path / "out"
    run_build(load_spec(spec), out, use_ray=False, progress=False, log=lambda *a: None)
    rej = pq.read_table(out / "rejects" / "rejects-00000.parquet").to_pylist()
    assert [(r["stage"], r["reason"]) for r in rej] == [("load", "face_limit")]
    assert "over the limit of 10 faces" in rej[0]["detail"] and "build.max_file_faces" in rej[0]["detail"]
    from seamgpt.pipeline.spec import BuildSpec, SourceSpec

    default = BuildSpec(name="t", sources=(SourceSpec(kind="demo", n_assets=1),))
    assert "max_file_faces" not in default.to_dict()["build"]  # specs written before the key keep their hash
    assert default.build.max_file_faces == 5_000_000


def test_a_relative_path_in_a_hand_made_manifest_is_the_manifests_folder(tmp_path, monkeypatch, capsys):
    """Before: resolved against the isolated child's working folder (a load_error)."""
    import hashlib

    folder = _assets(tmp_path / "by_hand", 2)
    rows = [{"asset_id": hashlib.sha256((folder / n).read_bytes()).hexdigest(), "path": n} for n in ("c0.obj", "c1.obj")]
    m = folder / "m.parquet"
    pq.write_table(pa.Table.from_pylist(rows), m)
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    assert main(["data", "build", str(m), "-o", str(out), "--no-ray", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "manifest: 2 assets read from" in text and "0 assets from 0 files found" not in text
    shards = pq.read_table(out / "shards" / "shard-00000.parquet", columns=["path"]).column("path").to_pylist()
    assert sorted(shards) == [str(folder / "c0.obj"), str(folder / "c1.obj")]


def test_3d_future_model_without_metadata_is_kept_and_counted(tmp_path, capsys):
    root = tmp_path / "future"
    for mid, n in (("m1", 2), ("m2", 3)):  # two shapes: not duplicates by file nor by geometry
        m = uv_cube(n)
        (root / mid).mkdir(parents=True)
        write_obj(root / mid / "raw_model.obj", m.vertices, m.faces, m.corner_uv)
    (root / "model_info.json").write_text(json.dumps([{"model_id": "m1", "super-category": "Chair"}]))
    out = tmp_path / "f.parquet"
    assert main(["data", "manifest", "3d-future", str(root), "-o", str(out)]) == 0
    line = capsys.readouterr().out
    assert "2 assets from 2 files found" in line and "1 kept without metadata (no_metadata)" in line
    assert pq.read_table(tmp_path / "f.missing.parquet").num_rows == 0


def test_eval_viewers_of_names_with_one_slug_are_distinct(tmp_path, capsys):
    """Before: 'a b.obj' and 'a_b.obj' shared one viewer file; the report linked the wrong mesh."""
    bench = tmp_path / "bench"
    bench.mkdir()
    for name, n in (("a b.obj", 2), ("a_b.obj", 3)):
        m = uv_cube(n)
        write_obj(bench / name, m.vertices, m.faces, m.corner_uv)
    out = tmp_path / "ev"
    assert main(["eval", str(bench), "--out", str(out), "--methods", "disk-only"]) == 0
    viewers = sorted(p.name for p in (out / "viewers").iterdir())
    assert len(viewers) == 2 and "a_b.obj.html" in viewers
    page = (out / "report.html").read_text()
    assert all(f"viewers/{v}" in page for v in viewers)
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]
    capsys.readouterr()


def _fsize_limited(code: str, limit: int) -> subprocess.CompletedProcess:
    """Run `code` where no file may grow past `limit` bytes: a full disk, for that process."""
    def pre():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return subprocess.run([sys.executable, "-c", code], preexec_fn=pre, capture_output=True, text=True, cwd=REPO,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=300)


def test_a_full_disk_during_data_index_is_one_line_and_leaves_no_temporary_files(tmp_path):
    """Before: a raw DuckDB traceback and .index.duckdb.tmp-PID(.wal) files nothing removed."""
    from seamgpt.pipeline.build import run_build
    from seamgpt.pipeline.index import build_index
    from seamgpt.pipeline.spec import load_spec

    out = tmp_path / "out"
    run_build(load_spec(_spec(tmp_path, _assets(tmp_path / "a"))), out, use_ray=False, progress=False, log=lambda *a: None)
    # what a writer killed with SIGKILL leaves: found and removed by the next one
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True).stdout.strip()
    for name in (f".index.duckdb.tmp-{dead}", f".index.duckdb.tmp-{dead}.wal"):
        (out / name).write_bytes(b"x" * 100)
    r = _fsize_limited(f"from seamgpt.cli import main; raise SystemExit(main(['data', 'index', {str(out)!r}]))", 200_000)
    assert r.returncode == 2, r.stderr
    assert "cannot write the index" in r.stderr and "no index written" in r.stderr and r.stderr.count("\n") == 1
    assert "Traceback" not in r.stderr
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".index")) == []
    build_index(out, log=lambda *a: None)
    assert (out / "index.duckdb").is_file()
    r = _fsize_limited(f"from seamgpt.cli import main; raise SystemExit(main(['data', 'index', {str(out)!r}]))", 200_000)
    assert r.returncode == 2 and "the previous index is kept" in r.stderr
    assert (out / "index.duckdb").is_file() and not [p for p in out.iterdir() if p.name.startswith(".index")]


def test_a_full_disk_during_a_checkpoint_save_is_one_line_and_latest_stays(tmp_path):
    """Before: a raw safetensors traceback."""
    import torch

    from seamgpt.train.checkpoint import save_checkpoint
    from seamgpt.train.config import named_run_config
    from seamgpt.train.model import SeamGPT

    cfg = named_run_config("tiny")
    run = tmp_path / "run"
    save_checkpoint(run, step=1, config=cfg.to_dict(), model=SeamGPT(cfg.model))
    stale = run / "checkpoints" / ".step_00000007.tmp-999999999"  # a save killed with SIGKILL
    stale.mkdir()
    (stale / "model.safetensors").write_bytes(b"x")
    code = ("import torch\nfrom seamgpt.train.checkpoint import CheckpointError, save_checkpoint\n"
            "from seamgpt.train.config import named_run_config\nfrom seamgpt.train.model import SeamGPT\n"
            "cfg = named_run_config('tiny')\n"
            "try:\n"
            f"    save_checkpoint({str(run)!r}, step=2, config=cfg.to_dict(), model=SeamGPT(cfg.model),\n"
            "                    optimizer=torch.optim.Adam(SeamGPT(cfg.model).parameters()))\n"
            "except CheckpointError as e:\n    print('refused:', e)\n")
    r = _fsize_limited(code, 1_000_000)
    assert r.stdout.startswith("refused: ") and "cannot write the checkpoint" in r.stdout, r.stdout + r.stderr
    assert "latest still names step_00000001" in r.stdout
    assert json.loads((run / "checkpoints" / "latest").read_text())["step"] == 1
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["latest", "step_00000001"]
    del torch
