"""Does the model learn? One training run at a fixed budget against counting baselines fitted in
the same process, scored on the whole val split.

    python bench/bench_learn.py --smoke                                       # procedural data, ~1 min
    python bench/bench_learn.py --config tiny --data data_out --steps 300     # the README's tiny run
    python bench/bench_learn.py --config tiny --data data_out --model-set decoder.pointer=false  # ablation
    python bench/bench_learn.py --config small --data data_out --minutes 30 --steps 100000 --out runs/small
    python bench/bench_learn.py --data data_out --ckpt runs/small              # score an existing run, no training

The run is `train.trainer.train` itself (the loop `seamgpt train` runs), observed through two
seams: every token count its loss sees (tokens seen) and every checkpoint it writes, where the
model is scored on the val split (the training trajectory is unchanged: scoring draws no random
numbers and the trainer reseeds every step). Val is scored on every target of every asset: a
sequence longer than the window is cut into consecutive windows that start on segment
boundaries, each target scored once.

Reports: model CE (nats/token) overall and per slot (y1 z1 x1 y2 z2 x2, eos), teacher-forced
top-1 per slot, the offset and copy baselines' CE (bench/baselines.py; fitted on the training
split), the ratios model / baseline (the headline), the condition gap (val CE with every sample's
points replaced by the next sample's, minus val CE with its own), the curve of val CE against
tokens seen, and training seconds (scoring excluded). Writes bench/results/bench_learn.json
(or --json PATH).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from seamgpt.tokenizer import EOS, PAD, segment_windows  # noqa: E402
from seamgpt.train.config import RunConfig, load_run_config  # noqa: E402

from baselines import SLOT_NAMES, CopyBaseline, OffsetBaseline, score  # noqa: E402  (bench/baselines.py, beside this script)


def _value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def configure(name: str, steps: int, model_sets, train_sets, eval_every: int) -> RunConfig:
    d = load_run_config(name).to_dict()
    for kv in model_sets:
        key, _, val = kv.partition("=")
        part, _, field = key.partition(".")
        if part not in ("encoder", "decoder") or field not in d["model"][part] or not val:
            raise SystemExit(f"bench_learn: --model-set wants encoder.FIELD=VALUE or decoder.FIELD=VALUE, got {kv!r}")
        d["model"][part][field] = _value(val)
    for kv in train_sets:
        key, _, val = kv.partition("=")
        if key not in d["train"] or not val:
            raise SystemExit(f"bench_learn: --set wants a TrainConfig FIELD=VALUE, got {kv!r}")
        d["train"][key] = _value(val)
    d["train"].update(max_steps=steps, eval_samples=0, ckpt_every=eval_every, keep_checkpoints=1)
    return RunConfig.from_dict(d)


# ------------------------------------------------------------------------------------ val scoring


def val_windows(src, cfg: RunConfig) -> list[dict]:
    """Every target of every val asset once: windows on segment boundaries, fixed points."""
    from seamgpt.train.data import make_sample
    from seamgpt.train.data import SampleConfig

    scfg = SampleConfig.for_run(cfg, augment=False)
    w = cfg.train.max_window
    out = []
    for i in range(len(src)):
        rec = src[i]
        s = make_sample(rec, scfg, 0, i)  # the trainer's val sample: its points, first window
        n = len(rec.tokens)
        for o, first in consecutive_windows(n, w):
            win = rec.tokens[o : o + w]
            out.append({"asset": i, "tokens": win.astype(np.int64), "first": first - o, "points": s["points"],
                        "r": s["r"], "offset": int(o), **({"anchors": s["anchors"]} if "anchors" in s else {})})
    return out


def consecutive_windows(n: int, w: int) -> list[tuple[int, int]]:
    """(offset, first target) of the windows that score targets 1 .. n-1 of an n-token sequence
    once each: every window starts on a segment boundary (an offset of `segment_windows`), at the
    last one at or before the token preceding the first target not yet scored, so a sequence of
    n tokens takes about n / (w - 6) windows (the offsets one segment apart would take (n - w) / 6)."""
    offsets = segment_windows(n, w) if n > w else np.zeros(1, np.int64)
    out, done = [], 1  # targets 1 .. done-1 are scored
    while done < n:
        k = int(np.searchsorted(offsets, done - 1, side="right")) - 1  # the last offset <= done - 1
        o = int(offsets[max(k, 0)])
        end = min(o + w, n)
        out.append((o, done))
        done = end
    return out


@torch.no_grad()
def score_model(model, windows, *, batch_size: int, swap: bool = False) -> dict:
    """CE and top-1 per slot over the windows; swap: each window gets the next asset's condition
    (its points, and its vertices where the model's anchors are the mesh's vertices)."""
    from seamgpt.train.data import collate

    assets = sorted({w["asset"] for w in windows})
    cond_of = {w["asset"]: w for w in windows}
    nxt = {a: assets[(k + 1) % len(assets)] for k, a in enumerate(assets)}
    was_training = model.training
    model.eval()
    tot, cnt, hit = defaultdict(float), defaultdict(int), defaultdict(int)
    for i in range(0, len(windows), batch_size):
        chunk = windows[i : i + batch_size]
        samples = []
        for w in chunk:
            c = cond_of[nxt[w["asset"]]] if swap else w
            samples.append({"tokens": w["tokens"], "points": c["points"], "r": w["r"],
                            **({"anchors": c["anchors"]} if "anchors" in c else {})})
        b = collate(samples)
        tok = b["tokens"]
        logits, _ = model(tok[:, :-1], b["points"], b["r"], sample=False, anchors=b.get("anchors"))
        lp = torch.log_softmax(logits.float(), -1)
        tgt = tok[:, 1:]
        nll = -lp.gather(-1, tgt.clamp(max=lp.shape[-1] - 1)[..., None])[..., 0]
        top = lp.argmax(-1) == tgt
        for r, w in enumerate(chunk):
            n = len(w["tokens"]) - 1
            pos = np.arange(w["first"], n + 1)  # target positions in the window
            t = tgt[r, pos - 1].numpy()
            slot = np.where(t == EOS, 6, (pos + w["offset"] - 1) % 6)
            for s_id in range(7):
                m = (slot == s_id) & (t != PAD)
                if m.any():
                    key = (*SLOT_NAMES, "eos")[s_id]
                    tot[key] += float(nll[r, pos[m] - 1].sum())
                    cnt[key] += int(m.sum())
                    hit[key] += int(top[r, pos[m] - 1].sum())
    if was_training:
        model.train()
    n = sum(cnt.values())
    keys = [k for k in (*SLOT_NAMES, "eos") if cnt[k]]
    return {"ce": sum(tot.values()) / max(n, 1), "n_tokens": n, "per_slot": {k: tot[k] / cnt[k] for k in keys},
            "top1": {k: hit[k] / cnt[k] for k in keys}, "top1_all": sum(hit.values()) / max(n, 1)}


# ------------------------------------------------------------------------------------------- run


def run(args) -> dict:
    import seamgpt.train.objectives as objectives
    import seamgpt.train.trainer as trainer
    from seamgpt.train.cli import parse_threads, resolve_threads
    from seamgpt.train.data import open_source
    from seamgpt.train.model import SeamGPT, count_parameters

    args.threads = resolve_threads(parse_threads(str(args.threads)), "cpu") or torch.get_num_threads()
    torch.set_num_threads(args.threads)
    sets = list(args.model_set)
    cfg = configure(args.config, args.steps, sets, args.set, args.eval_every)
    t = cfg.train
    train_src = open_source(args.data, t.split, procedural_assets=t.procedural_assets, seed=t.seed)
    val_src = open_source(args.data, t.val_split, procedural_assets=t.procedural_assets, seed=t.seed)

    t0 = time.perf_counter()
    train_seqs = [train_src[i].tokens for i in range(len(train_src))]
    val_seqs = [val_src[i].tokens for i in range(len(val_src))]
    baselines = {}
    for cls in (OffsetBaseline, CopyBaseline):
        b = cls().fit(train_seqs)
        baselines[cls.name] = score(b, val_seqs)
        if cls is CopyBaseline:
            baselines[cls.name]["mix"] = [float(x) for x in b.lam]
    t_base = time.perf_counter() - t0
    if args.ckpt:
        return score_checkpoint(args, val_src, baselines, t_base)
    windows = val_windows(val_src, cfg)
    bs = max(1, t.batch_size)
    curve, seen, state = [], [0], {"eval_s": 0.0, "model": None}
    torch.manual_seed(t.seed)  # the trainer's initial weights
    init = SeamGPT(cfg.model)
    curve.append({"step": 0, "tokens_seen": 0, "val_ce": score_model(init, windows, batch_size=bs)["ce"]})
    n_params = count_parameters(init)
    del init

    orig_loss, orig_save = objectives.token_loss, trainer.save_checkpoint
    deadline = time.perf_counter() + args.minutes * 60 if args.minutes else None

    def counting_loss(logits, targets):
        ce, n = orig_loss(logits, targets)
        if torch.is_grad_enabled():
            seen[0] += n
        return ce, n

    def scoring_save(run_dir, *, step, model, **kw):
        path = orig_save(run_dir, step=step, model=model, **kw)
        te = time.perf_counter()
        curve.append({"step": step, "tokens_seen": seen[0],
                      "val_ce": score_model(model, windows, batch_size=bs)["ce"],
                      "train_s": te - t_train - state["eval_s"]})
        state["model"] = model
        state["eval_s"] += time.perf_counter() - te
        print(f"  step {step:6d}  tokens {seen[0]:9d}  val CE {curve[-1]['val_ce']:.4f}  "
              f"train {curve[-1]['train_s']:.0f} s", flush=True)
        if deadline is not None and time.perf_counter() > deadline + state["eval_s"]:
            state["stop"] = step
            raise _Budget()  # a time budget ends the run at the first val point after it
        return path

    objectives.token_loss, trainer.save_checkpoint = counting_loss, scoring_save
    try:
        with tempfile.TemporaryDirectory() as tmp:
            t_train = time.perf_counter()
            try:
                trainer.train(cfg, args.data, args.out or Path(tmp) / "run", progress=False)
            except _Budget:
                pass
            train_s = time.perf_counter() - t_train - state["eval_s"]
    finally:
        objectives.token_loss, trainer.save_checkpoint = orig_loss, orig_save
    model = state["model"]
    final = score_model(model, windows, batch_size=bs)
    swapped = None if args.no_condition_gap else score_model(model, windows, batch_size=bs, swap=True)
    res = {
        "config": args.config, "data": args.data, "steps": state.get("stop", args.steps),
        "model_set": sets, "train_set": list(args.set), "threads": args.threads, "parameters": n_params,
        "train_seconds": train_s, "baseline_fit_seconds": t_base,
        "tokens_seen": seen[0], "val_assets": len(val_src), "val_tokens": final["n_tokens"],
        "model": final,
        "model_swapped_points": None if swapped is None else {"ce": swapped["ce"], "per_slot": swapped["per_slot"]},
        "condition_gap": None if swapped is None else swapped["ce"] - final["ce"],
        "baselines": baselines,
        "ratio_to_offset": final["ce"] / baselines["offset"]["ce"],
        "ratio_to_copy": final["ce"] / baselines["copy"]["ce"],
        "curve": curve,
        "model_config": cfg.model.to_dict(),
    }
    return res


def score_checkpoint(args, val_src, baselines, t_base) -> dict:
    """--ckpt: no training; the figures of an existing run's checkpoint (its own config: its
    window and its condition's point counts) on the split the bench names."""
    from seamgpt.train.checkpoint import latest_checkpoint, load_model

    path = Path(args.ckpt)
    ck = latest_checkpoint(path) if (path / "checkpoints").is_dir() else path
    model, run_cfg = load_model(ck)
    windows = val_windows(val_src, run_cfg)
    bs = max(1, run_cfg.train.batch_size)
    final = score_model(model, windows, batch_size=bs)
    swapped = None if args.no_condition_gap else score_model(model, windows, batch_size=bs, swap=True)
    return {"config": args.config, "data": args.data, "ckpt": str(ck), "steps": None, "model_set": [], "train_set": [],
            "threads": args.threads, "parameters": sum(p.numel() for p in model.parameters()),
            "train_seconds": None, "baseline_fit_seconds": t_base, "tokens_seen": None, "val_assets": len(val_src),
            "val_tokens": final["n_tokens"], "model": final,
            "model_swapped_points": None if swapped is None else {"ce": swapped["ce"], "per_slot": swapped["per_slot"]},
            "condition_gap": None if swapped is None else swapped["ce"] - final["ce"], "baselines": baselines,
            "ratio_to_offset": final["ce"] / baselines["offset"]["ce"],
            "ratio_to_copy": final["ce"] / baselines["copy"]["ce"], "curve": [],
            "model_config": run_cfg.model.to_dict()}


class _Budget(Exception):
    pass


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default="tiny")
    p.add_argument("--data", default="data_out")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--minutes", type=float, default=0.0, help="time budget: stop at the first val point after it")
    p.add_argument("--eval-every", type=int, default=50)
    p.add_argument("--threads", default="auto", help="torch CPU threads: auto (seamgpt train's default) or N")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="TrainConfig override")
    p.add_argument("--model-set", action="append", default=[], metavar="encoder|decoder.FIELD=VALUE")
    p.add_argument("--ckpt", help="no training: score this run folder's latest checkpoint (or a checkpoint folder)")
    p.add_argument("--no-condition-gap", action="store_true",
                   help="skip the final second pass with every sample's points swapped (half the scoring time)")
    p.add_argument("--out", type=Path, help="keep the run folder here (its last checkpoint: for infer / eval)")
    p.add_argument("--smoke", action="store_true", help="procedural data, 40 steps")
    p.add_argument("--json", type=Path, default=REPO / "bench" / "results" / "bench_learn.json")
    args = p.parse_args(argv)
    if args.smoke:
        args.data, args.steps, args.eval_every = "procedural:48", 40, 20
    if args.steps < 1 or args.eval_every < 1:
        p.error("--steps and --eval-every must be >= 1")
    res = run(args)
    m, b = res["model"], res["baselines"]
    if args.ckpt:
        print(f"bench_learn: checkpoint {res['ckpt']} on {res['data']}, {res['parameters']} parameters")
    else:
        print(f"bench_learn {res['config']} on {res['data']}: {res['steps']} steps, {res['tokens_seen']} tokens seen, "
              f"train {res['train_seconds']:.0f} s ({res['threads']} threads), {res['parameters']} parameters")
    print(f"val: {res['val_assets']} assets, {res['val_tokens']} targets")
    print(f"{'':10s} {'all':>6s} " + " ".join(f"{k:>6s}" for k in (*SLOT_NAMES, "eos")))
    rows = [("model", m), ("swapped", res["model_swapped_points"]), ("offset", b["offset"]), ("copy", b["copy"])]
    for name, r in [(n, r) for n, r in rows if r is not None]:
        print(f"{name + ' CE':10s} {r['ce']:6.3f} " + " ".join(f"{r['per_slot'].get(k, float('nan')):6.3f}"
                                                          for k in (*SLOT_NAMES, "eos")))
    print(f"{'top-1':10s} {m['top1_all']:6.3f} " + " ".join(f"{m['top1'].get(k, float('nan')):6.3f}"
                                                          for k in (*SLOT_NAMES, "eos")))
    gap = "not measured" if res["condition_gap"] is None else f"{res['condition_gap']:+.3f} nats/token"
    print(f"ratio model/offset {res['ratio_to_offset']:.3f}   model/copy {res['ratio_to_copy']:.3f}   condition gap {gap}")
    print("curve (tokens seen -> val CE): " + ", ".join(f"{c['tokens_seen']}: {c['val_ce']:.3f}" for c in res["curve"]))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(res, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
