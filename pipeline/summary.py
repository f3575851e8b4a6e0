"""The totals of a build (`summarize`, from the completion markers of OUT) and their text
(`format_summary`, what `seamgpt data build` prints)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

from seamgpt.seam_extract.tables import done_markers


def summarize(out: Path, n_shards: int, n_manifest: int) -> dict:
    """Totals over all completion markers of OUT."""
    samples = rejects = rows = done = 0
    reasons: Counter = Counter()
    timing: Counter = Counter()
    peak = peak_worker = cpu = 0.0
    for name in done_markers(out):
        d = json.loads((out / "_done" / f"{name}.json").read_text())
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
    if r:
        lines.append(f"CPU this run: {float(r.get('cpu_s', 0.0)):g} s in workers and children; the whole build: {s['cpu_s']} s "
                     f"({s['assets_per_cpu_s']} assets per CPU-second)")
    else:
        lines.append(f"CPU: {s['cpu_s']} s in workers and children ({s['assets_per_cpu_s']} assets per CPU-second)")
    lines.append(f"peak memory: isolated child {s['child_peak_rss_mb']} MB, worker {s['worker_peak_rss_mb']} MB")
    for f in r.get("failed_shards", []):
        lines.append(f"FAILED shard {f}")
    return "\n".join(lines)
