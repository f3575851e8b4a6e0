"""Build throughput: assets/s per core with 1 and 2 workers, scaling, memory, stage shares.

    python bench/bench_build.py                       # over ../shared/meshes (all files, and those <= 20K faces)
    python bench/bench_build.py --smoke --repeat 1    # CPU smoke run: 40 generated demo assets, ~1 min
    python bench/bench_build.py --out bench/results/bench_build.json
    python bench/bench_build.py --remesh-only         # seam-preserving decimation of the large real meshes to 20K

Each configuration builds into a fresh folder (nothing reused), through the real path: local
Ray with N single-CPU actors, each with its isolated child process. Figures are ratios against
the 1-worker run measured in the same invocation (the machine may be shared: the load average
is recorded beside them). Targets (issue 3): >= 10 assets/s per core on <= 20K-face assets,
2-worker scaling >= 1.7x, peak worker memory < 2 GB.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import pyarrow.parquet as pq  # noqa: E402

from seamgpt.pipeline.build import run_build  # noqa: E402
from seamgpt.pipeline.manifest.folder import scan_folder  # noqa: E402
from seamgpt.seam_extract.tables import write_table_atomic  # noqa: E402
from seamgpt.pipeline.manifest.table import build_manifest  # noqa: E402
from seamgpt.pipeline.spec import BuildConfig, BuildSpec, SourceSpec  # noqa: E402


def subset_manifest(root: Path, dest: Path, max_faces: int | None, repeat: int = 1) -> Path:
    """A manifest of the folder (optionally only files of <= max_faces faces by its
    INVENTORY.csv), each file listed `repeat` times under distinct ids: the fixed start-up cost
    of workers and their children then weighs like it does in a long build."""
    import pyarrow as pa

    cands, _ = scan_folder(root)
    if max_faces is not None:
        inv = {r["path"]: int(r["n_faces"] or 0) for r in csv.DictReader((root / "INVENTORY.csv").open())}
        cands = [c for c in cands if inv.get(c.source_uid, 0) <= max_faces]
    table, _ = build_manifest(cands)
    if repeat > 1:
        rows = []
        for r in table.to_pylist():
            for k in range(repeat):
                rows.append({**r, "asset_id": hashlib.sha256(f"{r['asset_id']}:{k}".encode()).hexdigest(), "source_uid": f"{r['source_uid']}#{k}"})
        table = pa.Table.from_pylist(rows, schema=table.schema).sort_by("asset_id")
    write_table_atomic(table, dest)
    return dest


def one_build(manifest: Path, workers: int, shard_rows: int, use_ray: bool = True) -> dict:
    import ray

    spec = BuildSpec(
        name="bench",
        sources=(SourceSpec(kind="manifest", root=str(manifest)),),
        build=BuildConfig(shard_rows=shard_rows, row_group_rows=shard_rows, workers=workers),
    )
    out = Path(tempfile.mkdtemp(prefix="bench_build_"))
    try:
        if use_ray:
            ray.init(address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False, configure_logging=False)
        t0 = time.perf_counter()
        s = run_build(spec, out, workers=workers, use_ray=use_ray, progress=False, log=lambda *a: None)
        wall = time.perf_counter() - t0
    finally:
        if use_ray:
            ray.shutdown()
        shutil.rmtree(out, ignore_errors=True)
    n = s["manifest_rows"]
    r = s["this_run"]
    return {
        "workers": workers,
        "ray": use_ray,
        "assets": n,
        "samples": s["samples"],
        "rejects": s["rejects"],
        "shard_phase_s": r["wall_s"],
        "total_s": round(wall, 3),
        "assets_per_s": round(n / r["wall_s"], 3),
        "assets_per_s_per_core": round(n / r["wall_s"] / workers, 3),
        "cpu_s": s["cpu_s"],
        # throughput per CPU-second actually received: robust to other load on a shared machine
        "assets_per_cpu_s": s["assets_per_cpu_s"],
        "cpu_utilisation": round(s["cpu_s"] / r["wall_s"] / workers, 3),
        "worker_peak_rss_mb": s["worker_peak_rss_mb"],
        "child_peak_rss_mb": s["child_peak_rss_mb"],
        "stage_time_share": s["stage_time_share"],
        "stage_time_s": s["stage_time_s"],
        "reject_reasons": s["reject_reasons"],
    }


REMESH_MESHES = (
    "artist/bevy/FlightHelmet/FlightHelmet.gltf",
    "artist/bevy/MixedLightingExample/MixedLightingExample.gltf",
    "artist/odedstein/pizza.obj",
    "artist/odedstein/boat.obj",
)


def bench_remesh(root: Path, target: int = 20_000) -> dict:
    """Decimate the large textured shared meshes (and a 200K-face procedural sphere) to `target`
    faces; the seams must still separate the same islands, one to one."""
    import numpy as np

    from seamgpt.seam_extract.io import load_mesh
    from seamgpt.seam_extract.procedural import uv_sphere
    from seamgpt.seam_extract.remesh.decimate import decimate
    from seamgpt.seam_extract.seams import seam_stats, uv_islands

    meshes = [(rel, lambda rel=rel: load_mesh(root / rel)) for rel in REMESH_MESHES if (root / rel).is_file()]
    meshes.append(("procedural:uv_sphere(400,250)", lambda: uv_sphere(400, 250)))
    out = {}
    for name, make in meshes:
        mesh = make()
        t0 = time.perf_counter()
        dec = decimate(mesh, target)
        dt = time.perf_counter() - t0
        before, after = uv_islands(mesh), uv_islands(dec)
        pairs = len(np.unique(np.stack([after, before[dec.stats["birth_face"]]], 1), axis=0))
        r = {
            "faces": [mesh.n_faces, dec.n_faces],
            "islands": [int(before.max() + 1), int(after.max() + 1)],
            "island_pairs": pairs,
            "seam_edges": [seam_stats(mesh, chains=False).seam_edges, seam_stats(dec, chains=False).seam_edges],
            "seconds": round(dt, 2),
            "islands_one_to_one": bool(pairs == after.max() + 1 == before.max() + 1),
        }
        out[name] = r
        print(f"  {name:60s} faces {r['faces'][0]:>7} -> {r['faces'][1]:<6} islands {r['islands'][0]} -> {r['islands'][1]} "
              f"(one-to-one: {r['islands_one_to_one']})  seam edges {r['seam_edges'][0]} -> {r['seam_edges'][1]}  {dt:.1f} s")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=str(REPO.parent / "shared" / "meshes"))
    ap.add_argument("--smoke", action="store_true", help="40 generated demo assets instead of the real meshes")
    ap.add_argument("--shard-rows", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=8, help="list every file this many times (distinct ids); 8 makes the build long enough (~15 s a worker) that start-up does not dominate the 2-vs-1 ratio")
    ap.add_argument("--out", default=str(REPO / "bench" / "results" / "bench_build.json"))
    ap.add_argument("--remesh-only", action="store_true", help="only the decimation figures")
    args = ap.parse_args()
    if args.remesh_only:
        print("seam-preserving decimation to 20K faces:")
        res = {"load_avg_start": os.getloadavg(), "remesh": bench_remesh(Path(args.root))}
        out = Path(args.out).with_name("bench_remesh.json")
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(res, indent=1))
        print(f"wrote {out}")
        return 0

    work = Path(tempfile.mkdtemp(prefix="bench_manifest_"))
    sets = {}
    if args.smoke:
        from seamgpt.pipeline.demo import make_demo_assets

        make_demo_assets(work / "assets", 40)
        sets["demo40"] = subset_manifest(work / "assets", work / "demo.parquet", None, args.repeat)
    else:
        root = Path(args.root)
        if not (root / "INVENTORY.csv").is_file():
            print(f"{root}: no INVENTORY.csv (../shared/meshes absent?); use --smoke", file=sys.stderr)
            return 2
        sets["le20k_faces"] = subset_manifest(root, work / "le20k.parquet", 20_000, args.repeat)
        sets["all"] = subset_manifest(root, work / "all.parquet", None, args.repeat)
    results = {"load_avg_start": os.getloadavg(), "cpus": os.cpu_count(), "sets": {}}
    for name, manifest in sets.items():
        runs = {}
        # the in-process executor as a second baseline: what Ray's orchestration costs
        runs["inprocess_1"] = one_build(manifest, 1, args.shard_rows, use_ray=False)
        runs["ray_1"] = one_build(manifest, 1, args.shard_rows)
        runs["ray_2"] = one_build(manifest, 2, args.shard_rows)
        r1, r2 = runs["ray_1"], runs["ray_2"]
        res = {
            "n_assets": pq.read_metadata(manifest).num_rows,
            "runs": runs,
            "scaling_2_vs_1": round(r2["assets_per_s"] / r1["assets_per_s"], 3),
            "ray_1_vs_inprocess_1": round(r1["assets_per_s"] / runs["inprocess_1"]["assets_per_s"], 3),
        }
        results["sets"][name] = res
        print(f"[{name}] {res['n_assets']} assets")
        for k, r in runs.items():
            print(f"  {k:12s} {r['assets_per_s']:7.2f} assets/s  {r['assets_per_s_per_core']:7.2f} /core  "
                  f"{r['assets_per_cpu_s']:6.2f} /CPU-s  CPU got {r['cpu_utilisation']:.0%}  "
                  f"shard phase {r['shard_phase_s']:.1f} s  worker peak {r['worker_peak_rss_mb']:.0f} MB  child peak {r['child_peak_rss_mb']:.0f} MB")
        print(f"  scaling 2 vs 1 worker: {res['scaling_2_vs_1']:.2f}x   Ray 1 worker vs in-process: {res['ray_1_vs_inprocess_1']:.2f}x")
        share = r1["stage_time_share"]
        print("  stage time share (1 worker): " + ", ".join(f"{k} {v:.0%}" for k, v in share.items()))
    results["load_avg_end"] = os.getloadavg()
    print(f"load average start {results['load_avg_start']}, end {results['load_avg_end']} on {results['cpus']} CPUs")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    print(f"wrote {out}")
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
