"""Benchmark: end-to-end unwrap back end (snap, paths, cut, disk, flatten, pack) with artist
seams, beside xatlas (and Blender Minimum Stretch when the extra is installed), same mesh,
same run. Distortion and chart count beside each timing; timings as ratios to xatlas.

    python bench/bench_unwrap.py                        # every mesh <= 20K faces with UVs in ../shared/meshes
    python bench/bench_unwrap.py --smoke                # CPU smoke run: procedural meshes + spot, seconds
    python bench/bench_unwrap.py --meshes a.glb b.obj --repeat 3 --out bench/results/unwrap.json
    python bench/bench_unwrap.py --flattener lscm --out bench/results/bench_unwrap_lscm.json

Writes bench/results/bench_unwrap.json (git-ignored) and prints one line per mesh and method.
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from infer.evaluate import run_xatlas  # noqa: E402
from infer.snap import snap_segments  # noqa: E402
from infer.unwrap import UnwrapConfig, unwrap  # noqa: E402
from seam_extract.mesh import Mesh  # noqa: E402
from seam_extract.seams import seam_segments, uv_islands  # noqa: E402

SHARED = (REPO / ".." / "shared" / "meshes").resolve()


def ours(mesh: Mesh, config: UnwrapConfig) -> dict:
    t = time.perf_counter()
    seg = seam_segments(mesh)
    snap = snap_segments(mesh, seg, name=f"{mesh.source}: artist seams")
    t_snap = time.perf_counter() - t
    r = unwrap(mesh, snap.cut, config)
    total = time.perf_counter() - t
    return {"seconds": total, "stages": {"snap_and_paths": t_snap, **r.timings}, "mean": r.distortion.mean,
            "flipped_frac": r.distortion.flipped_frac, "charts": r.n_charts,
            "extra_cuts": sum(v["cuts"] for v in r.extra_cuts.values() if isinstance(v, dict))}


def xatlas_row(mesh: Mesh) -> dict:
    row, _ = run_xatlas(mesh)
    return {"seconds": row["seconds"], "mean": row["stats"].mean, "flipped_frac": row["stats"].flipped_frac,
            "folded_frac": row["folded"], "charts": row["charts"]}


def blender_row(mesh: Mesh) -> dict | None:
    import importlib.util

    if importlib.util.find_spec("bpy") is None:
        return None
    from infer.flatten import FlattenConfig

    t = time.perf_counter()
    seg = seam_segments(mesh)
    cut = snap_segments(mesh, seg).cut
    r = unwrap(mesh, cut, UnwrapConfig(flatten=FlattenConfig(method="blender")))
    return {"seconds": time.perf_counter() - t, "mean": r.distortion.mean, "flipped_frac": r.distortion.flipped_frac,
            "charts": r.n_charts}


def best_of(fn, repeat: int) -> dict:
    runs = [fn() for _ in range(repeat)]
    best = min(runs, key=lambda r: r["seconds"])
    return best


def default_meshes(max_faces: int) -> list[Path]:
    inv = SHARED / "INVENTORY.csv"
    if not inv.is_file():
        return []
    out = []
    with inv.open(newline="") as fh:
        for row in csv.DictReader(fh):
            try:
                faces = int(row["n_faces"])
            except ValueError:
                continue
            if row["has_uv"] == "True" and faces <= max_faces and row["n_uv_islands"]:
                out.append(SHARED / row["path"])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", nargs="*", default=None)
    ap.add_argument("--max-faces", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=2, help="best of N timings per method")
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--flattener", default="slim", choices=("slim", "arap", "lscm"), help="our back end's flattener")
    ap.add_argument("--out", default=str(REPO / "bench" / "results" / "bench_unwrap.json"))
    args = ap.parse_args(argv)

    from seam_extract.io import load_mesh
    from seam_extract.procedural import PROCEDURAL

    items: list[tuple[str, Mesh]] = []
    if args.smoke:
        items = [(f"procedural:{k}", f()) for k, f in PROCEDURAL.items()]
        spot = SHARED / "fam" / "common3d" / "spot.obj"
        if spot.is_file():
            items.append(("fam/common3d/spot.obj", load_mesh(spot)))
        args.repeat = 1
    else:
        paths = [Path(p) for p in args.meshes] if args.meshes else default_meshes(args.max_faces)
        for p in paths:
            try:
                m = load_mesh(p)
            except (ValueError, OSError) as exc:
                print(f"skip {p}: {exc}")
                continue
            if m.has_uv and 0 < m.n_faces <= args.max_faces:
                name = str(p.relative_to(SHARED)) if str(p).startswith(str(SHARED)) else str(p)
                items.append((name, m))
    from infer.flatten import FlattenConfig

    config = UnwrapConfig(flatten=FlattenConfig(method=args.flattener))
    results = []
    for name, mesh in items:
        rec = {"mesh": name, "faces": mesh.n_faces, "islands": int(uv_islands(mesh).max()) + 1}
        try:
            rec["ours"] = best_of(lambda: ours(mesh, config), args.repeat)
            rec["xatlas"] = best_of(lambda: xatlas_row(mesh), args.repeat)
            b = blender_row(mesh)
            if b is not None:
                rec["blender_min_stretch"] = b
        except Exception as exc:  # keep benchmarking the others, report the failure
            rec["error"] = f"{type(exc).__name__}: {exc}"
            print(f"{name}: {rec['error']}")
            results.append(rec)
            continue
        rec["time_ratio_ours_over_xatlas"] = rec["ours"]["seconds"] / max(rec["xatlas"]["seconds"], 1e-9)
        results.append(rec)
        bl = rec.get("blender_min_stretch")
        print(f"{name:60s} F={mesh.n_faces:6d} ours {rec['ours']['seconds']:.3f}s d={rec['ours']['mean']:.4f} "
              f"charts={rec['ours']['charts']:4d} | xatlas {rec['xatlas']['seconds']:.3f}s d={rec['xatlas']['mean']:.4f} "
              f"charts={rec['xatlas']['charts']:4d} | ratio {rec['time_ratio_ours_over_xatlas']:.2f}"
              + (f" | blender {bl['seconds']:.3f}s d={bl['mean']:.4f}" if bl else ""))
    ok = [r for r in results if "error" not in r]
    summary = {}
    if ok:
        ratios = np.array([r["time_ratio_ours_over_xatlas"] for r in ok])
        summary = {
            "meshes": len(ok),
            "time_ratio_median": float(np.median(ratios)),
            "time_ratio_geomean": float(np.exp(np.log(ratios).mean())),
            "total_seconds_ours": float(sum(r["ours"]["seconds"] for r in ok)),
            "total_seconds_xatlas": float(sum(r["xatlas"]["seconds"] for r in ok)),
            "meshes_ours_not_slower": int((ratios <= 1).sum()),
            "meshes_fewer_charts": int(sum(r["ours"]["charts"] < r["xatlas"]["charts"] for r in ok)),
            "mean_distortion_ours": float(np.mean([r["ours"]["mean"] for r in ok])),
            "mean_distortion_xatlas": float(np.mean([r["xatlas"]["mean"] for r in ok])),
        }
        bl = [r for r in ok if "blender_min_stretch" in r]
        if bl:
            summary.update({
                "blender_meshes": len(bl),
                "time_ratio_ours_over_blender_median": float(np.median(
                    [r["ours"]["seconds"] / max(r["blender_min_stretch"]["seconds"], 1e-9) for r in bl])),
                "mean_distortion_blender_min_stretch": float(np.mean([r["blender_min_stretch"]["mean"] for r in bl])),
                "max_flipped_frac_blender_min_stretch": float(max(r["blender_min_stretch"]["flipped_frac"] for r in bl)),
            })
        print(json.dumps(summary, indent=2))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": platform.platform(), "python": platform.python_version(),
                               "repeat": args.repeat, "flattener": args.flattener, "summary": summary,
                               "results": results}, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
