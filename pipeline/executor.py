"""Executors of a build: one shard's work (`ShardBuilder`), in this process or as Ray tasks,
behind one interface (`ShardExecutor`: `run(todo, manifest)` yields each shard's summary or
the exception that ended it; `close()`), made by `make_executor`.

    seamgpt data build manifests/demo.toml -o /tmp/smoke --no-ray      (LocalExecutor: ShardBuilder in-process)
    seamgpt data build manifests/demo.toml -o data_out --workers 2     (RayExecutor on local Ray)

The build's BuildSpec travels typed; it is serialised only where it leaves the process: into
the Ray task (`build_shard_task`) and into the isolated child (pipeline/isolate.py).

Ray schedules the tasks and reruns one whose worker process or node died (`max_retries`);
per-asset crashes and hangs never reach Ray: pipeline/isolate.py turns them into reject rows.
Each shard's files are written under a temporary name and renamed, its marker last.
"""

from __future__ import annotations

import json
import os
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Protocol

import pyarrow as pa

from seamgpt.seam_extract.files import file_sha256
from seamgpt.pipeline.plan import ShardTask
from seamgpt.pipeline.shards import REJECT_SCHEMA, SAMPLE_SCHEMA
from seamgpt.pipeline.spec import BuildSpec
from seamgpt.seam_extract.cluster import ray_init
from seamgpt.seam_extract.files import write_text_atomic
from seamgpt.seam_extract.tables import write_shard

# A shard whose Ray worker process or node died is rerun by Ray itself (task `max_retries`)
# this many times in the same run; OSError (shared storage hiccups) is retried as well. Past
# that the shard stays without a marker and the next run redoes it.
SHARD_RETRIES = 3


def _self_peak_rss_kb() -> int:
    import resource

    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


class ShardBuilder:
    """Builds one shard at a time (in a Ray task's worker process, or in-process). Its isolated
    child process starts once and is reused across shards (STYLE.md 9: heavy state in __init__)."""

    def __init__(self, spec: BuildSpec, out: str | Path, on_asset=None):
        from seamgpt.pipeline.isolate import IsolatedRunner

        self.on_asset = on_asset  # in-process builds: per-asset progress (kind, reason)
        self.spec = spec
        self.out = Path(out)
        self.runner = IsolatedRunner(spec)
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
    """The Ray task of one shard: build it with this process's ShardBuilder (the spec arrives
    serialised: this is where it crosses the Ray boundary)."""
    key = (json.dumps(spec_dict, sort_keys=True), out)
    builder = _BUILDERS.get(key)
    if builder is None:
        for old in _BUILDERS.values():  # another build ran in this worker before: its child goes
            old.close()
        _BUILDERS.clear()
        builder = _BUILDERS[key] = ShardBuilder(BuildSpec.from_dict(spec_dict), out)
    return builder(task)


def run_shard_tasks(ray, spec: BuildSpec, out: str, todo: list[ShardTask], manifest: pa.Table, max_in_flight: int):
    """Yield (task, summary or the exception) as shards finish. Ray schedules and retries:
    a task whose worker or node dies is rerun elsewhere (`max_retries`); at most `max_in_flight`
    shards are submitted at a time, so a 1.9M-row manifest is never materialised at once."""
    remote = ray.remote(num_cpus=1, max_retries=SHARD_RETRIES, retry_exceptions=[OSError])(build_shard_task)
    spec_ref = ray.put(spec.to_dict())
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


class ShardExecutor(Protocol):
    """Where a build's shards run. `workers`: shards built at a time; `ray`: whether on Ray."""

    workers: int
    ray: bool

    def run(self, todo: list[ShardTask], manifest: pa.Table) -> Iterator[tuple[ShardTask, dict | BaseException]]:
        """Each shard of `todo` with its summary (the marker's contents), or the exception that
        ended it once retries were spent, as the shards finish."""
        ...

    def close(self) -> None: ...


class LocalExecutor:
    """One shard at a time in this process (its isolated child does the assets); `on_asset`
    gets each asset's (kind, reason) as it is done. An error ends the build (nothing retries)."""

    ray = False

    def __init__(self, spec: BuildSpec, out: Path, on_asset=None):
        self.workers = 1
        self._builder = ShardBuilder(spec, out, on_asset=on_asset)

    def run(self, todo: list[ShardTask], manifest: pa.Table) -> Iterator[tuple[ShardTask, dict]]:
        for t in todo:
            yield t, self._builder({"name": t.name, "rows": t.rows(manifest)})

    def close(self) -> None:
        self._builder.close()


class RayExecutor:
    """One Ray task per shard, `workers` in flight, on a Ray instance this build starts (or the
    one already initialised in this process, or a cluster joined on purpose: `address`)."""

    ray = True

    def __init__(self, spec: BuildSpec, out: Path, requested: int, n_shards: int, address: str | None, log=print):
        import ray

        self._ray, self._spec, self._out = ray, spec, str(out)
        self._started = False
        if not ray.is_initialized():
            ray_init(address, requested or os.cpu_count() or 1, n_shards, log)
            self._started = True
        self.workers = requested or int(ray.cluster_resources().get("CPU", 1)) or 1

    def run(self, todo: list[ShardTask], manifest: pa.Table) -> Iterator[tuple[ShardTask, dict | BaseException]]:
        return run_shard_tasks(self._ray, self._spec, self._out, todo, manifest, self.workers)

    def close(self) -> None:
        if self._started:
            self._ray.shutdown()
            self._started = False


def make_executor(spec: BuildSpec, out: Path, n_shards: int, *, workers: int | None, use_ray: bool,
                  address: str | None, on_asset=None, log=print) -> ShardExecutor:
    """The executor of a build with `n_shards` shards to do (at least one): Ray unless `use_ray`
    is False; `workers` (None: the spec's build.workers; 0: every CPU there is) is cut to the
    shards left, saying why when it was asked for."""
    requested = workers if workers is not None else spec.build.workers
    asked = "--workers" if workers is not None else "the spec's build.workers"
    if not use_ray:
        if requested and requested > 1:
            log(f"{asked} {requested} reduced to 1: --no-ray builds in this process, one shard at a time")
        return LocalExecutor(spec, out, on_asset=on_asset)
    ex = RayExecutor(spec, out, requested, n_shards, address, log)
    if ex.workers > n_shards:
        if requested:  # asked for explicitly: say why fewer run
            log(f"{asked} {ex.workers} reduced to {n_shards}: only {n_shards} shard(s) left to build, and a shard is the unit of work")
        ex.workers = n_shards
    return ex
