"""What a preference finetune buys, on a build split's meshes: each model's seams with one and the
same decoding (infer's default: on-mesh, greedy, segment beam 2), scored as `seamgpt pairs`
scores them (bound off: distortion, charts, seam length / sqrt(area), the cost), per mesh and
median, each model against the first per mesh.

    python bench/eval_preference.py --build BUILD --split val --ckpt train/weights/seamgpt-corpus.safetensors --ckpt runs/dpo
    python bench/eval_preference.py --smoke                       # a tiny untrained model on a procedural build, seconds

Writes bench/results/eval_preference.json (or --json): per model, per mesh rows and medians.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402


def score_model(records: list, ckpt: str, spec, *, beam: int | None = None) -> list[dict]:
    """Per record: the model's greedy on-mesh seams scored with the bound off."""
    import torch

    from seamgpt.infer.pairs import score_seams
    from seamgpt.seam_extract.mesh import Mesh
    from seamgpt.train.generate import generate_seams, preload_model

    torch.set_num_threads(1)
    model, _ = preload_model(ckpt, "cpu")
    rows = []
    for rec in records:
        mesh = Mesh(rec.vertices.astype(np.float64), rec.faces)
        t0 = time.perf_counter()
        seg, info = generate_seams(mesh, ckpt, model=model, on_mesh=True, beam=beam)
        sc = score_seams(mesh, seg, spec, name=rec.asset_id)
        rows.append({"asset_id": rec.asset_id, "faces": mesh.n_faces, "segments": info["n_segments"],
                     "seconds": time.perf_counter() - t0, **{k: sc[k] for k in ("cost", "distortion", "charts", "seam", "valid")}})
    return rows


def _smoke_setup() -> tuple[Path, list[str], str, int]:
    """A 12-asset demo build (in-process, no Ray) and two tiny untrained models, in a temp folder."""
    import tempfile

    import torch

    from seamgpt.pipeline.build import run_build
    from seamgpt.pipeline.demo import make_demo_assets
    from seamgpt.pipeline.index import build_index
    from seamgpt.pipeline.spec import load_spec
    from seamgpt.train.checkpoint import save_checkpoint
    from seamgpt.train.config import named_run_config
    from seamgpt.train.model import SeamGPT

    tmp = Path(tempfile.mkdtemp(prefix="seamgpt-evp-"))
    make_demo_assets(tmp / "assets", 12, seed=2)
    spec = tmp / "spec.toml"
    spec.write_text(f"name = 'smoke'\n[[sources]]\nkind = 'folder'\nroot = '{tmp / 'assets'}'\n")
    run_build(load_spec(spec), tmp / "build", use_ray=False, progress=False, log=lambda *a: None)
    build_index(tmp / "build", log=lambda *a: None)
    cfg = named_run_config("tiny")
    ckpts = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        save_checkpoint(tmp / f"run{seed}", step=0, config=cfg.to_dict(), model=SeamGPT(cfg.model))
        ckpts.append(str(tmp / f"run{seed}"))
    return tmp / "build", ckpts, "pretrain", 2


def _median(rows: list[dict], key: str) -> float | None:
    vals = [r[key] for r in rows if r[key] is not None and np.isfinite(r[key])]
    return float(np.median(vals)) if vals else None


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--build", type=Path, help="an indexed build")
    p.add_argument("--split", default="val")
    p.add_argument("--ckpt", action="append", default=[], help="a model (repeat; the first is the baseline)")
    p.add_argument("--limit", type=int, default=0, help="at most this many meshes, picked as seamgpt pairs picks (0: all)")
    p.add_argument("--max-faces", type=int, default=20000)
    p.add_argument("--beam", type=int, default=None, help="segment beam (default: infer's)")
    p.add_argument("--json", type=Path, default=REPO / "bench" / "results" / "eval_preference.json")
    p.add_argument("--smoke", action="store_true")
    args = p.parse_args(argv)
    from seamgpt.infer.pairs import PairSpec, select
    from seamgpt.train.data import read_records

    if args.smoke:
        args.build, args.ckpt, args.split, args.limit = _smoke_setup()
        args.json = args.json.with_name("eval_preference_smoke.json")
    if not args.build or not args.ckpt:
        p.error("--build and at least one --ckpt are needed (or --smoke)")
    spec = PairSpec(data=str(args.build), splits=(args.split,), limit=args.limit, max_faces=args.max_faces)
    records = [r for r in read_records(args.build, [a for _, a in select(spec)]) if len(r.faces) <= args.max_faces]
    print(f"{len(records)} meshes of {args.build} split {args.split}")
    out = {"build": str(args.build), "split": args.split, "meshes": len(records), "models": []}
    base = None
    for ckpt in args.ckpt:
        t0 = time.perf_counter()
        rows = score_model(records, ckpt, spec, beam=args.beam)
        res = {"ckpt": ckpt, "seconds": round(time.perf_counter() - t0, 1), "per_mesh": rows,
               "valid_frac": float(np.mean([r["valid"] for r in rows])) if rows else None}
        for k in ("cost", "distortion", "charts", "seam", "segments"):
            res[f"median_{k}"] = _median(rows, k)
        if base is None:
            base = rows
        else:
            for k in ("cost", "distortion", "charts"):
                ratios = [a[k] / b[k] for a, b in zip(rows, base) if b[k] and np.isfinite(a[k]) and np.isfinite(b[k])]
                res[f"median_{k}_ratio"] = float(np.median(ratios)) if ratios else None
            res["better_cost_frac"] = float(np.mean([a["cost"] < b["cost"] for a, b in zip(rows, base)]))
        out["models"].append(res)
        print(f"{ckpt}: median cost {res['median_cost']:.4f}, distortion {res['median_distortion']:.4f}, charts "
              f"{res['median_charts']:.0f}, seam {res['median_seam']:.3f}, segments {res['median_segments']:.0f}, valid "
              f"{res['valid_frac']:.2f}" + (f"; per mesh vs the first: cost {res['median_cost_ratio']:.3f}x, distortion "
                                            f"{res['median_distortion_ratio']:.3f}x, charts {res['median_charts_ratio']:.3f}x, "
                                            f"cheaper on {res['better_cost_frac']:.2f}" if "better_cost_frac" in res else "")
              + f" ({res['seconds']:.0f} s)", flush=True)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=1))
    print(f"wrote {args.json}")
    return out


if __name__ == "__main__":
    main()
