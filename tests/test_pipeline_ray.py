"""The Ray executor: one local Ray for the module; its shards equal the in-process build's,
and a build over ../shared/meshes accounts for every file."""

from __future__ import annotations

import json

import pyarrow.parquet as pq
import pytest

from seamgpt.pipeline.build import run_build
from seamgpt.pipeline.demo import make_demo_assets
from seamgpt.pipeline.spec import load_spec


@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray")
    # address="local": a Ray of its own, even while another cluster runs on the machine
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


def _spec(tmp, root, **kw):
    build = {"shard_rows": 10, "row_group_rows": 10, **kw}
    text = f"name = 'raytest'\n[[sources]]\nkind = 'folder'\nroot = '{root}'\n[build]\n" + "".join(f"{k} = {v!r}\n" for k, v in build.items())
    p = tmp / "spec.toml"
    p.write_text(text)
    return load_spec(p)


def _contents(out):
    return {sub: {p.name: pq.read_table(p) for p in sorted((out / sub).glob("*.parquet"))} for sub in ("shards", "rejects")}


def test_ray_build_equals_in_process_build(ray_local, tmp_path):
    root = tmp_path / "assets"
    make_demo_assets(root, 40, seed=7)
    spec = _spec(tmp_path, root)
    a = run_build(spec, tmp_path / "ray", workers=2, use_ray=True, progress=False, log=lambda *x: None)
    b = run_build(spec, tmp_path / "local", use_ray=False, progress=False, log=lambda *x: None)
    assert a["this_run"]["ray"] and not b["this_run"]["ray"]
    assert a["accounted"] and b["accounted"]
    ca, cb = _contents(tmp_path / "ray"), _contents(tmp_path / "local")
    assert ca.keys() == cb.keys()
    for sub in ca:
        assert ca[sub].keys() == cb[sub].keys()
        for name in ca[sub]:
            assert ca[sub][name].equals(cb[sub][name]), (sub, name)
    # two workers each ran its own isolated child
    pids = {json.loads(p.read_text())["pid"] for p in (tmp_path / "ray" / "_done").glob("*.json")}
    assert len(pids) == 2


@pytest.mark.shared
def test_build_over_shared_meshes_accounts_for_every_file(ray_local, shared_meshes, tmp_path):
    from conftest import inventory_rows

    spec = _spec(tmp_path, shared_meshes, shard_rows=16, row_group_rows=16)
    out = tmp_path / "shared"
    s = run_build(spec, out, workers=2, use_ray=True, progress=False, log=lambda *x: None)
    files = {r["path"] for r in inventory_rows()}
    manifest = pq.read_table(out / "manifest.parquet").to_pylist()
    covered = {r["source_uid"] for r in manifest} | {d.split(":", 1)[1] for r in manifest for d in r["duplicates"]}
    assert covered == files
    samples = pq.read_table(out / "shards").column("asset_id").to_pylist()
    rejects = pq.read_table(out / "rejects")
    ids = samples + rejects.column("asset_id").to_pylist()
    assert sorted(ids) == sorted(r["asset_id"] for r in manifest)
    assert s["accounted"] and not s["this_run"]["failed_shards"]
    assert samples, "some shared meshes must be accepted"
    # every reject names its stage and reason
    assert all(r["stage"] and r["reason"] for r in rejects.to_pylist())


def test_a_worker_killed_mid_build_is_replaced_and_its_shard_redone(ray_local, tmp_path):
    import os
    import signal
    import threading
    import time

    root = tmp_path / "assets"
    make_demo_assets(root, 40, seed=9)
    spec = _spec(tmp_path, root, shard_rows=4, row_group_rows=4)
    out = tmp_path / "ray"
    killed = []

    def kill_one_worker():
        t0 = time.monotonic()
        while time.monotonic() - t0 < 120:
            done = list((out / "_done").glob("*.json")) if (out / "_done").is_dir() else []
            if len(done) >= 2:
                # one of this build's own workers (its pid is in the marker), now on its next shard
                pid = json.loads(sorted(done)[0].read_text())["pid"]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                return
            time.sleep(0.05)

    th = threading.Thread(target=kill_one_worker)
    th.start()
    s = run_build(spec, out, workers=2, use_ray=True, progress=False, log=lambda *x: None)
    th.join()
    assert killed, "no worker was busy to kill"
    assert s["accounted"] and not s["this_run"]["failed_shards"]
    ref = run_build(spec, tmp_path / "local", use_ray=False, progress=False, log=lambda *x: None)
    assert ref["samples"] == s["samples"]
    ca, cb = _contents(out), _contents(tmp_path / "local")
    for sub in ca:
        assert ca[sub].keys() == cb[sub].keys()
        for name in ca[sub]:
            assert ca[sub][name].equals(cb[sub][name]), (sub, name)
