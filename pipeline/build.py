"""The build: spec -> manifest -> shards of samples and rejects, resumable.

    seamgpt data build manifests/demo.toml -o data_out                 (local Ray, all CPUs)
    seamgpt data build manifests/demo.toml -o data_out --workers 2
    seamgpt data build manifest.parquet -o out --address auto          (a Ray cluster; OUT on shared storage)
    seamgpt data build manifests/demo.toml -o /tmp/smoke --no-ray      (CPU smoke run, one process + its child)

Layout of OUT:
    spec.json              the spec (its content hash guards reruns into the same OUT)
    manifest.parquet       the manifest this build runs over (sorted by asset_id; the spec's `where` applied)
    manifest.missing.parquet  listed files the sources did not have, with their cause (pipeline.manifest.schema)
    demo_assets/           generated meshes, for sources of kind "demo"
    shards/shard-NNNNN.parquet     accepted assets (pipeline.shards.SAMPLE_SCHEMA)
    rejects/rejects-NNNNN.parquet  refused assets (REJECT_SCHEMA): asset_id, stage, reason, detail
    _done/shard-NNNNN.json         completion marker: counts, sizes and sha256 of both files, stage timings, peak child memory
    summary.json           totals of the last run

Shard k holds manifest rows [k * shard_rows, (k + 1) * shard_rows) of the asset_id order, so
names and contents depend only on the manifest and the spec. Files are written under a
temporary name and renamed, the marker last: a build killed at any moment and rerun redoes
exactly the shards without a marker and ends with the same files as a clean build.

Executors: in-process (--no-ray), or one Ray task per shard on a Ray instance of the build's own
(address="local", even beside a running cluster) or on a cluster joined on purpose (--address /
RAY_ADDRESS). Ray schedules the tasks and reruns one whose worker process or node died
(`max_retries`); per-asset crashes and hangs never reach Ray: pipeline/isolate.py turns them into
reject rows.

This module is the main path, `run_build`; its parts: pipeline/plan.py (spec, manifest, shard
plan, done markers), pipeline/executor.py (one shard's work, Ray tasks and retries),
pipeline/summary.py (totals and the printed summary).
"""

from __future__ import annotations

import json
import sys
import time
from collections import Counter
from pathlib import Path

from seamgpt.pipeline.executor import make_executor
from seamgpt.pipeline.plan import BuildError, build_lock, check_out, plan_shards, prepare_manifest, read_spec_arg, remove_stale_temps, shard_done
from seamgpt.pipeline.spec import BuildSpec
from seamgpt.pipeline.summary import format_summary, summarize
from seamgpt.seam_extract.files import write_text_atomic

# the public names of a build, importable from here as before
__all__ = ["BuildError", "format_summary", "plan_shards", "read_spec_arg", "run_build", "shard_done", "summarize"]


def _progress(total: int, done: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=done, unit="asset", disable=not enabled, dynamic_ncols=True, file=sys.stderr, smoothing=0.1)


def run_build(
    spec: BuildSpec,
    out: str | Path,
    *,
    workers: int | None = None,
    use_ray: bool = True,
    address: str | None = None,
    progress: bool = True,
    log=print,
) -> dict:
    """Build every shard of `spec` into `out` that has no completion marker; returns the summary.
    One build at a time per OUT (`build_lock`)."""
    out = Path(out).resolve()
    with build_lock(out):
        return _run_build(spec, out, workers=workers, use_ray=use_ray, address=address, progress=progress, log=log)


def _run_build(spec: BuildSpec, out: Path, *, workers, use_ray, address, progress, log) -> dict:
    t_start = time.perf_counter()
    check_out(spec, out)
    remove_stale_temps(out)
    manifest = prepare_manifest(spec, out, log=log)
    tasks = plan_shards(manifest, spec.build.shard_rows)
    todo = [t for t in tasks if not shard_done(out, t.name)]
    done_rows = manifest.num_rows - sum(t.length for t in todo)
    reasons: Counter = Counter()
    failures: list[str] = []
    results = []
    live = Counter()  # per-asset progress of the in-process executor
    bar = None  # the progress bar, started once the build's line is printed

    def on_asset(kind, reason):
        live["assets"] += 1
        live["rejects"] += kind == "reject"
        bar.update(1)
        bar.set_postfix(rejects=sum(reasons.values()) + live["rejects"], refresh=False)

    def account(summary):
        results.append(summary)
        reasons.update(summary["reasons"])
        if live:  # already counted asset by asset
            live["rejects"] -= summary["rejects"]
        else:
            bar.update(summary["rows"])
        bar.set_postfix(rejects=sum(reasons.values()) + live["rejects"], refresh=False)

    executor = make_executor(spec, out, len(todo), workers=workers, use_ray=use_ray, address=address,
                             on_asset=on_asset, log=log) if todo else None
    n_workers = executor.workers if executor else 1
    on_ray = bool(executor and executor.ray)
    log(f"build {spec.name}: {manifest.num_rows} assets in {len(tasks)} shards, {len(tasks) - len(todo)} already done, {n_workers} worker(s){' (Ray)' if on_ray else ''}")
    bar = _progress(manifest.num_rows, done_rows, progress)
    t_run = time.perf_counter()
    if executor is not None:
        try:
            for t, res in executor.run(todo, manifest):
                if isinstance(res, dict):
                    account(res)
                else:  # Ray's retries are spent: left without a marker, the next run redoes it
                    failures.append(f"{t.name}: {type(res).__name__}: {str(res).splitlines()[0] if str(res) else ''}")
                    bar.update(t.length)
        finally:
            executor.close()
    bar.close()
    wall_run = time.perf_counter() - t_run
    summary = summarize(out, len(tasks), manifest.num_rows)
    summary.update(
        this_run={
            "shards_built": len(results),
            "assets": sum(r["rows"] for r in results),
            "wall_s": round(wall_run, 3),
            "assets_per_s": round(sum(r["rows"] for r in results) / wall_run, 3) if results and wall_run > 0 else 0.0,
            "workers": n_workers,
            "ray": on_ray,
            "failed_shards": failures,
            "cpu_s": round(sum(r.get("child_cpu_s", 0.0) + r.get("worker_cpu_s", 0.0) for r in results), 3),
            "total_wall_s": round(time.perf_counter() - t_start, 3),
        }
    )
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=1, sort_keys=True))
    return summary
