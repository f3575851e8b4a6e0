"""Every seam source over every mesh, big ones included: a crash is a case to fix.

    python bench/bench_big.py --smoke                      # CPU smoke run: procedural meshes, seconds
    python bench/bench_big.py                              # xatlas, artist, auto on every mesh of ../shared/meshes
    python bench/bench_big.py --min-faces 20000            # only the big ones
    python bench/bench_big.py --subdivide 4 --min-faces 40000 --sources xatlas,artist   # each mesh x4 (x16, ...) faces
    python bench/bench_big.py --subdivide 4 --match pizza,FlightHelmet --sources xatlas,artist,auto   # issue 26's kind

Each (mesh, source) runs `seams_for` + `unwrap` in this process and checks what would be written
(no face folded or collapsed in float32, faces kept in order). A failure is printed as one line
with the mesh, the source and the error, and counted; nothing stops the run. `--subdivide N`
splits every face into N (a power of 4: midpoint subdivision, per-corner UVs interpolated, so
the artist's islands stay the same) before running. Writes bench/results/bench_big.json.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
import traceback
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from seamgpt.seam_extract.mesh import Mesh  # noqa: E402

SHARED = Path(os.environ.get("SEAMGPT_SHARED_MESHES") or REPO / ".." / "shared" / "meshes").resolve()


def subdivide_uv(mesh: Mesh) -> Mesh:
    """Every face into 4 (edge midpoints), per-corner UVs and parts carried along."""
    topo = mesh.topology
    nv = mesh.n_vertices
    mid = 0.5 * (mesh.vertices[topo.edges[:, 0]] + mesh.vertices[topo.edges[:, 1]])
    v = np.concatenate([mesh.vertices, mid])
    a, b, c = mesh.faces.T
    m0, m1, m2 = (topo.face_edges + nv).T  # midpoints of (a, b), (b, c), (c, a)
    f = np.stack([np.stack([a, m0, m2], 1), np.stack([m0, b, m1], 1), np.stack([m2, m1, c], 1), np.stack([m0, m1, m2], 1)], 1)
    uv = part = None
    if mesh.corner_uv is not None:
        u = mesh.corner_uv.astype(np.float64)
        ua, ub, uc = u[:, 0], u[:, 1], u[:, 2]
        mab, mbc, mca = (ua + ub) / 2, (ub + uc) / 2, (uc + ua) / 2
        uv = np.stack([np.stack([ua, mab, mca], 1), np.stack([mab, ub, mbc], 1), np.stack([mca, mbc, uc], 1),
                       np.stack([mab, mbc, mca], 1)], 1).reshape(-1, 3, 2)
    if mesh.face_part is not None:
        part = np.repeat(mesh.face_part, 4)
    return Mesh(v, f.reshape(-1, 3), uv, source=f"{mesh.source} x4", face_part=part)


def check(mesh: Mesh, source: str) -> dict:
    from seamgpt.infer.backend.unwrap import unwrap, written_areas
    from seamgpt.infer.sources import seams_for

    t = time.perf_counter()
    s = seams_for(mesh, source)
    r = unwrap(mesh, s.cut, given=s.given)
    sec = time.perf_counter() - t
    if not np.array_equal(r.parent[r.faces], mesh.faces):
        raise AssertionError("faces not kept in order")
    bad = int((~(written_areas(r.uv, r.faces) > 0)).sum())
    if bad:
        raise AssertionError(f"{bad} faces folded or collapsed as written")
    return {"seconds": sec, "charts": r.n_charts, "mean": r.distortion.mean, "worst_chart": r.worst_chart,
            "detached": r.extra_cuts.get("detached", 0)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sources", default="xatlas,artist,auto")
    ap.add_argument("--min-faces", type=int, default=0)
    ap.add_argument("--max-faces", type=int, default=0)
    ap.add_argument("--subdivide", type=int, default=1, help="split every face into this many (1, 4, 16, ...)")
    ap.add_argument("--match", default=None, help="comma list: only meshes whose path contains one of these")
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--json", default=str(REPO / "bench" / "results" / "bench_big.json"))
    args = ap.parse_args(argv)
    from seamgpt.seam_extract.io import load_mesh

    if args.smoke:
        from seamgpt.seam_extract.procedural import PROCEDURAL

        meshes = [(k, f()) for k, f in PROCEDURAL.items()]
    else:
        with (SHARED / "INVENTORY.csv").open(newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if r["n_faces"].isdigit()]
        meshes = [(r["path"], SHARED / r["path"]) for r in rows
                  if int(r["n_faces"]) * args.subdivide >= args.min_faces
                  and (not args.max_faces or int(r["n_faces"]) * args.subdivide <= args.max_faces)
                  and (not args.match or any(k in r["path"] for k in args.match.split(",")))]
    out, failures = [], 0
    for name, src in meshes:
        try:
            mesh = src if isinstance(src, Mesh) else load_mesh(src)
        except Exception as exc:
            print(f"{name}: load: {type(exc).__name__}: {exc}")
            continue
        k = args.subdivide
        while k > 1:
            mesh = subdivide_uv(mesh)
            k //= 4
        for source in args.sources.split(","):
            if source == "artist" and not mesh.has_uv:
                continue
            row = {"mesh": name, "faces": mesh.n_faces, "source": source}
            try:
                row.update(check(mesh, source))
                print(f"{name[:60]:60s} {mesh.n_faces:8d} {source:7s} ok   {row['seconds']:7.1f} s {row['charts']:6d} charts "
                      f"mean {row['mean']:.3f} worst {row['worst_chart']:.3f} detached {row['detached']}", flush=True)
            except Exception as exc:
                failures += 1
                row["error"] = f"{type(exc).__name__}: {exc}"
                row["where"] = traceback.format_exc(limit=-3)
                print(f"{name[:60]:60s} {mesh.n_faces:8d} {source:7s} FAIL {row['error'][:300]}", flush=True)
            out.append(row)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps({"rows": out, "failures": failures, "subdivide": args.subdivide}, indent=1, default=float))
    print(f"{len(out)} runs, {failures} failed; wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
