"""The build: spec -> manifest -> shards of samples and rejects, resumable.

    seamgpt data build manifests/demo.toml -o data_out                 (local Ray, all CPUs)
    seamgpt data build manifests/demo.toml -o data_out --workers 2
    seamgpt data build manifest.parquet -o out --address auto          (a Ray cluster; OUT on shared storage)
    seamgpt data build manifests/demo.toml -o /tmp/smoke --no-ray      (CPU smoke run, one process + its child)

Layout of OUT:
    spec.json              the spec (its content hash guards reruns into the same OUT)
    manifest.parquet       the manifest this build runs over (sorted by asset_id; the spec's `where` applied)
    manifest.missing.parquet  listed files the sources did not have, with their cause (pipeline.manifest)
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
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa

from pipeline.index import file_sha256
from pipeline.shards import REJECT_SCHEMA, SAMPLE_SCHEMA, write_shard
from pipeline.spec import BuildSpec, default_spec_for_manifest, load_spec
from seam_extract.files import write_text_atomic


# A shard whose Ray worker process or node died is rerun by Ray itself (task `max_retries`)
# this many times in the same run; OSError (shared storage hiccups) is retried as well. Past
# that the shard stays without a marker and the next run redoes it.
SHARD_RETRIES = 3


class BuildError(ValueError):
    """A build that cannot start or finish; the message names the file and the reason."""


def shard_name(k: int) -> str:
    return f"shard-{k:05d}"


def read_spec_arg(spec_path: str | Path) -> BuildSpec:
    """A TOML spec, or a manifest Parquet file (built with the default spec)."""
    p = Path(spec_path)
    if p.suffix.lower() == ".parquet":
        if not p.is_file():
            raise BuildError(f"{p}: no such file")
        return default_spec_for_manifest(p)
    return load_spec(p)


def prepare_manifest(spec: BuildSpec, out: Path, log=print) -> pa.Table:
    """Scan the spec's sources into OUT/manifest.parquet and OUT/manifest.missing.parquet
    (reused when present), the spec's `where` applied (pipeline.manifest.manifest_for_spec)."""
    from pipeline.manifest import manifest_for_spec

    return manifest_for_spec(spec, out, log=log)


# Manifest columns the per-asset work reads (raw metadata stays in the manifest and the index).
ROW_COLUMNS = ("asset_id", "source", "source_uid", "path", "file_type", "license")


@dataclass
class ShardTask:
    shard: int
    name: str
    offset: int  # first manifest row (asset_id order)
    length: int

    def rows(self, manifest: pa.Table) -> list[dict]:
        # materialised per shard: a 1.9M-row manifest never becomes one list of dicts
        return manifest.slice(self.offset, self.length).select(list(ROW_COLUMNS)).to_pylist()


def plan_shards(manifest: pa.Table, shard_rows: int) -> list[ShardTask]:
    n = manifest.num_rows
    return [ShardTask(k, shard_name(k), i, min(shard_rows, n - i)) for k, i in enumerate(range(0, n, shard_rows))]


def shard_done(out: Path, name: str) -> bool:
    marker = out / "_done" / f"{name}.json"
    if not marker.is_file():
        return False
    try:
        m = json.loads(marker.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    for key, sub, prefix in (("shard_bytes", "shards", "shard"), ("reject_bytes", "rejects", "rejects")):
        f = out / sub / f"{name.replace('shard', prefix, 1)}.parquet"
        if not f.is_file() or f.stat().st_size != m.get(key):
            return False
    return True


def _self_peak_rss_kb() -> int:
    import resource

    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


class ShardBuilder:
    """Builds one shard at a time (in a Ray task's worker process, or in-process). Its isolated
    child process starts once and is reused across shards (STYLE.md 9: heavy state in __init__)."""

    def __init__(self, spec_dict: dict, out: str, on_asset=None):
        from pipeline.isolate import IsolatedRunner

        self.on_asset = on_asset  # in-process builds: per-asset progress (kind, reason)
        self.spec = BuildSpec.from_dict(spec_dict)
        self.out = Path(out)
        b = self.spec.build
        self.runner = IsolatedRunner(spec_dict, b.asset_timeout_s, b.asset_memory_mb)
        self.runner._start()  # the child's imports overlap with the other workers' start-up

    def __call__(self, task: dict) -> dict:
        t0 = time.perf_counter()
        cpu0, child_cpu0 = time.process_time(), self.runner.cpu_s
        name = task["name"]
        samples, rejects = [], []
        timing: Counter = Counter()
        for row in task["rows"]:
            kind, payload, tm = self.runner.run(row)
            timing.update(tm)
            if self.on_asset is not None:
                self.on_asset(kind, payload.get("reason") if kind == "reject" else None)
            (samples if kind == "sample" else rejects).append(payload)
        t_write = time.perf_counter()
        b = self.spec.build
        shard_bytes = write_shard(samples, self.out / "shards" / f"{name}.parquet", SAMPLE_SCHEMA, b.row_group_rows)
        reject_bytes = write_shard(rejects, self.out / "rejects" / f"{name.replace('shard', 'rejects', 1)}.parquet", REJECT_SCHEMA, b.row_group_rows)
        timing["write"] += time.perf_counter() - t_write
        summary = {
            "shard": name,
            "rows": len(task["rows"]),
            "samples": len(samples),
            "rejects": len(rejects),
            "reasons": dict(Counter(r["reason"] for r in rejects)),
            "shard_bytes": shard_bytes,
            "reject_bytes": reject_bytes,
            # checked by `data index` / `data stats` (pipeline.index.verify_shards)
            "shard_sha256": file_sha256(self.out / "shards" / f"{name}.parquet"),
            "reject_sha256": file_sha256(self.out / "rejects" / f"{name.replace('shard', 'rejects', 1)}.parquet"),
            "timing_s": {k: round(v, 6) for k, v in timing.items()},
            "wall_s": round(time.perf_counter() - t0, 6),
            "child_cpu_s": round(self.runner.cpu_s - child_cpu0, 6),
            "worker_cpu_s": round(time.process_time() - cpu0, 6),
            "child_peak_rss_mb": round(self.runner.peak_rss_kb / 1024, 1),
            "worker_peak_rss_mb": round(_self_peak_rss_kb() / 1024, 1),
            "child_restarts": self.runner.restarts,
            "pid": os.getpid(),
        }
        marker = self.out / "_done" / f"{name}.json"
        write_text_atomic(marker, json.dumps(summary, indent=1, sort_keys=True))
        return summary

    def close(self) -> None:
        self.runner.close()


# One ShardBuilder per Ray worker process, built by the first shard task that lands there and
# reused by the next ones (its isolated child starts once per process, STYLE.md 9).
_BUILDERS: dict[tuple[str, str], ShardBuilder] = {}


def build_shard_task(spec_dict: dict, out: str, task: dict) -> dict:
    """The Ray task of one shard: build it with this process's ShardBuilder."""
    key = (json.dumps(spec_dict, sort_keys=True), out)
    builder = _BUILDERS.get(key)
    if builder is None:
        for old in _BUILDERS.values():  # another build ran in this worker before: its child goes
            old.close()
        _BUILDERS.clear()
        builder = _BUILDERS[key] = ShardBuilder(spec_dict, out)
    return builder(task)


def ray_init(address: str | None, num_cpus: int, n_shards: int, log=print) -> None:
    """Start a Ray instance of this build's own, or join a running cluster when asked to.

    A plain `ray.init()` attaches to whatever cluster it finds on the machine; `address="local"`
    always starts a new instance, sized to the work, even while another cluster runs here.
    """
    import ray

    addr = address or os.environ.get("RAY_ADDRESS") or None
    if addr and addr != "local":
        how = "--address" if address else "RAY_ADDRESS"
        try:
            ray.init(address=addr, include_dashboard=False, log_to_driver=False, configure_logging=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise BuildError(f"cannot join the Ray cluster at {addr} (from {how}): {str(exc).splitlines()[0]}") from None
        res = ray.cluster_resources()
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        log(f"joined the Ray cluster at {addr} (from {how}): {len(nodes)} node(s), {res.get('CPU', 0):g} CPU(s); OUT must be on storage every node sees")
        return
    n = max(1, min(num_cpus, n_shards))
    ray.init(address="local", num_cpus=n, include_dashboard=False, log_to_driver=False, configure_logging=False)
    log(f"started a local Ray instance of {n} CPU(s) for this build (join a cluster with --address or RAY_ADDRESS)")


def run_shard_tasks(ray, spec_dict: dict, out: str, todo: list[ShardTask], manifest: pa.Table, max_in_flight: int):
    """Yield (task, summary or the exception) as shards finish. Ray schedules and retries:
    a task whose worker or node dies is rerun elsewhere (`max_retries`); at most `max_in_flight`
    shards are submitted at a time, so a 1.9M-row manifest is never materialised at once."""
    remote = ray.remote(num_cpus=1, max_retries=SHARD_RETRIES, retry_exceptions=[OSError])(build_shard_task)
    spec_ref = ray.put(spec_dict)
    queue = iter(todo)
    inflight: dict = {}

    def submit() -> None:
        t = next(queue, None)
        if t is not None:
            inflight[remote.remote(spec_ref, out, {"name": t.name, "rows": t.rows(manifest)})] = t

    for _ in range(max(1, max_in_flight)):
        submit()
    while inflight:
        ready, _ = ray.wait(list(inflight), num_returns=1)
        t = inflight.pop(ready[0])
        try:
            res = ray.get(ready[0])
        except Exception as exc:  # noqa: BLE001 - a Ray error type per failure kind; all end here
            res = exc
        yield t, res
        submit()


def _check_out(spec: BuildSpec, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    sp = out / "spec.json"
    record = {"content_hash": spec.content_hash, "spec": spec.to_dict(), "spec_path": spec.spec_path}
    if sp.is_file():
        try:
            old = json.loads(sp.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise BuildError(f"{sp}: unreadable ({exc}); remove OUT or pick another") from None
        if old.get("content_hash") != spec.content_hash:
            raise BuildError(f"{out}: built with another spec (hash {old.get('content_hash')} != {spec.content_hash}); use a new OUT")
    write_text_atomic(sp, json.dumps(record, indent=1, sort_keys=True))


def _remove_stale_temps(out: Path) -> None:
    """Temporary files of a killed run (never read: only renamed files count)."""
    for sub in ("", "shards", "rejects", "_done", "demo_assets"):
        d = out / sub
        if d.is_dir():
            for p in d.glob(".*.tmp*"):
                try:
                    p.unlink()
                except OSError:
                    pass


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
    """Build every shard of `spec` into `out` that has no completion marker; returns the summary."""
    out = Path(out).resolve()
    t_start = time.perf_counter()
    _check_out(spec, out)
    _remove_stale_temps(out)
    manifest = prepare_manifest(spec, out, log=log)
    tasks = plan_shards(manifest, spec.build.shard_rows)
    todo = [t for t in tasks if not shard_done(out, t.name)]
    requested = workers if workers is not None else spec.build.workers  # 0: every CPU there is
    asked = "--workers" if workers is not None else "the spec's build.workers"
    done_rows = manifest.num_rows - sum(t.length for t in todo)
    ray_mod = None
    started = False
    if use_ray and todo:
        import ray as ray_mod

        if not ray_mod.is_initialized():
            ray_init(address, requested or os.cpu_count() or 1, len(todo), log)
            started = True
        n_workers = requested or int(ray_mod.cluster_resources().get("CPU", 1)) or 1
    else:
        n_workers = 1
        if todo and requested and requested > 1:
            log(f"{asked} {requested} reduced to 1: --no-ray builds in this process, one shard at a time")
    if use_ray and todo and n_workers > len(todo):
        if requested:  # asked for explicitly: say why fewer run
            log(f"{asked} {n_workers} reduced to {len(todo)}: only {len(todo)} shard(s) left to build, and a shard is the unit of work")
        n_workers = len(todo)
    log(f"build {spec.name}: {manifest.num_rows} assets in {len(tasks)} shards, {len(tasks) - len(todo)} already done, {n_workers} worker(s){' (Ray)' if use_ray and todo else ''}")
    bar = _progress(manifest.num_rows, done_rows, progress)
    reasons: Counter = Counter()
    failures: list[str] = []
    results = []
    t_run = time.perf_counter()

    live = Counter()  # per-asset progress of the in-process executor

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

    spec_dict = spec.to_dict()
    if todo and not use_ray:
        builder = ShardBuilder(spec_dict, str(out), on_asset=on_asset)
        try:
            for t in todo:
                account(builder({"name": t.name, "rows": t.rows(manifest)}))
        finally:
            builder.close()
    elif todo:
        try:
            for t, res in run_shard_tasks(ray_mod, spec_dict, str(out), todo, manifest, n_workers):
                if isinstance(res, dict):
                    account(res)
                else:  # Ray's retries are spent: left without a marker, the next run redoes it
                    failures.append(f"{t.name}: {type(res).__name__}: {str(res).splitlines()[0] if str(res) else ''}")
                    bar.update(t.length)
        finally:
            if started:
                ray_mod.shutdown()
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
            "ray": bool(use_ray and todo),
            "failed_shards": failures,
            "total_wall_s": round(time.perf_counter() - t_start, 3),
        }
    )
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=1, sort_keys=True))
    return summary


def summarize(out: Path, n_shards: int, n_manifest: int) -> dict:
    """Totals over all completion markers of OUT."""
    samples = rejects = rows = done = 0
    reasons: Counter = Counter()
    timing: Counter = Counter()
    peak = peak_worker = cpu = 0.0
    for m in sorted((out / "_done").glob("shard-*.json")):
        d = json.loads(m.read_text())
        done += 1
        rows += d["rows"]
        samples += d["samples"]
        rejects += d["rejects"]
        reasons.update(d["reasons"])
        timing.update(d["timing_s"])
        peak = max(peak, d.get("child_peak_rss_mb", 0.0))
        peak_worker = max(peak_worker, d.get("worker_peak_rss_mb", 0.0))
        cpu += d.get("child_cpu_s", 0.0) + d.get("worker_cpu_s", 0.0)
    total_t = sum(timing.values()) or 1.0
    return {
        "manifest_rows": n_manifest,
        "shards": n_shards,
        "shards_done": done,
        "samples": samples,
        "rejects": rejects,
        "accounted": samples + rejects == n_manifest and done == n_shards,
        "reject_reasons": dict(sorted(reasons.items(), key=lambda kv: -kv[1])),
        "stage_time_share": {k: round(v / total_t, 4) for k, v in sorted(timing.items())},
        "stage_time_s": {k: round(v, 3) for k, v in sorted(timing.items())},
        "child_peak_rss_mb": peak,
        "worker_peak_rss_mb": peak_worker,
        "cpu_s": round(cpu, 3),
        "assets_per_cpu_s": round(rows / cpu, 3) if cpu > 0 else 0.0,
    }


def format_summary(s: dict) -> str:
    r = s.get("this_run", {})
    lines = [
        f"assets {s['manifest_rows']}: {s['samples']} in shards, {s['rejects']} rejected "
        f"({'every manifest row accounted for' if s['accounted'] else 'NOT all accounted for: rerun to finish'})",
        f"this run: {r.get('shards_built', 0)} shard(s), {r.get('assets', 0)} assets in {r.get('wall_s', 0)} s "
        f"({r.get('assets_per_s', 0)} assets/s, {r.get('workers', 1)} worker(s))",
    ]
    if s["reject_reasons"]:
        lines.append("rejects: " + ", ".join(f"{k} {v}" for k, v in s["reject_reasons"].items()))
    if s["stage_time_share"]:
        lines.append("stage time share: " + ", ".join(f"{k} {v:.0%}" for k, v in s["stage_time_share"].items()))
    lines.append(f"CPU: {s['cpu_s']} s in workers and children ({s['assets_per_cpu_s']} assets per CPU-second)")
    lines.append(f"peak memory: isolated child {s['child_peak_rss_mb']} MB, worker {s['worker_peak_rss_mb']} MB")
    for f in r.get("failed_shards", []):
        lines.append(f"FAILED shard {f}")
    return "\n".join(lines)
