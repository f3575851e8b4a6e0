"""Benchmark: our unwrap back end beside xatlas on the same meshes, equal work in both timers.

    python bench/bench_unwrap.py                        # every mesh <= 20K faces with UVs in ../shared/meshes
    python bench/bench_unwrap.py --limit 15             # 15 of them, evenly spread over the face counts
    python bench/bench_unwrap.py --smoke                # CPU smoke run: procedural meshes + spot, seconds
    python bench/bench_unwrap.py --meshes a.glb b.obj --repeat 3 --json bench/results/unwrap.json
    python bench/bench_unwrap.py --no-process --flattener lscm   # in-memory row only, another flattener
    python bench/bench_unwrap.py --no-process --packer xatlas    # xatlas as our packer instead of the skyline

Two rows per mesh, each a ratio ours / xatlas measured side by side (alternating runs, best of
`--repeat` each):

* **in memory**: mesh in memory -> packed UVs in memory. Ours: the mesh's artist seams as 3D
  segments (what a seam file or the model hands the back end) snapped onto the mesh, cut,
  disks, flatten, pack (`infer.backend.snap.snap_segments` + `infer.backend.unwrap.unwrap`). xatlas:
  `Atlas.add_mesh` + `generate` + reading its output. Neither timer holds a metric or an
  export; distortion, chart counts and atlas fill (chart area over the atlas square) are
  measured afterwards, outside both.
  Where `bpy` is installed, Blender's Minimum Stretch on our charts joins this row.
* **process**: one process each, file in -> GLB out. Ours: `seamgpt infer MESH --seams
  SEAMS.ply --no-previews --no-html` (it also writes OUT.obj, OUT_seams.ply and OUT.json, and
  measures distortion for its report: what the user waits for). xatlas: a minimal script
  (`XATLAS_SCRIPT`) that loads the file with the same loader, unwraps, writes a GLB with the
  same writer. Two interpreter start-ups per mesh and repeat: on a loaded 2-core box about 20 s a
  mesh, so pair it with `--limit` (the README's figures: all 75 with `--no-process`, 6 with it).

Prints one line per mesh and the medians; writes JSON (`--json`, default
bench/results/bench_unwrap.json, git-ignored).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from seamgpt.infer.backend.metrics import distortion  # noqa: E402
from seamgpt.infer.backend.snap import snap_segments  # noqa: E402
from seamgpt.infer.backend.unwrap import UnwrapConfig, unwrap  # noqa: E402
from seamgpt.seam_extract.mesh import Mesh  # noqa: E402
from seamgpt.seam_extract.seams import seam_segments, uv_islands  # noqa: E402

# ../shared/meshes beside the repo; $SEAMGPT_SHARED_MESHES for a checkout elsewhere (a worktree), as in the tests
SHARED = Path(os.environ.get("SEAMGPT_SHARED_MESHES") or REPO / ".." / "shared" / "meshes").resolve()

# The process row's xatlas side: what a user would write, with our loader and GLB writer so that
# the two processes differ only in the unwrap.
XATLAS_SCRIPT = """
import sys
import numpy as np
import xatlas
from seamgpt.seam_extract.io import load_mesh
from seamgpt.infer.outputs.export import write_glb
m = load_mesh(sys.argv[1])
atlas = xatlas.Atlas()
atlas.add_mesh(m.vertices.astype(np.float32), m.faces.astype(np.uint32))
atlas.generate()
vmap, faces, uv = atlas[0]
write_glb(sys.argv[2], m.vertices[vmap], faces.astype(np.int64), uv.astype(np.float64))
"""


def time_ours(mesh: Mesh, segments: np.ndarray, config: UnwrapConfig):
    """Seconds for segments -> cut -> packed UVs, and the result (its metrics not yet computed)."""
    t = time.perf_counter()
    snap = snap_segments(mesh, segments, name=f"{mesh.source}: artist seams")
    r = unwrap(mesh, snap.cut, config)
    return time.perf_counter() - t, r


def time_xatlas(mesh: Mesh):
    """Seconds for mesh -> xatlas's packed atlas, and (vmap, faces, uv, charts)."""
    import xatlas

    t = time.perf_counter()
    atlas = xatlas.Atlas()
    atlas.add_mesh(mesh.vertices.astype(np.float32), mesh.faces.astype(np.uint32))
    atlas.generate()
    vmap, faces, uv = atlas[0]
    seconds = time.perf_counter() - t
    aspect = np.array([atlas.width, atlas.height], np.float64) / max(atlas.width, atlas.height, 1)
    return seconds, (vmap.astype(np.int64), faces.astype(np.int64), uv.astype(np.float64), int(atlas.chart_count), aspect)


def atlas_fill(tri_uv: np.ndarray) -> float:
    """Share of the atlas square covered by charts: total UV area over the square on the
    atlas's longer side (a texture is square; the margin and each packer's gaps are the rest)."""
    from seamgpt.seam_extract.geometry import signed_uv_areas

    p = tri_uv.reshape(-1, 2)
    side = float((p.max(0) - p.min(0)).max())
    return float(np.abs(signed_uv_areas(tri_uv)).sum() / max(side, 1e-300) ** 2)


def in_memory_rows(mesh: Mesh, segments: np.ndarray, config: UnwrapConfig, repeat: int) -> tuple[dict, dict]:
    t_ours, t_xa = [], []
    r = out = None
    for _ in range(repeat):  # alternate, so that both see the same load on a shared machine
        s, r = time_ours(mesh, segments, config)
        t_ours.append(s)
        s, out = time_xatlas(mesh)
        t_xa.append(s)
    d = r.distortion  # measured here, outside the timer
    ours = {"seconds": min(t_ours), "stages": r.timings, "mean": d.mean, "median": d.median,
            "flipped_frac": d.flipped_frac, "charts": r.n_charts, "packer": r.packer, "fill": atlas_fill(r.uv[r.faces]),
            "extra_cuts": sum(v["cuts"] for v in r.extra_cuts.values() if isinstance(v, dict))}
    vmap, faces, uv, charts, aspect = out
    dx = distortion(mesh.vertices[vmap], faces, uv[faces])
    # xatlas hands back UVs divided by atlas width and height apiece: its fill is measured in texels
    xa = {"seconds": min(t_xa), "mean": dx.mean, "median": dx.median, "flipped_frac": dx.flipped_frac, "charts": charts,
          "fill": atlas_fill(uv[faces] * aspect)}
    return ours, xa


def blender_row(mesh: Mesh, segments: np.ndarray) -> dict | None:
    """Blender's Minimum Stretch on our charts (`--flattener blender`), where bpy is installed."""
    import importlib.util

    if importlib.util.find_spec("bpy") is None:
        return None
    from seamgpt.infer.backend.flatten import FlattenConfig

    s, r = time_ours(mesh, segments, UnwrapConfig(flatten=FlattenConfig(method="blender")))
    return {"seconds": s, "mean": r.distortion.mean, "flipped_frac": r.distortion.flipped_frac, "charts": r.n_charts}


def timed_against_xatlas(path: Path, ours_cmd: list[str], repeat: int, work: Path) -> tuple[float, float]:
    """Best-of-`repeat` wall seconds of `ours_cmd` and of XATLAS_SCRIPT on the mesh file `path`,
    each a process of its own, alternating (the same load for both), in the folder `work`."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    xa_cmd = [sys.executable, "-c", XATLAS_SCRIPT, str(path), str(work / "xatlas.glb")]
    t_ours, t_xa = [], []
    for _ in range(repeat):
        for cmd, acc in ((ours_cmd, t_ours), (xa_cmd, t_xa)):
            t = time.perf_counter()
            p = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True)
            acc.append(time.perf_counter() - t)
            if p.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd[:5])} ... exited {p.returncode}: {p.stderr.strip()[-500:]}")
    return min(t_ours), min(t_xa)


def process_rows(path: Path, mesh: Mesh, segments: np.ndarray, config_args: list[str], repeat: int, work: Path) -> tuple[dict, dict]:
    from seamgpt.seam_extract.segments import write_segments_ply

    seams = work / "seams.ply"
    write_segments_ply(seams, segments)
    ours_cmd = [sys.executable, "-m", "seamgpt", "infer", str(path), "--seams", str(seams), "--no-previews", "--no-html", "--overwrite",
                "-o", str(work / "ours.glb"), *config_args]
    t_ours, t_xa = timed_against_xatlas(path, ours_cmd, repeat, work)
    return {"seconds": t_ours}, {"seconds": t_xa}


def default_meshes(max_faces: int) -> list[Path]:
    """Meshes of ../shared/meshes with UVs and at most max_faces faces, by INVENTORY.csv order."""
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
                out.append((faces, SHARED / row["path"]))
    return [p for _, p in out]


def spread(items: list, k: int, key) -> list:
    """k items evenly spaced over the list sorted by key (a subset that keeps the size mix)."""
    if k <= 0 or k >= len(items):
        return items
    srt = sorted(items, key=key)
    idx = np.unique(np.round(np.linspace(0, len(srt) - 1, k)).astype(int))
    return [srt[i] for i in idx]


def summarise(ok: list[dict], rows: tuple[str, ...]) -> dict:
    s: dict = {"meshes": len(ok)}
    for row in rows:
        rs = [r for r in ok if row in r]
        if not rs:
            continue
        ratio = np.array([r[row]["ours"]["seconds"] / max(r[row]["xatlas"]["seconds"], 1e-9) for r in rs])
        s[row] = {
            "ratio_median": float(np.median(ratio)),
            "ratio_geomean": float(np.exp(np.log(ratio).mean())),
            "ratio_p90": float(np.quantile(ratio, 0.9)),
            "meshes_ours_not_slower": int((ratio <= 1).sum()),
            "total_seconds_ours": float(sum(r[row]["ours"]["seconds"] for r in rs)),
            "total_seconds_xatlas": float(sum(r[row]["xatlas"]["seconds"] for r in rs)),
        }
    mem = [r["in_memory"] for r in ok]
    s["charts"] = {
        "meshes_ours_fewer": int(sum(m["ours"]["charts"] < m["xatlas"]["charts"] for m in mem)),
        "median_ours": float(np.median([m["ours"]["charts"] for m in mem])),
        "median_xatlas": float(np.median([m["xatlas"]["charts"] for m in mem])),
    }
    s["distortion"] = {
        "mean_of_means_ours": float(np.mean([m["ours"]["mean"] for m in mem])),
        "mean_of_means_xatlas": float(np.mean([m["xatlas"]["mean"] for m in mem])),
        "median_of_means_ours": float(np.median([m["ours"]["mean"] for m in mem])),
        "median_of_means_xatlas": float(np.median([m["xatlas"]["mean"] for m in mem])),
        "meshes_ours_lower": int(sum(m["ours"]["mean"] < m["xatlas"]["mean"] for m in mem)),
        "max_flipped_frac_ours": float(max(m["ours"]["flipped_frac"] for m in mem)),
    }
    s["fill"] = {
        "median_ours": float(np.median([m["ours"]["fill"] for m in mem])),
        "median_xatlas": float(np.median([m["xatlas"]["fill"] for m in mem])),
        "meshes_ours_higher": int(sum(m["ours"]["fill"] > m["xatlas"]["fill"] for m in mem)),
    }
    return s


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshes", nargs="*", default=None, help="mesh files (default: ../shared/meshes, INVENTORY.csv)")
    ap.add_argument("--max-faces", type=int, default=20000)
    ap.add_argument("--limit", type=int, default=0, help="only this many meshes, evenly spread over the face counts")
    ap.add_argument("--repeat", type=int, default=3, help="in-memory row: best of N alternating runs per method")
    ap.add_argument("--process-repeat", type=int, default=1, help="process row: best of N alternating runs per method")
    ap.add_argument("--no-process", action="store_true", help="skip the process-to-process row")
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--flattener", default="slim", choices=("slim", "arap", "lscm"), help="our back end's flattener")
    ap.add_argument("--packer", default="skyline", choices=("skyline", "xatlas", "shelf"), help="our back end's packer")
    ap.add_argument("--json", "--out", dest="json", default=str(REPO / "bench" / "results" / "bench_unwrap.json"))
    args = ap.parse_args(argv)

    from seamgpt.infer.backend.flatten import FlattenConfig
    from seamgpt.infer.backend.pack import PackConfig
    from seamgpt.seam_extract.io import load_mesh
    from seamgpt.seam_extract.procedural import PROCEDURAL

    items: list[tuple[str, Path | None, Mesh]] = []
    if args.smoke:
        items = [(f"procedural:{k}", None, f()) for k, f in PROCEDURAL.items()]
        spot = SHARED / "fam" / "common3d" / "spot.obj"
        if spot.is_file():
            items.append(("fam/common3d/spot.obj", spot, load_mesh(spot)))
        args.repeat, args.process_repeat = 1, 1
    else:
        paths = [Path(p) for p in args.meshes] if args.meshes else default_meshes(args.max_faces)
        if not paths:
            print(f"no meshes: {SHARED}/INVENTORY.csv not found (set SEAMGPT_SHARED_MESHES) and no --meshes given")
            return 2
        for p in paths:
            try:
                m = load_mesh(p)
            except (ValueError, OSError) as exc:
                print(f"skip {p}: {exc}")
                continue
            if m.has_uv and 0 < m.n_faces <= args.max_faces:
                name = str(p.relative_to(SHARED)) if str(p).startswith(str(SHARED)) else str(p)
                items.append((name, p, m))
        items = spread(items, args.limit, key=lambda it: it[2].n_faces)
    config = UnwrapConfig(flatten=FlattenConfig(method=args.flattener), pack=PackConfig(packer=args.packer))
    config_args = ["--flattener", args.flattener, "--packer", args.packer]
    rows = ("in_memory",) if args.no_process else ("in_memory", "process")
    results = []
    with tempfile.TemporaryDirectory(prefix="bench_unwrap_") as tmp:
        for name, path, mesh in items:
            mesh.topology  # built once, as the loader's caller would have it
            rec: dict = {"mesh": name, "faces": mesh.n_faces, "islands": int(uv_islands(mesh).max()) + 1}
            try:
                seg = seam_segments(mesh)  # the seams: input to our back end, not timed
                ours, xa = in_memory_rows(mesh, seg, config, args.repeat)
                rec["in_memory"] = {"ours": ours, "xatlas": xa, "ratio": ours["seconds"] / max(xa["seconds"], 1e-9)}
                bl = blender_row(mesh, seg)
                if bl is not None:
                    rec["in_memory"]["blender_min_stretch"] = bl
                if "process" in rows and path is not None:
                    work = Path(tmp) / str(len(results))
                    work.mkdir()
                    po, px = process_rows(path.resolve(), mesh, seg, config_args, args.process_repeat, work)
                    rec["process"] = {"ours": po, "xatlas": px, "ratio": po["seconds"] / max(px["seconds"], 1e-9)}
            except Exception as exc:  # keep benchmarking the others, report the failure
                rec["error"] = f"{type(exc).__name__}: {exc}"
                print(f"{name}: {rec['error']}")
                results.append(rec)
                continue
            results.append(rec)
            im = rec["in_memory"]
            line = (f"{name:58.58s} F={mesh.n_faces:6d} | mem ours {im['ours']['seconds']:.3f}s xatlas "
                    f"{im['xatlas']['seconds']:.3f}s x{im['ratio']:.2f} | charts {im['ours']['charts']:4d}/"
                    f"{im['xatlas']['charts']:4d} | d {im['ours']['mean']:.4f}/{im['xatlas']['mean']:.4f} | fill "
                    f"{im['ours']['fill']:.2f}/{im['xatlas']['fill']:.2f}")
            if "process" in rec:
                pr = rec["process"]
                line += f" | proc {pr['ours']['seconds']:.2f}s/{pr['xatlas']['seconds']:.2f}s x{pr['ratio']:.2f}"
            print(line, flush=True)
    ok = [r for r in results if "error" not in r]
    summary = summarise(ok, rows) if ok else {}
    print(json.dumps(summary, indent=2))
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "machine": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(),
        "load_avg": os.getloadavg(), "repeat": args.repeat, "process_repeat": args.process_repeat,
        "flattener": args.flattener, "packer": args.packer, "config": config.to_dict(), "summary": summary, "results": results,
    }, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
