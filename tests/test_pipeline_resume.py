"""Kill-and-resume: a build SIGKILLed at several moments and rerun ends with shards identical
to a clean build's, without redoing the shards that had finished."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from seamgpt.pipeline.build import run_build
from seamgpt.pipeline.demo import make_demo_assets
from seamgpt.pipeline.spec import load_spec

REPO = Path(__file__).resolve().parents[1]


def _files(out: Path) -> dict[str, bytes]:
    return {f"{sub}/{p.name}": p.read_bytes() for sub in ("shards", "rejects") for p in sorted((out / sub).glob("*.parquet"))}


def _markers(out: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in (out / "_done").glob("shard-*.json")} if (out / "_done").is_dir() else {}


def _start(spec: Path, out: Path, executor: list[str]) -> subprocess.Popen:
    # its own session, so the kill takes the isolated child along, as a machine failure would
    return subprocess.Popen(
        [sys.executable, "-m", "seamgpt", "data", "build", str(spec), "-o", str(out), "--quiet", *executor],
        cwd=REPO, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )


def _kill_when(proc: subprocess.Popen, out: Path, n_markers: int | None, delay: float, timeout: float = 120) -> None:
    t0 = time.monotonic()
    while proc.poll() is None and time.monotonic() - t0 < timeout:
        if n_markers is None and time.monotonic() - t0 >= delay:
            break
        if n_markers is not None and len(_markers(out)) >= n_markers:
            time.sleep(delay)  # land somewhere inside the next shard
            break
        time.sleep(0.02)
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


@pytest.mark.parametrize(
    "executor",
    [pytest.param(["--no-ray"], id="in-process"), pytest.param(["--workers", "2"], id="ray", marks=pytest.mark.slow)],
)
def test_sigkill_at_any_moment_then_rerun_equals_clean_build(tmp_path, executor):
    assets = tmp_path / "assets"
    make_demo_assets(assets, 48, seed=11)
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text(
        f"name = 'resume'\n[[sources]]\nkind = 'folder'\nroot = '{assets}'\n"
        "[remesh]\nmax_faces = 3000\ntarget_faces = 2000\n[build]\nshard_rows = 4\nrow_group_rows = 4\n"
    )
    spec = load_spec(spec_file)
    clean = tmp_path / "clean"
    run_build(spec, clean, use_ray=False, progress=False, log=lambda *a: None)
    n_shards = len(list((clean / "_done").glob("*.json")))
    assert n_shards == 12

    out = tmp_path / "killed"
    # 1: during start-up (manifest, first shard); 2, 3: between and inside later shards
    for n_markers, delay in ((None, 1.0), (2, 0.05), (5, 0.3)):
        _kill_when(_start(spec_file, out, executor), out, n_markers, delay)
    time.sleep(1.0 if "--no-ray" in executor else 5.0)  # Ray workers of a killed driver wind down
    done_before = _markers(out)
    assert 0 < len(done_before) < n_shards, "the kills must land mid-build"
    run_build(spec, out, use_ray=False, progress=False, log=lambda *a: None)

    assert _files(out) == _files(clean)
    after = _markers(out)
    assert len(after) == n_shards
    # finished shards were not redone
    assert all(after[name] == mtime for name, mtime in done_before.items())
    # no temporary files survive, and every manifest row is accounted for
    assert not [p for p in out.rglob(".*tmp*")]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["accounted"] and summary["this_run"]["shards_built"] == n_shards - len(done_before)
