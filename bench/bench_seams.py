"""Per-mesh time of the data engine's inner loop: load + weld + seams + tokenize + sample.

    python bench/bench_seams.py                       # over ../shared/meshes/artist
    python bench/bench_seams.py --repeat 3 --out bench/results/seams.json
    python bench/bench_seams.py --smoke               # procedural meshes only, seconds

Prints one line per mesh and the medians (all meshes, and meshes <= 20K faces), and writes
them to JSON. Single process, one thread for BLAS (the target is per core). The baseline in
the same run is a bare `trimesh.load(..., process=False)` of the same file, so the ratio says
how much the whole path costs over just parsing the file.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _stage_times(path: Path) -> dict:
    from seamgpt.seam_extract.io import load_mesh
    from seamgpt.seam_extract.seams import seam_edge_mask, uv_islands
    from seamgpt.tokenizer import fit_normalization, sample_point_condition, tokenize_segments

    t0 = time.perf_counter()
    mesh = load_mesh(path)
    t1 = time.perf_counter()
    mask = seam_edge_mask(mesh)
    islands = int(uv_islands(mesh).max() + 1)
    t2 = time.perf_counter()
    norm = fit_normalization(mesh.vertices)
    ts = tokenize_segments(mesh.vertices[mesh.topology.edges[mask]], norm)
    t3 = time.perf_counter()
    pc = sample_point_condition(mesh, seed=0, normalization=norm)
    t4 = time.perf_counter()
    return {
        "faces": mesh.n_faces, "islands": islands, "tokens": ts.n_tokens, "points": len(pc),
        "load_weld": t1 - t0, "seams": t2 - t1, "tokenize": t3 - t2, "sample": t4 - t3, "total": t4 - t0,
    }


def _baseline(path: Path) -> float:
    import trimesh

    t0 = time.perf_counter()
    trimesh.load(str(path), process=False)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=str(REPO / ".." / "shared" / "meshes" / "artist"))
    ap.add_argument("--repeat", type=int, default=3, help="take the best of N runs per mesh")
    ap.add_argument("--out", default=str(REPO / "bench" / "results" / "seams.json"))
    ap.add_argument("--smoke", action="store_true", help="procedural meshes only")
    args = ap.parse_args(argv)

    if args.smoke:
        import numpy as np
        import trimesh

        from seamgpt.seam_extract.procedural import PROCEDURAL

        tmp = Path(tempfile.mkdtemp())
        files = []
        for name, make in PROCEDURAL.items():
            m = make()
            p = tmp / f"{name}.obj"
            uv = m.corner_uv.reshape(-1, 2)
            tm = trimesh.Trimesh(m.vertices[m.faces].reshape(-1, 3), np.arange(3 * m.n_faces).reshape(-1, 3),
                                 visual=trimesh.visual.TextureVisuals(uv=uv), process=False)
            p.write_text(trimesh.exchange.obj.export_obj(tm, include_texture=True, write_texture=False))
            files.append(p)
    else:
        root = Path(args.root)
        if not root.is_dir():
            print(f"no meshes at {root}: run with --smoke, or put ../shared/meshes beside the repo")
            return 1
        from seamgpt.seam_extract.io import MESH_SUFFIXES

        files = sorted(p for p in root.rglob("*") if p.suffix.lower() in MESH_SUFFIXES)
    rows = []
    for path in files:
        try:
            runs = [_stage_times(path) for _ in range(args.repeat)]
        except Exception as exc:  # report, keep going
            print(f"{path.name:48s}  skipped: {exc}")
            continue
        best = min(runs, key=lambda r: r["total"])
        best["baseline_trimesh_load"] = min(_baseline(path) for _ in range(args.repeat))
        best["mesh"] = str(path.relative_to(path.parents[2]) if not args.smoke else path.name)
        rows.append(best)
        print(f"{best['mesh']:56s} {best['faces']:7d} faces  total {best['total'] * 1e3:7.1f} ms  "
              f"(load {best['load_weld'] * 1e3:6.1f}  seams {best['seams'] * 1e3:5.1f}  tok {best['tokenize'] * 1e3:5.1f}  "
              f"sample {best['sample'] * 1e3:5.1f})  trimesh.load {best['baseline_trimesh_load'] * 1e3:6.1f} ms")

    def med(key, sel):
        vals = [r[key] for r in rows if sel(r)]
        return statistics.median(vals) if vals else None

    small = lambda r: r["faces"] <= 20_000  # noqa: E731
    summary = {
        "meshes": len(rows),
        "meshes_le_20k": sum(small(r) for r in rows),
        "median_total_ms": 1e3 * med("total", lambda r: True),
        "median_total_ms_le_20k": 1e3 * med("total", small),
        "median_stage_ms_le_20k": {k: 1e3 * med(k, small) for k in ("load_weld", "seams", "tokenize", "sample")},
        "median_ratio_to_trimesh_load_le_20k": statistics.median(
            [r["total"] / r["baseline_trimesh_load"] for r in rows if small(r)] or [float("nan")]),
        "target_ms_le_20k": 50.0,
    }
    print(json.dumps(summary, indent=2))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"summary": summary, "meshes": rows}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
