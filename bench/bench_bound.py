"""Benchmark: the distortion bound (`--seams auto`, artist seams with the bound) beside xatlas,
in the same run, per mesh and median.

    python bench/bench_bound.py --smoke                    # CPU smoke run: procedural meshes, seconds
    python bench/bench_bound.py --set fam                  # the 13 FAM meshes as `seamgpt eval` loads them
    python bench/bench_bound.py --set artist               # the shared artist meshes of at most 20K faces
    python bench/bench_bound.py --set fam --no-process     # in-memory timings only (no subprocesses)
    python bench/bench_bound.py --set fam --tau 0.1,0.15,0.2 --no-process   # the sweep that chose the default
    python bench/bench_bound.py --set artist --no-process --partial-shrink 0 --merge-rounds 8   # the merge rule before shorter joins
    python bench/bench_bound.py --scale                    # auto on a FAM mesh subdivided to 200K, 500K, 1M faces
    python bench/bench_bound.py --set fam --ckpt RUN       # adds the model's seams with the bound
    python bench/bench_bound.py --table bench/results/bench_bound.json   # the markdown tables of a run

Rows per mesh (each measured on the atlas as written, `infer.backend.metrics.atlas_metrics`):

* **xatlas**: xatlas alone (`Atlas.generate`), its charts and its own packing.
* **auto**: `--seams auto`: sharp edges as proposals, then split to the bound and merge back.
* **artist**: the mesh's own seams (snapped as segments) with the bound; charts against the
  artist's UV islands (target: at most 1.5x).
* **model** (with `--ckpt`): the model's seams with the bound, and against auto: charts and seam
  length at the same tau.

Validity of every atlas of ours: no face folded or collapsed as written (float32), and no two
packed charts overlapping (chart bounding boxes, then a raster test of any pair whose boxes
meet). Packing: auto's charts packed by our skyline and by xatlas's packer, the same charts, in
the same run (packing efficiency: UV area over the UVs' bounding rectangle).
Timings: in memory (mesh loaded -> packed UVs; ours includes the seam source) and, unless
`--no-process`, process to process: `seamgpt infer MESH --seams auto --no-previews --no-html`
against a minimal xatlas script with the same loader and GLB writer, alternating, best of
`--repeat`; ratios ours / xatlas. Writes bench/results/bench_bound.json (`--json`); each mesh's
row is also kept in JSON.partial.jsonl as it finishes, so that `--resume` after a run that died
runs only the meshes it had not finished (bench/journal.py).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from seamgpt.infer.backend.bound import BoundConfig  # noqa: E402
from seamgpt.infer.backend.unwrap import UnwrapConfig, written_areas  # noqa: E402
from seamgpt.seam_extract.mesh import Mesh  # noqa: E402

sys.path.insert(0, str(REPO / "bench"))
from bench_unwrap import SHARED, timed_against_xatlas  # noqa: E402  (the same meshes and xatlas process as bench_unwrap)
from journal import Journal  # noqa: E402



def overlapping_charts(uv: np.ndarray, faces: np.ndarray, chart: np.ndarray, size: int = 1024) -> int:
    """Pairs of packed charts that overlap: bounding boxes first, then a raster test (at `size`
    pixels, faces shrunk by half a pixel) of the pairs whose boxes meet."""
    tri = uv[faces]
    n_c = int(chart.max()) + 1
    lo = np.full((n_c, 2), np.inf)
    hi = np.full((n_c, 2), -np.inf)
    np.minimum.at(lo, chart, tri.min(1))
    np.maximum.at(hi, chart, tri.max(1))
    order = np.argsort(lo[:, 0])
    pairs = []
    for k, i in enumerate(order.tolist()):
        for j in order[k + 1:].tolist():
            if lo[j, 0] >= hi[i, 0]:
                break
            if lo[j, 1] < hi[i, 1] and lo[i, 1] < hi[j, 1]:
                pairs.append((i, j))
    if not pairs:
        return 0
    from PIL import Image, ImageDraw

    def mask(c):
        img = Image.new("1", (size, size), 0)
        d = ImageDraw.Draw(img)
        for t in tri[chart == c] * (size - 1):
            cen = t.mean(0)
            t = cen + (t - cen) * np.maximum(0.0, 1 - 0.5 / max(np.linalg.norm(t - cen, axis=1).max(), 1e-9))
            d.polygon([tuple(p) for p in t], fill=1)
        return np.asarray(img, bool)

    cache: dict = {}
    bad = 0
    for i, j in pairs:
        a = cache.setdefault(i, mask(i))
        b = cache.setdefault(j, mask(j))
        bad += int((a & b).any())
    return bad


def pack_both(r) -> dict:
    """Packing efficiency of the same charts (those of result r) by our skyline and by xatlas's
    packer, at the same margin."""
    from seamgpt.infer.backend.metrics import packing_efficiency
    from seamgpt.infer.backend.pack import PackConfig, pack_charts

    uvs, faces = [], []
    for c in range(r.n_charts):
        f = r.faces[r.chart == c]
        used, local = np.unique(f, return_inverse=True)
        uvs.append(r.uv[used])
        faces.append(local.reshape(-1, 3))
    out = {}
    for packer in ("skyline", "xatlas"):
        t = time.perf_counter()
        packed, used = pack_charts(None, uvs, faces, PackConfig(packer=packer))
        out[packer] = {"packing": packing_efficiency(np.concatenate([p[f] for p, f in zip(packed, faces)])),
                       "seconds": time.perf_counter() - t, "packer_used": used}
    return out


def xatlas_row(mesh: Mesh) -> dict:
    from seamgpt.infer.eval_methods import run_xatlas

    t = time.perf_counter()
    r, seams = run_xatlas(mesh)
    sec = time.perf_counter() - t
    return {"seconds": sec, **r["metrics"], "seam_length": r["seam_length"]}


def ours_row(mesh: Mesh, source: str, config: UnwrapConfig, ckpt: str | None = None) -> tuple[dict, object]:
    """Our atlas of one seam source; the model decodes as `seamgpt infer --seams model --on-mesh`
    does (its seam sets, the cheapest atlas kept)."""
    from seamgpt.infer.inference import InferOptions, seams_and_atlas

    t = time.perf_counter()
    cfg = replace(InferOptions(on_mesh=True, ckpt=ckpt).config(source), unwrap=config)
    s, r = seams_and_atlas(mesh, source, cfg)
    sec = time.perf_counter() - t
    mt = r.metrics
    valid_fold = bool((written_areas(r.uv, r.faces) > 0).all())
    overlaps = overlapping_charts(r.uv, r.faces, r.chart)
    return {"seconds": sec, **mt, "seam_length": r.seam_length, "valid": valid_fold and overlaps == 0,
            "overlaps": overlaps, "merges": r.bound.get("merges", 0), "stages": r.timings}, r


def process_times(path: Path, tau: float, repeat: int, work: Path) -> tuple[float, float]:
    ours = [sys.executable, "-m", "seamgpt", "infer", str(path), "--seams", "auto", "--no-previews", "--no-html", "--overwrite",
            "--max-distortion", str(tau), "-o", str(work / "ours.glb")]
    return timed_against_xatlas(path, ours, repeat, work)


def mesh_list(which: str, max_faces: int) -> list[tuple[str, Path]]:
    if which == "fam":
        from seamgpt.infer.evaluate import benchmark_meshes

        return benchmark_meshes(SHARED / "fam")
    out = []
    with (SHARED / "INVENTORY.csv").open(newline="") as fh:
        for row in csv.DictReader(fh):
            if row["path"].startswith("artist/") and row["n_faces"].isdigit() and int(row["n_faces"]) <= max_faces:
                out.append((row["path"][len("artist/"):], SHARED / row["path"]))
    return out


def smoke_meshes() -> list[tuple[str, Mesh]]:
    from seamgpt.seam_extract.procedural import HELD_OUT, PROCEDURAL

    return [(k, f()) for k, f in {**PROCEDURAL, **HELD_OUT}.items()]


def med(rows: list[dict], key: str) -> float:
    v = [float(r[key]) for r in rows if r.get(key) is not None and np.isfinite(float(r[key]))]
    return float(np.median(v)) if v else float("nan")


def run_set(meshes, tau: float, args, work: Path, log=print, journal=None, label: str = "") -> dict:
    """Every mesh's row at `tau`; with `journal` (bench/journal.py) each row is kept in it as it is
    done, under `label|tau|mesh`, and rows already there are not run again."""
    from seamgpt.seam_extract.io import load_mesh
    from seamgpt.seam_extract.seams import uv_islands

    shrink = {} if args.partial_shrink is None else {"partial_shrink": args.partial_shrink}
    rounds = {} if args.merge_rounds is None else {"merge_rounds": args.merge_rounds}
    config = UnwrapConfig(bound=BoundConfig(max_distortion=tau, partial_merge=args.partial_merge, **shrink, **rounds))
    journal = journal or Journal(None)
    rows = []
    for i, (name, src) in enumerate(meshes, 1):
        if (kept := journal.get(f"{label}|{tau}|{name}")) is not None:
            rows.append(kept)
            log(f"[{i}/{len(meshes)}] {name[:40]:40s} kept from the journal")
            continue
        mesh = src if isinstance(src, Mesh) else load_mesh(src)
        if mesh.n_faces == 0:
            continue
        row = {"mesh": name, "faces": mesh.n_faces}
        try:
            row["xatlas"] = xatlas_row(mesh)
        except Exception as exc:  # a baseline failing is a row, not a stop
            row["xatlas_error"] = f"{type(exc).__name__}: {exc}"
        try:
            row["auto"], r = ours_row(mesh, "auto", config)
            if args.pack:
                row["pack"] = pack_both(r)
        except Exception as exc:
            row["auto_error"] = f"{type(exc).__name__}: {exc}"
        if mesh.has_uv and not args.no_artist:
            try:
                row["artist"], _ = ours_row(mesh, "artist", config)
                row["artist"]["islands"] = int(uv_islands(mesh).max()) + 1
            except Exception as exc:
                row["artist_error"] = f"{type(exc).__name__}: {exc}"
        if args.ckpt:
            try:
                row["model"], _ = ours_row(mesh, "model", config, ckpt=args.ckpt)
            except Exception as exc:
                row["model_error"] = f"{type(exc).__name__}: {exc}"
        if not args.no_process and not isinstance(src, Mesh):
            try:
                row["process"] = dict(zip(("ours", "xatlas"), process_times(src, tau, args.repeat, work)))
            except Exception as exc:
                row["process_error"] = str(exc)
        rows.append(journal.add(f"{label}|{tau}|{name}", row))
        a, x = row.get("auto", {}), row.get("xatlas", {})
        line = (f"[{i}/{len(meshes)}] {name[:40]:40s} {mesh.n_faces:7d} | auto {a.get('charts', '-'):>5} ch "
                f"{a.get('mean', float('nan')):.3f} worst {a.get('worst_chart', float('nan')):.3f} "
                f"{a.get('seconds', float('nan')):.2f}s {'ok' if a.get('valid') else 'INVALID'} | xatlas "
                f"{x.get('charts', '-'):>5} ch {x.get('mean', float('nan')):.3f} {x.get('seconds', float('nan')):.2f}s")
        if "artist" in row:
            ar = row["artist"]
            line += f" | artist {ar['charts']} ch / {ar['islands']} isl {ar['mean']:.3f}"
        if "model" in row:
            mo = row["model"]
            line += f" | model {mo['charts']} ch {mo['mean']:.3f} {mo['seconds']:.1f}s {'ok' if mo.get('valid') else 'INVALID'}"
        if "process" in row:
            line += f" | process {row['process']['ours']:.2f}/{row['process']['xatlas']:.2f}s"
        for k in ("xatlas_error", "auto_error", "artist_error", "model_error", "process_error"):
            if k in row:
                line += f" | {k}: {row[k][:120]}"
        log(line)
    return {"tau": tau, "rows": rows, "summary": summarise(rows)}


def summarise(rows: list[dict]) -> dict:
    both = [r for r in rows if "auto" in r and "xatlas" in r]
    au = [r["auto"] for r in both]
    xa = [r["xatlas"] for r in both]
    s = {"meshes": len(both), "auto": {k: med(au, k) for k in ("mean", "worst_chart", "angular", "area", "charts", "seam_length",
                                                                  "packing", "seconds")},
         "xatlas": {k: med(xa, k) for k in ("mean", "worst_chart", "angular", "area", "charts", "seam_length", "packing", "seconds")},
         "auto_valid": int(sum(bool(a.get("valid")) for a in au)),
         "auto_charts_over_xatlas": med([{"v": a["charts"] / max(x["charts"], 1)} for a, x in zip(au, xa)], "v"),
         "auto_seconds_over_xatlas": med([{"v": a["seconds"] / max(x["seconds"], 1e-9)} for a, x in zip(au, xa)], "v")}
    pr = [r["process"] for r in rows if "process" in r]
    if pr:
        s["process"] = {"meshes": len(pr), "ours": med(pr, "ours"), "xatlas": med(pr, "xatlas"),
                        "ratio": med([{"v": p["ours"] / p["xatlas"]} for p in pr], "v")}
    ar = [r for r in rows if "artist" in r and "xatlas" in r]
    if ar:
        s["artist"] = {"meshes": len(ar), "mean": med([r["artist"] for r in ar], "mean"),
                       "xatlas_mean": med([r["xatlas"] for r in ar], "mean"),
                       "charts_over_islands": med([{"v": r["artist"]["charts"] / r["artist"]["islands"]} for r in ar], "v"),
                       "charts_over_islands_max": float(max(r["artist"]["charts"] / r["artist"]["islands"] for r in ar)),
                       "lower_than_xatlas": int(sum(r["artist"]["mean"] <= r["xatlas"]["mean"] for r in ar)),
                       "valid": int(sum(bool(r["artist"].get("valid")) for r in ar))}
    pk = [r["pack"] for r in rows if "pack" in r]
    if pk:
        s["packing"] = {"skyline": med([p["skyline"] for p in pk], "packing"), "xatlas": med([p["xatlas"] for p in pk], "packing"),
                        "skyline_at_least_xatlas": int(sum(p["skyline"]["packing"] >= p["xatlas"]["packing"] - 1e-9 for p in pk)),
                        "meshes": len(pk)}
    mo = [r for r in rows if "model" in r and "auto" in r and "xatlas" in r]
    if mo:
        ratio = lambda a, b, k: med([{"v": _ratio(r[a][k], r[b][k])} for r in mo], "v")  # noqa: E731
        s["model"] = {"meshes": len(mo), "mean": med([r["model"] for r in mo], "mean"),
                      "charts": med([r["model"] for r in mo], "charts"),
                      "valid": int(sum(bool(r["model"].get("valid")) for r in mo)),
                      "charts_over_xatlas": ratio("model", "xatlas", "charts"), "mean_over_xatlas": ratio("model", "xatlas", "mean"),
                      "lower_than_xatlas": int(sum(r["model"]["mean"] <= r["xatlas"]["mean"] for r in mo)),
                      "charts_over_auto": ratio("model", "auto", "charts"),
                      "seam_over_auto": ratio("model", "auto", "seam_length"),
                      "fewer_charts_than_auto": int(sum(r["model"]["charts"] < r["auto"]["charts"] for r in mo)),
                      "more_charts_than_auto": int(sum(r["model"]["charts"] > r["auto"]["charts"] for r in mo))}
    return s


def _ratio(a: float, b: float) -> float:
    """a / b per mesh; 1 where both are 0 (no seam either way), NaN (left out of the median) where only b is."""
    if b == 0:
        return 1.0 if a == 0 else float("nan")
    return a / b


def subdivided(mesh: Mesh, faces: int) -> Mesh:
    """`mesh` simplified to faces / 4^k, then midpoint-subdivided k times to about `faces`."""
    import trimesh

    from seamgpt.seam_extract.remesh.shape import simplify_shape

    k = int(np.ceil(np.log(faces / mesh.n_faces) / np.log(4))) if faces > mesh.n_faces else 0
    base = simplify_shape(mesh, int(round(faces / 4 ** k))) if k else mesh
    v, f = base.vertices, base.faces
    for _ in range(k):
        v, f = trimesh.remesh.subdivide(v, f)
    return Mesh(v, f, source=f"{mesh.source} -> {len(f)} faces")


def run_scale(args, log=print) -> dict:
    from seamgpt.seam_extract.io import load_mesh

    base = load_mesh(SHARED / "fam" / "libigl" / "armadillo.obj")
    config = UnwrapConfig(bound=BoundConfig(max_distortion=args.tau_default))
    rows = []
    for n in args.scale_faces:
        m = subdivided(base, n)
        row = {"faces": m.n_faces}
        try:
            row["auto"], _ = ours_row(m, "auto", config)
        except Exception as exc:
            row["auto_error"] = f"{type(exc).__name__}: {exc}"
        rows.append(row)
        a = row.get("auto", {})
        log(f"armadillo subdivided {m.n_faces:8d} faces: auto {a.get('seconds', float('nan')):.1f} s, {a.get('charts')} charts, "
            f"mean {a.get('mean', float('nan')):.3f}, worst {a.get('worst_chart', float('nan')):.3f}, valid {a.get('valid')} "
            f"{row.get('auto_error', '')}")
    ok = [r for r in rows if "auto" in r]
    if len(ok) >= 2:
        x = np.log([r["faces"] for r in ok])
        y = np.log([r["auto"]["seconds"] for r in ok])
        exponent = float(np.polyfit(x, y, 1)[0])
        log(f"time ~ faces^{exponent:.2f}")
    else:
        exponent = float("nan")
    return {"rows": rows, "exponent": exponent}


def _f(x, fmt="{:.3f}"):
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else fmt.format(x)


def tables(path: str) -> str:
    """Markdown: per mesh and medians of a run's JSON (the first tau of each set)."""
    d = json.loads(Path(path).read_text())
    out = []
    for which in ("fam", "artist"):
        if which not in d:
            continue
        res = d[which][0]
        out.append(f"{which} (tau {res['tau']}):\n")
        out.append("| mesh | faces | auto charts | xatlas charts | auto dist. | xatlas dist. | auto worst chart | valid | "
                   "in memory auto / xatlas s | process auto / xatlas s |")
        out.append("|---" * 10 + "|")
        for r in res["rows"]:
            a, x, p = r.get("auto", {}), r.get("xatlas", {}), r.get("process", {})
            out.append(f"| {r['mesh']} | {r['faces']} | {a.get('charts', '-')} | {x.get('charts', '-')} | {_f(a.get('mean'))} | "
                       f"{_f(x.get('mean'))} | {_f(a.get('worst_chart'))} | {'yes' if a.get('valid') else 'NO'} | "
                       f"{_f(a.get('seconds'), '{:.2f}')} / {_f(x.get('seconds'), '{:.2f}')} | "
                       f"{_f(p.get('ours'), '{:.2f}')} / {_f(p.get('xatlas'), '{:.2f}')} |")
        s = res["summary"]
        pr = s.get("process", {})
        out.append(f"| **median** ({s['meshes']}) | | **{s['auto']['charts']:.0f}** | {s['xatlas']['charts']:.0f} | "
                   f"**{s['auto']['mean']:.3f}** | {s['xatlas']['mean']:.3f} | {s['auto']['worst_chart']:.3f} | "
                   f"{s['auto_valid']}/{s['meshes']} | {s['auto']['seconds']:.2f} / {s['xatlas']['seconds']:.2f} "
                   f"(ratio {s['auto_seconds_over_xatlas']:.2f}) | "
                   + (f"{pr['ours']:.2f} / {pr['xatlas']:.2f} (ratio {pr['ratio']:.2f}) |" if pr else "- |"))
        out.append(f"\nper-mesh ratio auto / xatlas charts: median {s['auto_charts_over_xatlas']:.3f}")
        if "artist" in s:
            a = s["artist"]
            out.append(f"artist seams with the bound ({a['meshes']} meshes): median distortion {a['mean']:.3f} (xatlas "
                       f"{a['xatlas_mean']:.3f}, lower on {a['lower_than_xatlas']}), charts / artist islands median "
                       f"{a['charts_over_islands']:.2f} (max {a['charts_over_islands_max']:.2f}), valid {a['valid']}/{a['meshes']}")
        if "packing" in s:
            k = s["packing"]
            out.append(f"packing efficiency of auto's charts: skyline {k['skyline']:.3f}, xatlas's packer {k['xatlas']:.3f} "
                       f"(skyline at least as tight on {k['skyline_at_least_xatlas']} of {k['meshes']}); "
                       f"the atlas written (best of both): {s['auto']['packing']:.3f}, xatlas's own atlas {s['xatlas']['packing']:.3f}")
        out.append("")
    if "scale" in d:
        out.append("| faces | auto s | charts | distortion | worst chart | valid |")
        out.append("|---" * 6 + "|")
        for r in d["scale"]["rows"]:
            a = r.get("auto", {})
            out.append(f"| {r['faces']} | {_f(a.get('seconds'), '{:.1f}')} | {a.get('charts', '-')} | {_f(a.get('mean'))} | "
                       f"{_f(a.get('worst_chart'))} | {a.get('valid', r.get('auto_error', '-'))} |")
        out.append(f"\ntime ~ faces^{d['scale']['exponent']:.2f}")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--set", choices=("fam", "artist", "both"), default="both")
    ap.add_argument("--tau", default=None, help="comma list of bounds (default: the shipped default)")
    ap.add_argument("--max-faces", type=int, default=20000, help="artist set: meshes up to this many faces")
    ap.add_argument("--limit", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--no-process", action="store_true")
    ap.add_argument("--no-artist", action="store_true")
    ap.add_argument("--no-pack", dest="pack", action="store_false")
    ap.add_argument("--no-partial-merge", dest="partial_merge", action="store_false",
                    help="in-memory rows: merges along whole shared seams only (BoundConfig.partial_merge off)")
    ap.add_argument("--partial-shrink", type=int, default=None, metavar="N",
                    help="in-memory rows: retries on shorter joins (BoundConfig.partial_shrink; 0: the rule before)")
    ap.add_argument("--merge-rounds", type=int, default=None, metavar="N", help="in-memory rows: BoundConfig.merge_rounds")
    ap.add_argument("--ckpt", default=None)
    ap.add_argument("--scale", action="store_true", help="auto at 200K, 500K and 1M faces (subdivided armadillo)")
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--json", default=str(REPO / "bench" / "results" / "bench_bound.json"))
    ap.add_argument("--resume", action="store_true",
                    help="keep the rows already in the JSON's .partial.jsonl journal (a run that died loses no finished mesh)")
    ap.add_argument("--table", default=None, metavar="JSON", help="print the markdown tables of a run's JSON and stop")
    args = ap.parse_args(argv)
    if args.table:
        print(tables(args.table))
        return 0
    args.tau_default = BoundConfig().max_distortion
    taus = [float(t) for t in args.tau.split(",")] if args.tau else [args.tau_default]
    out = {"date": time.strftime("%Y-%m-%d %H:%M"), "machine": platform.node(), "load": os.getloadavg(),
           "command": " ".join([Path(sys.argv[0]).name] + (argv or sys.argv[1:]))}
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        if args.smoke:
            args.no_process = True
            out["smoke"] = run_set(smoke_meshes(), taus[0], args, work)
            print(json.dumps(out["smoke"]["summary"], indent=1))
        elif args.scale:
            args.scale_faces = (200_000, 500_000, 1_000_000)
            out["scale"] = run_scale(args)
        else:
            if not (SHARED / "INVENTORY.csv").is_file():
                print(f"no meshes at {SHARED}: run with --smoke")
                return 2
            sets = ("fam", "artist") if args.set == "both" else (args.set,)
            journal = Journal(Path(args.json), resume=args.resume)
            for which in sets:
                meshes = mesh_list(which, args.max_faces)
                if args.limit:
                    meshes = meshes[: args.limit]
                for tau in taus:
                    print(f"== {which}: {len(meshes)} meshes, tau {tau}")
                    res = run_set(meshes, tau, args, work, journal=journal, label=which)
                    out.setdefault(which, []).append(res)
                    print(json.dumps(res["summary"], indent=1))
    out["load_after"] = os.getloadavg()
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=1, default=float))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
