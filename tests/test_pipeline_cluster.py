"""A real multi-node Ray cluster on this machine (`ray.cluster_utils.Cluster`):

    python -m pytest tests/test_pipeline_cluster.py -q            # local mode beside a running cluster
    python -m pytest tests/test_pipeline_cluster.py -q -m slow    # two nodes, one killed mid-build

A plain local build must start a Ray of its own even while a cluster runs on the machine (a bare
`ray.init()` would attach to it); `--address` joins the cluster on purpose, says so, and writes
shards byte-identical to the in-process build, also when a worker node dies mid-build.
"""

from __future__ import annotations

import os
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


def _spec_file(tmp: Path, n_assets: int, shard_rows: int, seed: int) -> Path:
    assets = tmp / "assets"
    make_demo_assets(assets, n_assets, seed=seed)
    spec = tmp / "spec.toml"
    spec.write_text(
        f"name = 'cluster'\n[[sources]]\nkind = 'folder'\nroot = '{assets}'\n"
        f"[remesh]\nmax_faces = 3000\ntarget_faces = 2000\n[build]\nshard_rows = {shard_rows}\nrow_group_rows = {shard_rows}\n"
    )
    return spec


def _env() -> dict:
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["OMP_NUM_THREADS"] = "1"
    return env


def _build_cmd(spec: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "seamgpt", "data", "build", str(spec), "-o", str(out), "--quiet", *extra]


@pytest.fixture
def cluster(monkeypatch):
    """A head node of one CPU; nodes started by the test inherit this environment (the repo on
    PYTHONPATH), as every node of a real cluster has the same install."""
    pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    for k, v in _env().items():
        monkeypatch.setenv(k, v)
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    try:
        yield c
    finally:
        c.shutdown()


def test_local_build_starts_its_own_ray_beside_a_running_cluster_and_address_joins_it(cluster, tmp_path):
    spec = _spec_file(tmp_path, 8, 4, seed=3)
    ref = tmp_path / "ref"
    run_build(load_spec(spec), ref, use_ray=False, progress=False, log=lambda *a: None)

    # no --address, no RAY_ADDRESS: its own instance, not the cluster (which has 1 CPU; this asks 2)
    local = subprocess.run(_build_cmd(spec, tmp_path / "local", "--workers", "2"), cwd=REPO, env=_env(), capture_output=True, text=True, timeout=300)
    assert local.returncode == 0, local.stdout + local.stderr
    assert "started a local Ray instance of 2 CPU(s)" in local.stdout
    assert "joined" not in local.stdout

    # --address: joins the running cluster on purpose and says so
    joined = subprocess.run(_build_cmd(spec, tmp_path / "joined", "--address", cluster.address, "--workers", "3"), cwd=REPO, env=_env(), capture_output=True, text=True, timeout=300)
    assert joined.returncode == 0, joined.stdout + joined.stderr
    assert f"joined the Ray cluster at {cluster.address} (from --address): 1 node(s), 1 CPU(s)" in joined.stdout
    # two shards to build: three workers asked for, two run, and the build says why
    assert "--workers 3 reduced to 2: only 2 shard(s) left" in joined.stdout
    assert _files(tmp_path / "local") == _files(ref)
    assert _files(tmp_path / "joined") == _files(ref)


def _descendants(pid: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def _busy_worker_of(node) -> int | None:
    """pid of a worker process of `node` running a shard task now (Ray titles it ray::<task>)."""
    raylet = node.all_processes["raylet"][0].process
    for pid in _descendants(raylet.pid):
        try:
            if Path(f"/proc/{pid}/cmdline").read_bytes().startswith(b"ray::build_shard_task"):
                return pid
        except OSError:
            continue
    return None


@pytest.mark.slow
def test_two_node_cluster_build_survives_losing_its_worker_node(cluster, tmp_path):
    spec = _spec_file(tmp_path, 36, 3, seed=21)
    ref = tmp_path / "ref"
    run_build(load_spec(spec), ref, use_ray=False, progress=False, log=lambda *a: None)
    n_shards = len(list((ref / "_done").glob("*.json")))
    assert n_shards == 12

    # the clean two-node build
    worker = cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    two = subprocess.run(_build_cmd(spec, tmp_path / "two", "--address", cluster.address), cwd=REPO, env=_env(), capture_output=True, text=True, timeout=600)
    assert two.returncode == 0, two.stdout + two.stderr
    assert "2 node(s), 2 CPU(s)" in two.stdout
    assert _files(tmp_path / "two") == _files(ref)

    # again, and the worker node dies (raylet and workers SIGKILLed) while it builds a shard
    out = tmp_path / "killed"
    proc = subprocess.Popen(_build_cmd(spec, out, "--address", cluster.address), cwd=REPO, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    killed_at = None
    t0 = time.monotonic()
    while proc.poll() is None and time.monotonic() - t0 < 300:
        done = len(list((out / "_done").glob("*.json"))) if (out / "_done").is_dir() else 0
        if done >= 2 and _busy_worker_of(worker) is not None:
            cluster.remove_node(worker, allow_graceful=False)
            killed_at = done
            break
        time.sleep(0.05)
    text, _ = proc.communicate(timeout=600)
    assert killed_at is not None and killed_at < n_shards, f"the node was not killed mid-build\n{text}"
    assert proc.returncode == 0, text
    assert len(list((out / "_done").glob("*.json"))) == n_shards
    assert _files(out) == _files(ref)


def test_fewer_workers_than_asked_is_said(tmp_path):
    """--workers above what can run (--no-ray, or fewer shards left than workers) is reduced out loud."""
    spec = load_spec(_spec_file(tmp_path, 3, 8, seed=1))
    said: list[str] = []
    s = run_build(spec, tmp_path / "out", workers=2, use_ray=False, progress=False, log=said.append)
    assert s["accounted"]
    assert any("--workers 2 reduced to 1: --no-ray builds in this process" in m for m in said), said
