"""Decimation to 20K faces: the seam-preserving remesh (ours) against pymeshlab, and the
shape-only simplifier (fast-simplification) against ours on a 1M-face mesh.

    python bench/bench_remesh.py                          # shared meshes with UVs over 20K faces + the 1M row
    python bench/bench_remesh.py --smoke                  # CPU smoke run (~1 min): procedural meshes only
    python bench/bench_remesh.py --scans                  # + the UV-less FAM scans over 20K (fast vs ours)
    python bench/bench_remesh.py --shape-only             # only the shape-only rows (the 1M torus; + --scans)
    python bench/bench_remesh.py --shape-only --subdivided   # + armadillo, lucy subdivided to 1.4M / 1.6M faces
    python bench/bench_remesh.py --repeat 1               # one run per method (default 3, fastest kept)
    python bench/bench_remesh.py --json bench/results/bench_remesh_backends.json

Per mesh and method, in one run: CPU seconds (process time, steadier than wall time on a
shared machine; wall beside it; the fastest of --repeat runs, the methods alternating, each on
a fresh copy of the mesh so that its edge topology is timed too), faces after, islands before/after, island pairs (output
island, input island of its birth face), islands lost (input islands with no output face),
seam edges before/after, and the sampled Hausdorff distance both ways (fractions of the input's
bbox diagonal; 20K area-uniform samples, exact closest points via libigl's AABB tree).
"ours / pymeshlab" is the ratio of CPU seconds measured in the same run.
Shape-only rows time `simplify_shape` ("fast"), fast-simplification alone on the mesh as given
("fs_alone") and ours, with a fixed reference workload's CPU time beside them.
Targets (issue 13): ours within 2x pymeshlab's time with islands one to one; the shape-only
simplifier takes 1M faces to 20K in <= 2 s.
pymeshlab is the optional `meshlab` extra (GPL-3.0): without it its columns are skipped.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

SHARED = Path(os.environ.get("SEAMGPT_SHARED_MESHES", REPO.parent / "shared" / "meshes"))
TARGET = 20_000
SUBDIVIDED = ("fam/libigl/armadillo.obj", "fam/continuous-remeshing/lucy.obj")


def _subdivide_to(mesh, n_faces: int):
    """Midpoint subdivision (each face into 4, the surface unchanged) until over n_faces: a big
    real mesh whose new vertices lie far in memory from their faces' other corners, as a scan's do."""
    import numpy as np

    from seamgpt.seam_extract.mesh import Mesh

    v, f = mesh.vertices, mesh.faces
    while len(f) < n_faces:
        e = np.sort(np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], 1).reshape(-1, 2), 1)
        ue, mid = np.unique(e, axis=0, return_inverse=True)
        mid = mid.reshape(-1, 3) + len(v)
        v = np.concatenate([v, 0.5 * (v[ue[:, 0]] + v[ue[:, 1]])])
        (a, b, c), (ab, bc, ca) = f.T, mid.T
        f = np.concatenate([np.stack(t, 1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    return Mesh(vertices=v, faces=f, source=mesh.source)


def _fs_alone(mesh):
    """fast-simplification by itself on the mesh as given (at simplify_shape's working size):
    what simplify_shape adds (clustering, face order) is measured against it."""
    import fast_simplification
    import numpy as np

    from seamgpt.seam_extract.mesh import Mesh
    from seamgpt.seam_extract.remesh.shape import SIMPLIFY_DIAGONAL

    center = 0.5 * (mesh.vertices.min(0) + mesh.vertices.max(0))
    scale = SIMPLIFY_DIAGONAL / mesh.bbox_diagonal
    p, f = fast_simplification.simplify((mesh.vertices - center) * scale, mesh.faces.astype(np.int32), target_count=TARGET)
    f = np.asarray(f, np.int64)
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]
    used, inv = np.unique(f.reshape(-1), return_inverse=True)
    return Mesh(vertices=np.asarray(p)[used] / scale + center, faces=inv.reshape(-1, 3), source=mesh.source)


def _reference_cpu() -> float:
    """CPU seconds of a fixed workload (np.sort of 3M doubles, best of 3): a yardstick for the
    shared box's speed at the moment, measured beside each shape-only row."""
    import numpy as np

    a = np.random.default_rng(0).random(3_000_000)
    best = float("inf")
    for _ in range(3):
        c = time.process_time()
        np.sort(a)
        best = min(best, time.process_time() - c)
    return round(best, 4)


def _timed(fn):
    c, t = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.process_time() - c, time.perf_counter() - t


def _islands_row(mesh, out) -> dict:
    import numpy as np

    from seamgpt.seam_extract.seams import seam_stats, uv_islands

    row = {"faces": out.n_faces}
    if "birth_face" in out.stats:
        before, after = uv_islands(mesh), uv_islands(out)
        n_b, n_a = int(before.max() + 1), int(after.max() + 1)
        pairs = np.unique(np.stack([after, before[out.stats["birth_face"]]], 1), axis=0)
        row.update(islands=[n_b, n_a], island_pairs=len(pairs),
                   islands_lost=n_b - len(np.unique(pairs[:, 1])),  # input islands with no descendant
                   islands_one_to_one=bool(len(pairs) == n_a == n_b),
                   seam_edges=[seam_stats(mesh, chains=False).seam_edges, seam_stats(out, chains=False).seam_edges])
    return row


def run_one(name: str, mesh, methods: dict, n_samples: int, repeat: int = 1) -> dict:
    from seamgpt.seam_extract.remesh.distance import surface_distance

    res = {"faces_in": mesh.n_faces}
    times: dict = {meth: [] for meth in methods}
    outs = {}
    for _ in range(repeat):  # methods alternate, so a load spike on the shared box hits both
        for meth, fn in methods.items():
            # a fresh copy each time: the mesh's cached edge topology is part of the work
            outs[meth], cpu, wall = _timed(lambda: fn(mesh.with_()))
            times[meth].append((cpu, wall))
    for meth in methods:
        out = outs[meth]
        cpu, wall = min(c for c, _ in times[meth]), min(w for _, w in times[meth])
        row = {"cpu_s": round(cpu, 3), "wall_s": round(wall, 3), "cpu_s_all": [round(c, 3) for c, _ in times[meth]],
               **_islands_row(mesh, out)}
        row.update({k: round(v, 6) for k, v in surface_distance(mesh, out, n_samples).items()})
        res[meth] = row
        isl = (f"islands {row['islands'][0]}->{row['islands'][1]} pairs {row['island_pairs']} lost {row['islands_lost']} "
               f"1:1 {row['islands_one_to_one']!s:5} seam edges {row['seam_edges'][0]}->{row['seam_edges'][1]}"
               if "islands" in row else "islands -")
        print(f"  {name[:34]:34s} {meth:10s} {mesh.n_faces:>8} -> {row['faces']:<6} cpu {cpu:6.2f} s  wall {wall:6.2f} s  "
              f"{isl}  H {row['a_to_b']:.4f}/{row['b_to_a']:.4f} mean {row['a_to_b_mean']:.5f}", flush=True)
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="procedural meshes only, smaller; no ../shared/meshes needed")
    ap.add_argument("--scans", action="store_true", help="also the UV-less FAM scans over 20K faces (fast vs ours)")
    ap.add_argument("--shape-only", action="store_true", help="skip the seam-preserving rows")
    ap.add_argument("--subdivided", action="store_true",
                    help=f"also {', '.join(SUBDIVIDED)} midpoint-subdivided to >= 1M faces (shape-only rows, without ours)")
    ap.add_argument("--samples", type=int, default=20_000, help="surface samples per direction for the Hausdorff distance")
    ap.add_argument("--repeat", type=int, default=3, help="runs per method and mesh, alternating; the fastest is reported")
    ap.add_argument("--json", default=str(REPO / "bench" / "results" / "bench_remesh_backends.json"))
    args = ap.parse_args()

    from seamgpt.seam_extract.io import load_mesh
    from seamgpt.seam_extract.procedural import uv_sphere, uv_torus
    from seamgpt.seam_extract.remesh.config import RemeshConfig
    from seamgpt.seam_extract.remesh.decimate import decimate
    from seamgpt.seam_extract.remesh.shape import simplify_shape

    try:
        import pymeshlab  # noqa: F401

        have_pml = True
    except ImportError:
        have_pml = False
        print("pymeshlab not installed (pip install 'seamgpt[meshlab]'): its columns are skipped")
    ours = lambda m: decimate(m, TARGET)  # noqa: E731
    pml = lambda m: decimate(m, TARGET, RemeshConfig(backend="pymeshlab"))  # noqa: E731
    fast = lambda m: simplify_shape(m, TARGET)  # noqa: E731
    seam_methods = {"ours": ours, **({"pymeshlab": pml} if have_pml else {})}

    result = {"load_avg_start": os.getloadavg(), "target_faces": TARGET, "repeat": args.repeat, "seam_preserving": {}, "shape_only": {}}
    print(f"seam-preserving remesh to {TARGET} faces (load average {os.getloadavg()[0]:.1f}):")
    if args.smoke:
        seam_meshes = [("procedural:uv_sphere(200,120)", lambda: uv_sphere(200, 120))]
    else:
        import csv

        inv = SHARED / "INVENTORY.csv"
        if not inv.is_file():
            print(f"{inv}: not found (../shared/meshes absent?); use --smoke", file=sys.stderr)
            return 2
        rows = list(csv.DictReader(inv.open()))
        big = [r for r in rows if int(r["n_faces"] or 0) > TARGET]
        seam_meshes = [(r["path"], lambda r=r: load_mesh(SHARED / r["path"])) for r in big if r["has_uv"] == "True"]
        scans = [(r["path"], lambda r=r: load_mesh(SHARED / r["path"])) for r in big if r["has_uv"] != "True"]
    for name, make in ([] if args.shape_only else seam_meshes):
        result["seam_preserving"][name] = r = run_one(name, make(), seam_methods, args.samples, args.repeat)
        if have_pml:
            r["ours_over_pymeshlab_cpu"] = round(r["ours"]["cpu_s"] / max(r["pymeshlab"]["cpu_s"], 1e-9), 2)
            print(f"  {'':34s} ours / pymeshlab CPU: {r['ours_over_pymeshlab_cpu']:.2f}x")

    print(f"shape-only decimation to {TARGET} faces (no seams to keep): simplify_shape ('fast') vs "
          "fast-simplification alone ('fs_alone') vs ours")
    shape_meshes = [("procedural:uv_torus(300,170)" if args.smoke else "procedural:uv_torus(1000,500)",
                     (lambda: uv_torus(300, 170)) if args.smoke else (lambda: uv_torus(1000, 500)), True)]
    if args.scans and not args.smoke:
        shape_meshes += [(n, make, True) for n, make in scans]
    if args.subdivided and not args.smoke:  # real scans at the size the target is about; ours skipped (minutes each)
        shape_meshes += [(f"{p} subdivided", lambda p=p: _subdivide_to(load_mesh(SHARED / p), 1_000_000), False)
                         for p in SUBDIVIDED]
    for name, make, with_ours in shape_meshes:
        methods = {"fast": fast, "fs_alone": _fs_alone, **({"ours": ours} if with_ours else {})}
        result["shape_only"][name] = r = run_one(name, make(), methods, args.samples)
        r["reference_cpu_s"] = _reference_cpu()
        r["fast_clustered_faces"] = fast(make()).stats.get("remesh_clustered_faces")
        line = (f"fast / fs_alone CPU: {r['fast']['cpu_s'] / max(r['fs_alone']['cpu_s'], 1e-9):.3f}x; "
                f"fast = {r['fast']['cpu_s'] / r['reference_cpu_s']:.0f}x the reference np.sort(3M) ({r['reference_cpu_s']:.3f} s)")
        if with_ours:
            r["fast_over_ours_cpu"] = round(r["fast"]["cpu_s"] / max(r["ours"]["cpu_s"], 1e-9), 3)
            line = f"fast / ours CPU: {r['fast_over_ours_cpu']:.3f}x; " + line
        print(f"  {'':34s} {line}  (fast clustered to {r['fast_clustered_faces']} faces first)")

    sp = result["seam_preserving"]
    if have_pml and sp:
        ratios = sorted(r["ours_over_pymeshlab_cpu"] for r in sp.values())
        result["summary"] = {
            "ours_over_pymeshlab_cpu_median": ratios[len(ratios) // 2],
            "ours_within_2x": sum(x <= 2.0 for x in ratios), "meshes": len(ratios),
            "ours_one_to_one": sum(r["ours"]["islands_one_to_one"] for r in sp.values()),
            "pymeshlab_one_to_one": sum(r["pymeshlab"]["islands_one_to_one"] for r in sp.values()),
            "pymeshlab_loses_islands": [k for k, r in sp.items() if r["pymeshlab"]["islands_lost"] > 0],
            "pymeshlab_splits_islands": [k for k, r in sp.items() if r["pymeshlab"]["islands"][1] > r["pymeshlab"]["islands"][0] - r["pymeshlab"]["islands_lost"]],
        }
        print("summary:", json.dumps(result["summary"]))
    result["load_avg_end"] = os.getloadavg()
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
