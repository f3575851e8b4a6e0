"""Seams on repositories the model never saw: a corpus build's test split, the model's seams
through our back end beside xatlas and the artist's own seams, with the distortion bound off and on.

    python bench/eval_corpus.py --smoke                                               # procedural, seconds
    python bench/eval_corpus.py --build seamgpt_out/corpus_data --per-repository 3   # the shipped weights, test split
    python bench/eval_corpus.py --build seamgpt_out/corpus_data --ckpt runs/base --name procedural-only --out seamgpt_out/evb

Per test mesh (the original file of every accepted asset of `--split`, at most `--max-faces`):
xatlas alone; the artist's seams through our back end; `auto` (bound on only: with the bound off
it is the disk guarantee alone); and the model's seams (on-mesh, the default decoding of
`seamgpt infer`: its seam sets, `--samples`), generated once and unwrapped with the bound off
(`--max-distortion 0`) and on (`--tau`, default the back end's), each row keeping the cheapest
atlas of its own config as infer does (`infer.judge`; the "model cut" row is the set the
bound-on row kept). Every row: mean distortion (the paper's), charts, seam length,
and seam precision / recall / F1 against the artist's seams, edge by edge (`infer.backend.seam_match`; the
atlas's seams, what a user gets), and for the model also its own snapped cut before the back end.
Printed and written to JSON: per mesh, and the median over meshes of each figure with the
ratios to xatlas per mesh (never the mean alone). The targets of issue 21 are checked on the
medians: bound off, distortion <= 2x xatlas's and seam F1 >= 0.25; bound on, distortion <=
xatlas's with <= 1/3 of its charts.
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
sys.path.insert(0, str(REPO / "bench"))

import numpy as np  # noqa: E402
from journal import Journal  # noqa: E402  (bench/journal.py)


def split_meshes(build: Path, split: str, max_faces: int, per_repository: int = 0) -> list[tuple[str, str, int]]:
    """(name, path, faces) of the accepted assets of `split`, smallest first; `per_repository`:
    at most that many of each repository, the first by a stable hash of the asset id (so that a
    repository with many meshes does not make the set its own)."""
    from seamgpt.pipeline.index import connect_ro

    con = connect_ro(build)
    try:
        rows = con.execute(
            "SELECT name, path, faces FROM (SELECT coalesce(a.repository, s.source) || ':' || s.source_uid AS name, s.path, "
            "s.n_faces_orig AS faces, s.asset_id, row_number() OVER (PARTITION BY coalesce(a.repository, s.asset_id) "
            "ORDER BY sha256(s.asset_id)) AS k FROM splits sp JOIN samples s USING (asset_id) JOIN assets a USING (asset_id) "
            "WHERE sp.split = ? AND (? = 0 OR s.n_faces_orig <= ?)) WHERE ? = 0 OR k <= ? ORDER BY faces, asset_id",
            [split, max_faces, max_faces, per_repository, per_repository]).fetchall()
    finally:
        con.close()
    out = []
    for name, path, faces in rows:
        if name.startswith("https://github.com/") or ":https://github.com/" in name:
            name = name.split("/blob/", 1)[0].split(":https://github.com/")[0] + "/" + name.split("/blob/", 1)[1].split("/", 1)[1]
        out.append((name, path, int(faces)))
    return out


def _score(mesh, seams, reference) -> dict:
    from seamgpt.infer.backend.seam_match import seam_edge_scores

    s = seam_edge_scores(mesh, seams, reference)
    return {k: s[k] for k in ("precision", "recall", "f1")}


def _ours(mesh, cut, cfg, reference, given=None) -> dict:
    from seamgpt.infer.eval_methods import run_ours

    return _row(mesh, run_ours(mesh, cut, cfg, given=given), reference)


def _row(mesh, r: dict, reference) -> dict:
    return {"mean": r["stats"].mean, "charts": r["charts"], "seam_length": r["seam_length"], "seconds": r["seconds"],
            "worst_chart": r["metrics"]["worst_chart"], "folded_frac": r["metrics"]["folded_frac"],
            **_score(mesh, r["result"].seams, reference)}


def evaluate(meshes, ckpt, tau: float, log=print, gen_kwargs=None, journal=None) -> list[dict]:
    """Every mesh's record; with `journal` (bench/journal.py), each record is kept in it as it
    is done and meshes already there are not run again (a crash in native code loses no
    finished mesh)."""
    from seamgpt.infer.backend.bound import BoundConfig
    from seamgpt.infer.backend.unwrap import UnwrapConfig
    from seamgpt.infer.eval_methods import ours_row, run_xatlas
    from seamgpt.infer.judge import keep_cheapest, keep_nearest_r, model_candidates
    from seamgpt.infer.sources import ModelOptions, seams_for
    from seamgpt.seam_extract.io import load_mesh
    from seamgpt.seam_extract.seams import seam_edge_mask, uv_islands
    from seamgpt.train.checkpoint import load_model

    model, _ = load_model(Path(ckpt))
    gen = {"on_mesh": True, "model": model, "threads": 2, **(gen_kwargs or {})}
    extra = {k: gen.pop(k) for k in ("model", "threads")}
    options = ModelOptions.from_mapping(gen)
    on = UnwrapConfig(bound=BoundConfig(max_distortion=tau))
    off = replace(on, bound=replace(on.bound, max_distortion=0.0))
    journal = journal or Journal(None)
    out = []
    for i, (name, path, faces) in enumerate(meshes, 1):
        if (kept_rec := journal.get(name)) is not None:
            out.append(kept_rec)
            continue
        t0 = time.perf_counter()
        rec = {"mesh": name, "faces": faces}
        try:
            mesh = load_mesh(path)
            ref = seam_edge_mask(mesh)
            rec["artist_islands"] = int(uv_islands(mesh).max()) + 1
            xa, xseams = run_xatlas(mesh)
            rec["xatlas"] = {"mean": xa["stats"].mean, "charts": xa["charts"], "seam_length": xa["seam_length"],
                             "seconds": xa["seconds"], **_score(mesh, xseams, ref)}
            art = seams_for(mesh, "artist")
            rec["artist_off"] = _ours(mesh, art.cut, off, ref)
            rec["artist_on"] = _ours(mesh, art.cut, on, ref)
            au = seams_for(mesh, "auto")
            rec["auto_on"] = _ours(mesh, au.cut, on, ref, given=au.given)
            tg = time.perf_counter()
            cands = model_candidates(mesh, None, options, name=name, **extra)  # drawn once for both rows
            rec["model_generate_s"] = time.perf_counter() - tg
            if options.by_atlas:
                # each row keeps the cheapest atlas of its own back-end config, as `seamgpt infer
                # --samples N` does (infer.judge)
                for key, cfg in (("model_off", off), ("model_on", on)):
                    t = time.perf_counter()
                    kept, r = keep_cheapest(mesh, cands, cfg, name=name)
                    rec[key] = _row(mesh, ours_row(r, time.perf_counter() - t), ref)
                    rec[key].update(chosen=kept.info["chosen"], costs=[sc["cost"] for sc in kept.info["selection"]])
            else:  # one set, or --select r: the set nearest R, for both rows
                kept = keep_nearest_r(mesh, cands, name=name)
                rec["model_off"] = _ours(mesh, kept.cut, off, ref)
                rec["model_on"] = _ours(mesh, kept.cut, on, ref)
            rec["model_tokens"] = int(kept.info["n_tokens"])
            rec["model_cut"] = _score(mesh, kept.cut, ref)  # with several sets, the one the bound-on row kept
        except Exception as exc:  # one mesh failing must not end the benchmark; it is reported
            rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["seconds"] = time.perf_counter() - t0
        out.append(journal.add(name, rec))
        if "error" in rec:
            log(f"[{i}/{len(meshes)}] {name}: ERROR {rec['error']}")
        else:
            log(f"[{i}/{len(meshes)}] {name} ({faces} faces): xatlas {rec['xatlas']['mean']:.3f}/{rec['xatlas']['charts']} ch | "
                f"artist {rec['artist_off']['mean']:.3f} | model off {rec['model_off']['mean']:.3f}/{rec['model_off']['charts']} ch "
                f"F1 {rec['model_off']['f1'] or 0:.3f} | model on {rec['model_on']['mean']:.3f}/{rec['model_on']['charts']} ch | "
                f"auto {rec['auto_on']['mean']:.3f}/{rec['auto_on']['charts']} ch | {rec['seconds']:.0f} s", flush=True)
    return out


ROWS = (("xatlas", "xatlas"), ("artist seams, bound off", "artist_off"), ("artist seams, bound on", "artist_on"),
        ("auto (bound on)", "auto_on"), ("model cut (before the back end)", "model_cut"),
        ("model seams, bound off", "model_off"), ("model seams, bound on", "model_on"))


def summarise(recs: list[dict]) -> dict:
    ok = [r for r in recs if "error" not in r]

    def med(key, field):
        v = [r[key][field] for r in ok if r.get(key, {}).get(field) is not None]
        return float(np.median(v)) if v else None

    def ratio(key, field):
        v = [r[key][field] / r["xatlas"][field] for r in ok if r[key].get(field) is not None and r["xatlas"][field]]
        return float(np.median(v)) if v else None

    table = {}
    for label, key in ROWS:
        table[key] = {"label": label, "mean": med(key, "mean"), "charts": med(key, "charts"), "seam_length": med(key, "seam_length"),
                      "precision": med(key, "precision"), "recall": med(key, "recall"), "f1": med(key, "f1")}
        if key not in ("xatlas", "model_cut"):
            table[key]["mean_per_mesh_vs_xatlas"] = ratio(key, "mean")
            table[key]["charts_per_mesh_vs_xatlas"] = ratio(key, "charts")
            table[key]["lower_than_xatlas"] = int(sum(r[key]["mean"] <= r["xatlas"]["mean"] for r in ok))
    xa = table["xatlas"]
    off, on = table["model_off"], table["model_on"]
    targets = {
        "bound off: median distortion <= 2x xatlas's": bool(off["mean"] is not None and off["mean"] <= 2 * xa["mean"]),
        "bound off: median seam F1 >= 0.25": bool(off["f1"] is not None and off["f1"] >= 0.25),
        "bound on: median distortion <= xatlas's": bool(on["mean"] is not None and on["mean"] <= xa["mean"]),
        "bound on: median charts <= 1/3 xatlas's": bool(on["charts"] is not None and on["charts"] <= xa["charts"] / 3),
    }
    return {"meshes": len(recs), "evaluated": len(ok), "errors": len(recs) - len(ok), "medians": table, "targets": targets}


def markdown(summary: dict, name: str) -> str:
    lines = [f"| {name}: median over {summary['evaluated']} meshes | distortion | / xatlas (per mesh) | charts | / xatlas (per mesh) "
             "| seam length | seam P | seam R | seam F1 |", "|---" * 10 + "|"]
    f = lambda v, fmt: "-" if v is None else fmt.format(v)  # noqa: E731
    for key, row in summary["medians"].items():
        lines.append(f"| {row['label']} | {f(row['mean'], '{:.3f}')} | {f(row.get('mean_per_mesh_vs_xatlas'), '{:.2f}x')} | "
                     f"{f(row['charts'], '{:.0f}')} | {f(row.get('charts_per_mesh_vs_xatlas'), '{:.2f}x')} | {f(row['seam_length'], '{:.3g}')} | "
                     f"{f(row['precision'], '{:.3f}')} | {f(row['recall'], '{:.3f}')} | {f(row['f1'], '{:.3f}')} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--build", type=Path, help="a corpus build folder (seamgpt data build + index)")
    p.add_argument("--split", default="test")
    p.add_argument("--ckpt", default=None, help="run folder or weights (default: the shipped weights)")
    p.add_argument("--name", default=None, help="the model's name in the table (default: the checkpoint's)")
    p.add_argument("--out", type=Path, default=None, help="folder for the per-mesh JSON (default: bench/results)")
    p.add_argument("--max-faces", type=int, default=20000, help="skip larger meshes (0: none)")
    p.add_argument("--limit", type=int, default=0, help="at most this many meshes (0: all), smallest first")
    p.add_argument("--per-repository", type=int, default=0, help="at most this many meshes of each repository (0: all)")
    p.add_argument("--tau", type=float, default=None, help="the bound when on (default: the back end's)")
    p.add_argument("--smoke", action="store_true", help="two procedural meshes and a tiny untrained model, seconds")
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--resume", action="store_true", help="keep the meshes already in the JSON's .partial.jsonl journal")
    p.add_argument("--beam", type=int, default=None, help="model decoding: segment beam width (default: infer's)")
    p.add_argument("--temperature", type=float, default=None, help="model decoding: sampling temperature (default: infer's, greedy)")
    p.add_argument("--samples", type=int, default=None,
                   help="model decoding: seam sets drawn (at temperature 0 the greedy decode and N-1 at temperature 1; default: infer's)")
    p.add_argument("--select", default=None, choices=("atlas", "r"),
                   help="model decoding, with --samples N > 1: the cheapest atlas of each row's config, or the set nearest R (default: infer's)")
    p.add_argument("--min-length", type=float, default=None,
                   help="model decoding: no EOS before this fraction of the segments R asks for (default: infer's)")
    p.add_argument("--min-chart-area", type=float, default=None, metavar="FRAC",
                   help="the specks of the model's snapped seams joined below FRAC of the part's area (default: infer's; 0: kept)")
    args = p.parse_args(argv)
    from seamgpt.infer.backend.bound import BoundConfig

    tau = args.tau if args.tau is not None else BoundConfig().max_distortion
    if args.smoke:
        import tempfile

        import torch

        from seamgpt.pipeline.demo import write_obj
        from seamgpt.seam_extract.procedural import uv_cylinder, uv_torus
        from seamgpt.train.checkpoint import save_checkpoint
        from seamgpt.train.config import named_run_config
        from seamgpt.train.model import SeamGPT

        tmp = Path(tempfile.mkdtemp(prefix="seamgpt-evc-"))
        meshes = []
        for n, m in (("cyl", uv_cylinder(12, 3)), ("torus", uv_torus(12, 6))):
            write_obj(tmp / f"{n}.obj", m.vertices, m.faces, m.corner_uv)
            meshes.append((n, str(tmp / f"{n}.obj"), m.n_faces))
        cfg = named_run_config("tiny")
        torch.manual_seed(0)
        save_checkpoint(tmp / "run", step=0, config=cfg.to_dict(), model=SeamGPT(cfg.model))
        ckpt, name = tmp / "run", "tiny-untrained"
        gen = {"max_tokens": 61}
    else:
        if args.build is None:
            p.error("--build is needed (or --smoke)")
        from seamgpt.train.shipped import shipped_weights

        ckpt = Path(args.ckpt) if args.ckpt else shipped_weights()
        if ckpt is None:
            p.error("no --ckpt and no shipped weights in this build")
        name = args.name or (ckpt.name if args.ckpt else "shipped")
        meshes = split_meshes(args.build, args.split, args.max_faces, args.per_repository)
        if args.limit:
            meshes = meshes[: args.limit]
        gen = {}
    from seamgpt.infer.inference import InferOptions

    dflt = InferOptions()  # infer's decoding unless a flag says otherwise
    gen.update({k: v for k, v in (("beam", args.beam), ("temperature", args.temperature),
                                  ("n_samples", dflt.samples if args.samples is None else args.samples),
                                  ("min_length", args.min_length), ("select", args.select or dflt.select),
                                  ("min_chart_area", args.min_chart_area)) if v is not None})
    print(f"{len(meshes)} meshes of split {args.split!r}; model {name} ({ckpt}); tau {tau}; "
          f"{gen['n_samples']} seam sets, kept by {gen['select']}", flush=True)
    t = time.perf_counter()
    out = args.json or (args.out / f"eval_corpus_{name}.json" if args.out else REPO / "bench" / "results" / f"eval_corpus_{name}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    recs = evaluate(meshes, ckpt, tau, gen_kwargs=gen, journal=Journal(out, resume=args.resume))
    summary = summarise(recs)
    summary.update(model=name, ckpt=str(ckpt), split=args.split, tau=tau, seconds=time.perf_counter() - t,
                   build=str(args.build) if args.build else None)
    print(markdown(summary, name))
    for k, v in summary["targets"].items():
        print(f"  {'met' if v else 'NOT met'}: {k}")
    out.write_text(json.dumps({"summary": summary, "meshes": recs}, indent=1, default=float))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
