"""Generalisation (issue 9 item 4): a trained model on procedural shapes training never sees.

    python bench/eval_generalise.py --out /tmp/gen                                 # the shipped weights, 12 held-out shapes
    python bench/eval_generalise.py --ckpt runs/demo --out /tmp/gen                # a run's model
    python bench/eval_generalise.py --out /tmp/gen --max-distortion 0 --no-greedy  # the seams alone: the bound off
    python bench/eval_generalise.py --out /tmp/gen --max-distortion 0 --no-free --samples 1   # the greedy decode alone, on-mesh rows only
    python bench/eval_generalise.py --ckpt runs/small --out /tmp/gen --n 8 --no-greedy       # 8 shapes, beam only
    python bench/eval_generalise.py --write-only --out /tmp/gen                    # only the meshes
    python bench/eval_generalise.py --ckpt runs/demo --out /tmp/gen --free-only    # no on-mesh eval rows

The set is `seam_extract.procedural.generalisation_set`: mugs (handle cut around the tube where
it meets the body and along its inner side, body cut down the back), figures (limbs cut around
their joints and along their back / inner sides, head cut down the back), and cylinders and tori
beyond the training ranges with their cuts turned away from the training angle; new seeds. The
construction's own seams (the meshes carry their UVs) are the reference.

Reports:
- without on-mesh decoding (greedy, token-wise and with infer's segment beam, `--beam`): the
  fraction of generated endpoints within one bin of a quantised mesh vertex (target >= 0.9),
  over all endpoints of all meshes; and how the seams match the construction's, edge by edge
  (`train.generate.seam_edge_match`: precision over the generated segments, recall over the
  construction's), so that a model which writes few segments, all on vertices, shows as such;
- with on-mesh decoding: `seamgpt eval` rows for xatlas, the construction seams (`artist`) and
  the model through the same back end; per mesh whether the model's charts are valid (unwrapped,
  no flipped face), charts <= 3x the construction's islands, distortion <= 1.5x the artist row's.
Writes OUT/meshes/*.obj, OUT/eval/{results.csv,table.md} and bench/results/eval_generalise.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402


def write_set(out: Path, n: int, seed: int) -> list[tuple[str, Path, int]]:
    from seamgpt.pipeline.demo import write_obj
    from seamgpt.seam_extract.procedural import generalisation_set

    folder = out / "meshes"
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, mesh, islands in generalisation_set(n, seed):
        path = folder / f"{name}.obj"
        write_obj(path, mesh.vertices, mesh.faces, mesh.corner_uv)
        rows.append((name, path, islands))
    return rows


def _print_free(run: dict) -> None:
    print(f"free decoding, beam {run['beam']}: {run['endpoint_on_vertex_fraction']:.3f} of {run['endpoints']} endpoints "
          f"within one bin of a mesh vertex (target >= 0.9); {run['segments']} segments against the construction's "
          f"{run['reference_segments']}: precision {run['seam_precision']:.3f}, recall {run['seam_recall']:.3f} of its "
          f"edges; {run['seconds']:.0f} s")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ckpt", help="run folder or checkpoint of the model (default: the shipped weights)")
    p.add_argument("--max-distortion", type=float, default=None, metavar="TAU",
                   help="the back end's distortion bound for the on-mesh rows (0: off; default: the back end's)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--n", type=int, default=12)
    p.add_argument("--seed", type=int, default=1009)
    p.add_argument("--write-only", action="store_true")
    p.add_argument("--beam", type=int, default=None, help="segment beam of greedy decoding (default: infer's, 2)")
    p.add_argument("--no-greedy", action="store_true", help="free decoding with --beam only, not also token-wise")
    p.add_argument("--samples", type=int, default=None,
                   help="on-mesh rows: seam sets drawn per mesh, the cheapest atlas kept (default: infer's --samples; 1: the greedy decode)")
    p.add_argument("--min-chart-area", type=float, default=None, metavar="FRAC",
                   help="on-mesh rows: specks of the snapped seams joined below FRAC of the part's area (default: infer's; 0: kept)")
    p.add_argument("--free-only", action="store_true", help="free decoding only, no on-mesh eval rows")
    p.add_argument("--no-free", action="store_true", help="the on-mesh eval rows only, no free decoding")
    p.add_argument("--json", type=Path, default=REPO / "bench" / "results" / "eval_generalise.json")
    args = p.parse_args(argv)
    if not args.write_only and not args.ckpt:
        from seamgpt.infer.sources import model_checkpoint

        try:
            args.ckpt = model_checkpoint(None)
        except ValueError as exc:
            p.error(str(exc))
    if args.beam is not None and args.beam < 1:
        p.error(f"--beam must be >= 1, got {args.beam}")
    if args.samples is None:
        from seamgpt.infer.inference import InferOptions

        args.samples = InferOptions().samples
    if args.samples < 1:
        p.error(f"--samples must be >= 1, got {args.samples}")
    meshes = write_set(args.out, args.n, args.seed)
    print(f"wrote {len(meshes)} meshes to {args.out / 'meshes'}")
    if args.write_only:
        return
    from seamgpt.tokenizer import decode, fit_normalization, quantize, tokenize_mesh
    from seamgpt.train.generate import BEAM_DEFAULT, generate_seams, seam_edge_match

    args.beam = args.beam or BEAM_DEFAULT

    from seamgpt.infer.evaluate import EvalConfig, run_eval
    from seamgpt.seam_extract.io import load_mesh

    # each mesh read once, with its construction seams and quantised vertices in generate_seams' frame
    loaded = []
    for name, path, _ in meshes:
        mesh = load_mesh(path)
        vq = quantize(fit_normalization(mesh.vertices).apply(mesh.vertices))
        loaded.append((name, mesh, decode(tokenize_mesh(mesh).tokens), vq))
    free_runs = {}
    for beam in [] if args.no_free else sorted({args.beam} if args.no_greedy else {1, args.beam}):  # token-wise greedy, infer's beam
        free, t0 = [], time.perf_counter()
        for name, mesh, reference, vq in loaded:
            _, info = generate_seams(mesh, args.ckpt, on_mesh=False, beam=beam)
            frac = info["endpoint_on_vertex_fraction"]
            match = seam_edge_match(decode(np.asarray(info["tokens"])), reference, vq)
            free.append({"mesh": name, "segments": info["n_segments"], "ended": info["samples"][0]["ended"],
                         "endpoint_on_vertex_fraction": frac, "seconds": info["seconds"], "seam_match": match})
            print(f"{name:22s} free decoding, beam {beam}: {info['n_segments']:4d} segments "
                  f"(construction {match['reference']}), endpoints on a vertex {'-' if frac is None else f'{frac:.3f}'}, "
                  f"construction edges matched {match['matched']}", flush=True)
        n_end = sum(2 * r["segments"] for r in free if r["endpoint_on_vertex_fraction"] is not None)
        on_vertex = sum(2 * r["segments"] * r["endpoint_on_vertex_fraction"] for r in free
                        if r["endpoint_on_vertex_fraction"] is not None) / max(n_end, 1)
        hit = sum(r["seam_match"]["matched"] for r in free)
        free_runs[beam] = {"beam": beam, "endpoints": n_end, "endpoint_on_vertex_fraction": on_vertex,
                           "segments": sum(r["segments"] for r in free),
                           "reference_segments": sum(r["seam_match"]["reference"] for r in free),
                           "seam_precision": hit / max(1, sum(r["seam_match"]["generated"] for r in free)),
                           "seam_recall": hit / max(1, sum(r["seam_match"]["reference"] for r in free)),
                           "seconds": time.perf_counter() - t0, "per_mesh": free}

    if args.free_only:
        for run in free_runs.values():
            _print_free(run)
        return
    from seamgpt.infer.backend.unwrap import UnwrapConfig
    from seamgpt.infer.sources import ModelOptions

    unwrap = UnwrapConfig()
    if args.max_distortion is not None:
        unwrap = replace(unwrap, bound=replace(unwrap.bound, max_distortion=args.max_distortion))
    cfg = EvalConfig(methods=("xatlas", "artist", "model"), ckpt=args.ckpt, unwrap=unwrap,
                     generate=ModelOptions(on_mesh=True, beam=args.beam, n_samples=args.samples,
                                           **({} if args.min_chart_area is None else {"min_chart_area": args.min_chart_area})))
    rows = run_eval(args.out / "meshes", args.out / "eval", cfg)
    by = {(Path(r["mesh"]).stem, r["method"]): r for r in rows}  # eval names rows by file name
    per_mesh = []
    for name, _, islands in meshes:
        m, a, x = by.get((name, "model")), by.get((name, "artist")), by.get((name, "xatlas"))
        valid = m is not None and np.isfinite(m["mean"]) and m["flipped_frac"] == 0
        per_mesh.append({
            "mesh": name, "islands": islands, "model_valid": bool(valid),
            "model_charts": m["charts"] if m else None, "artist_charts": a["charts"] if a else None,
            "charts_ok": bool(m is not None and m["charts"] <= 3 * islands),
            "model_mean": m["mean"] if m else None, "artist_mean": a["mean"] if a else None,
            "xatlas_mean": x["mean"] if x else None,
            "distortion_ok": bool(m is not None and a is not None and m["mean"] <= 1.5 * a["mean"]),
            "model_seam_length": m["seam_length"] if m else None, "artist_seam_length": a["seam_length"] if a else None,
            "model_seam_precision": m["seam_precision"] if m else None, "model_seam_recall": m["seam_recall"] if m else None,
        })
    n = len(per_mesh)
    res = {
        "ckpt": str(args.ckpt), "meshes": n, "seed": args.seed, "max_distortion": unwrap.bound.max_distortion,
        "beam": args.beam, "samples": args.samples, "min_chart_area": cfg.generate.min_chart_area, "free_endpoint_on_vertex_fraction": free_runs[args.beam]["endpoint_on_vertex_fraction"] if free_runs else None,
        "free_decoding": list(free_runs.values()),
        "on_mesh_valid_frac": sum(r["model_valid"] for r in per_mesh) / max(n, 1),
        "on_mesh_charts_ok_frac": sum(r["charts_ok"] for r in per_mesh) / max(n, 1),
        "on_mesh_distortion_ok_frac": sum(r["distortion_ok"] for r in per_mesh) / max(n, 1),
        "per_mesh": per_mesh,
    }
    for key in ("model_mean", "artist_mean", "xatlas_mean", "model_charts", "artist_charts", "model_seam_length",
                "artist_seam_length", "model_seam_precision", "model_seam_recall"):
        vals = [r[key] for r in per_mesh if r[key] is not None]
        res[f"median_{key}"] = float(np.median(vals)) if vals else None
    for run in free_runs.values():
        _print_free(run)
    print(f"on-mesh: valid charts {res['on_mesh_valid_frac']:.2f}, charts <= 3x islands "
          f"{res['on_mesh_charts_ok_frac']:.2f}, distortion <= 1.5x construction seams "
          f"{res['on_mesh_distortion_ok_frac']:.2f} of {n} meshes; table: {args.out / 'eval' / 'table.md'}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(res, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
