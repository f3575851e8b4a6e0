"""Training throughput: hourglass vs flat decoder at equal width and depth; CPU launch modes.

    python bench/bench_train.py --smoke                          # CPU smoke run, tiny config, < 1 min
    python bench/bench_train.py --launch --smoke                 # launch modes, tiny, 4 steps each, ~2 min
    python bench/bench_train.py --launch --data seamgpt_out/data # 1 thread / 2 threads / 2 DDP ranks x 1, tiny + small
    python bench/bench_train.py                                  # CPU, small config, 1K / 4K / 16K tokens
    python bench/bench_train.py --decoder-only --lengths 1024 4096   # decoders alone (fixed memory)
    python bench/bench_train.py --config paper --device cuda --lengths 4096 16384 --steps 5   # GPU, bf16

Each (decoder, length) runs in a fresh subprocess so its peak memory is its own: peak RSS growth
over the process right after `import torch` on CPU (model, optimizer, activations), torch.cuda.max_memory_allocated on CUDA.
A step is one full training step (encoder, decoder, loss, backward, Adam) on one sequence of the
given length; with --decoder-only the encoder's memory is fixed and only the decoder trains, which
isolates the hourglass-vs-flat difference from the (shared) encoder cost. The figure is the ratio hourglass / flat tokens/s measured in the same run.
Writes bench/results/bench_train.json (or --out).

--launch times the real trainer instead: `seamgpt train` as a user runs it, one process (or one
torchrun group of gloo ranks) per block, in each RANKSxTHREADS mode (default 1x1, 1x2, 2x1: one
thread, two threads, two DDP ranks of one thread; ranks split the config's batch, so each mode
trains on the same global batch). A block's figure is the median tokens/s of its steps after the
warm-up, from the run's metrics.jsonl (tokens over every rank). Blocks run A B C, B C A, C A B, ...
and the headline is each mode's ratio to the first mode within a repeat, median over repeats,
because the box may be shared. Start-up outside the training loop is reported beside it
(`outside_loop_s`). Writes bench/results/bench_train_launch.json (or --out).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from isolated import run_isolated, start_torch_worker  # noqa: E402

# dense bf16 peak of the GPUs this project may be lent (TFLOP/s), for model FLOP utilisation
BF16_PEAK_TFLOPS = {"H100": 989.0, "H200": 989.0, "A100": 312.0}


def decoder_flops_per_step(dec, length: int, n_mem: int) -> float:
    """Model FLOPs of one training step (forward + backward = 3x forward) of the decoder."""
    w, inner = dec.width, dec.n_heads * dec.head_dim
    per_pos = 2 * (w * inner + w * 2 * inner + inner * w) * 2 + 2 * 2 * w * int(w * dec.mlp_ratio)
    # self-attn and cross-attn projections (q, kv, out twice) + MLP, per position, forward
    flops, n = 0.0, length
    levels = [(dec.pre[i], dec.post[i]) for i in range(len(dec.shortening))]
    for i, (npre, npost) in enumerate(levels):
        layers = npre + npost
        flops += layers * (per_pos * n + 2 * n * n * inner + 4 * n * n_mem * inner)
        flops += 2 * 2 * n * dec.shortening[i] * w * w  # shorten + upsample
        n = -(-n // dec.shortening[i])
    flops += dec.mid * (per_pos * n + 2 * n * n * inner + 4 * n * n_mem * inner)
    flops += 2 * length * w * dec.vocab_size  # head
    return 3.0 * flops


def _worker(conf: dict, q) -> None:
    rss_import = start_torch_worker(conf)
    import torch

    from seamgpt.tokenizer import N_BINS
    from seamgpt.train.config import named_model_config
    from seamgpt.train.model import SeamGPT
    from seamgpt.train.objectives import token_loss

    dev = torch.device(conf["device"])
    torch.manual_seed(0)
    cfg = named_model_config(conf["config"])
    cfg.decoder.max_positions = max(cfg.decoder.max_positions, conf["length"])
    model = SeamGPT(cfg).to(dev)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    e = cfg.encoder
    pts = torch.rand(1, e.n_points, 7, device=dev) * 2 - 1
    pts[:, : e.n_vertex_points, 6], pts[:, e.n_vertex_points :, 6] = 1, 0
    tok = torch.randint(0, N_BINS, (1, conf["length"] + 1), device=dev)
    r = torch.full((1,), 0.2, device=dev)
    amp = torch.autocast("cuda", dtype=torch.bfloat16) if dev.type == "cuda" else torch.autocast("cpu", enabled=False)

    if conf.get("decoder_only"):
        # the decoders alone: the encoder's memory is computed once and held fixed; the anchor head
        # still points at the condition's vertex points, as in SeamGPT.forward
        with torch.no_grad(), amp:
            mem_fixed, _ = model.memory(pts, r, sample=False)
        anchors = model.anchors(pts)
        opt = torch.optim.Adam(model.decoder.parameters(), lr=1e-4)

    def step():
        # the trainer's step (train/trainer.py): forward with the anchors, loss, backward, clip, Adam
        with amp:
            if conf.get("decoder_only"):
                logits, kl = model.decoder(tok[:, :-1], mem_fixed, anchors), torch.zeros((), device=dev)
            else:
                logits, kl = model(tok[:, :-1], pts, r)
        ce, _ = token_loss(logits, tok[:, 1:])
        (ce + 1e-3 * kl.float()).backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 0.5)
        opt.step()
        opt.zero_grad(set_to_none=True)
        return ce.detach()

    loss_first = float(step())  # warm-up: allocator, kernels, Adam state
    if dev.type == "cuda":
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    for _ in range(conf["steps"]):
        last = step()
    if dev.type == "cuda":
        torch.cuda.synchronize()
    dt = (time.perf_counter() - t0) / conf["steps"]
    loss_last = float(last)  # read after the timer: no sync inside the timed steps
    if dev.type == "cuda":
        peak = torch.cuda.max_memory_allocated() / 2**20
    else:
        # ru_maxrss is a high-water mark: the warm-up step already set it, so report the peak itself
        peak = (max(rss0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) - rss_import) / 1024
    n_mem = e.n_latents + cfg.decoder.n_r_tokens
    anchors = model.anchors(pts)  # what SeamGPT.forward hands the decoder
    out = {"config": conf["config"], "length": conf["length"], "decoder_only": bool(conf.get("decoder_only")),
           "anchors": 0 if anchors is None else int(anchors.shape[1]), "threads": torch.get_num_threads(),
           "seconds_per_step": dt, "loss_first": loss_first, "loss_last": loss_last,
           "tokens_per_s": conf["length"] / dt, "peak_mib": peak,
           "decoder_tflop_per_step": decoder_flops_per_step(cfg.decoder, conf["length"], n_mem) / 1e12}
    if dev.type == "cuda":
        name = torch.cuda.get_device_name(dev)
        peak_tf = next((v for k, v in BF16_PEAK_TFLOPS.items() if k in name), None)
        out["device_name"] = name
        if peak_tf:
            out["decoder_mfu"] = out["decoder_tflop_per_step"] / dt / peak_tf
    q.put(out)


def run_one(conf: dict) -> dict:
    return run_isolated(_worker, conf)


# --------------------------------------------------------------------- launch modes (--launch)

LAUNCH_MODES = ("1x1", "1x2", "2x1")  # ranks x threads: 1 thread, 2 threads, 2 DDP ranks of 1 thread


def parse_mode(mode: str) -> tuple[int, int]:
    """'RxT' -> (ranks, threads per rank)."""
    try:
        ranks, threads = (int(v) for v in mode.lower().split("x"))
    except ValueError:
        raise ValueError(f"launch mode {mode!r}: expected RANKSxTHREADS, e.g. 1x2 or 2x1") from None
    if ranks < 1 or threads < 1:
        raise ValueError(f"launch mode {mode!r}: ranks and threads must be >= 1")
    return ranks, threads


def launch_command(mode: str, config: str, data: str, out: Path, steps: int, batch: int) -> tuple[list[str], dict]:
    """The `seamgpt train` command line (and environment) of one launch mode: the README's commands,
    with evaluation and mid-run checkpoints off and a log line per step. DDP ranks split the batch,
    so every mode trains on the same global batch per step (the same run, only faster or slower)."""
    ranks, threads = parse_mode(mode)
    if batch % ranks:
        raise ValueError(f"launch mode {mode}: batch {batch} does not split over {ranks} ranks")
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p)
    train = ["-m", "seamgpt", "train", "--config", config, "--data", data, "--out", str(out),
             "--max-steps", str(steps), "--batch-size", str(batch // ranks), "--log-every", "1",
             "--ckpt-every", "1000000", "--set", "eval_samples=0", "--no-progress", "--device", "cpu",
             "--threads", str(threads)]
    if ranks == 1:
        return [sys.executable, *train], env
    env["OMP_NUM_THREADS"] = str(threads)  # what torchrun sets itself for more than one rank
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", str(ranks),
            *train], env


def block_figures(rows: list[dict], warmup: int) -> dict:
    """Throughput of one block from its metrics.jsonl rows (one per step): the median of the
    per-step tokens/s after `warmup` steps (robust to a neighbour's burst), and tokens over time."""
    timed = rows[warmup:]
    if not timed:
        raise ValueError(f"no timed steps: {len(rows)} logged, {warmup} warm-up")
    prev = rows[warmup - 1]["elapsed_s"] if warmup else 0.0
    dts = [r["elapsed_s"] - p for r, p in zip(timed, [prev] + [r["elapsed_s"] for r in timed[:-1]])]
    tokens = sum(r["tokens_per_s"] * dt for r, dt in zip(timed, dts))
    rates = sorted(r["tokens_per_s"] for r in timed)
    mid = len(rates) // 2
    median = rates[mid] if len(rates) % 2 else 0.5 * (rates[mid - 1] + rates[mid])
    return {"timed_steps": len(timed), "tokens_per_s": median, "mean_tokens_per_s": tokens / max(sum(dts), 1e-9),
            "seconds_per_step": sum(dts) / len(dts), "loop_s": rows[-1]["elapsed_s"]}


def run_block(mode: str, config: str, data: str, steps: int, batch: int, warmup: int, timeout: float) -> dict:
    """One `seamgpt train` process (or torchrun group) in one launch mode; its figures."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory(prefix="bench_train_") as tmp:
        out = Path(tmp) / "run"
        cmd, env = launch_command(mode, config, data, out, steps, batch)
        load0, t0 = os.getloadavg()[0], time.perf_counter()
        try:
            r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            return {"mode": mode, "config": config, "error": f"timed out after {timeout:.0f} s"}
        wall = time.perf_counter() - t0
        res = {"mode": mode, "config": config, "ranks": parse_mode(mode)[0], "threads": parse_mode(mode)[1],
               "batch_per_rank": batch // parse_mode(mode)[0], "steps": steps, "wall_s": wall,
               "load_average_1m": [load0, os.getloadavg()[0]]}
        metrics = out / "metrics.jsonl"
        if r.returncode != 0 or not metrics.is_file():
            return {**res, "error": f"exit {r.returncode}: {r.stderr.strip()[-400:]}"}
        rows = [json.loads(ln) for ln in metrics.read_text().splitlines() if ln.strip()]
    res.update(block_figures(rows, warmup))
    res["outside_loop_s"] = wall - res["loop_s"]  # start-up (imports, data, model, gloo) and the final checkpoint
    return res


def _median(xs: list[float]) -> float:
    xs = sorted(xs)
    mid = len(xs) // 2
    return xs[mid] if len(xs) % 2 else 0.5 * (xs[mid - 1] + xs[mid])


def summarise(blocks: list[dict], modes: list[str]) -> dict:
    """One config's blocks -> per mode: the median tokens/s and start-up, and the ratio to the
    first mode within each repeat where both ran, median over repeats; and the fastest mode."""
    base = modes[0]
    by_rep: dict[int, dict] = {}
    for b in blocks:
        by_rep.setdefault(b["repeat"], {})[b["mode"]] = b
    summary = {}
    for mode in modes:
        ok = [b for b in blocks if b["mode"] == mode and "error" not in b]
        pairs = [g[mode]["tokens_per_s"] / g[base]["tokens_per_s"] for g in by_rep.values()
                 if mode in g and base in g and "error" not in g[mode] and "error" not in g[base]]
        summary[mode] = {
            "ok_blocks": len(ok),
            "median_tokens_per_s": _median([r["tokens_per_s"] for r in ok]) if ok else None,
            "median_outside_loop_s": _median([r["outside_loop_s"] for r in ok]) if ok else None,
            f"ratio_to_{base}": _median(pairs) if pairs else None,
            f"ratios_to_{base}_per_repeat": pairs,
        }
    summary["fastest"] = max((m for m in modes if summary[m][f"ratio_to_{base}"] is not None),
                             key=lambda m: summary[m][f"ratio_to_{base}"], default=None)
    return summary


def launch_compare(configs: list[str], modes: list[str], steps: list[int], repeats: int, data: str,
                   warmup: int, batch: int | None, timeout: float, out: Path | None = None) -> dict:
    """Every launch mode on every config, in blocks A B C / B C A / C A B ... (a rotated order each
    repeat, so no mode always follows the same one); per config `summarise`. With `out`, the report
    so far is rewritten after every block, so a run stopped early keeps what it measured."""
    from seamgpt.train.config import named_run_config

    for m in modes:
        parse_mode(m)
    report = {"modes": modes, "repeats": repeats, "data": data, "warmup_steps": warmup, "cpu_count": os.cpu_count(),
              "configs": {}, "blocks": []}
    for config, n_steps in zip(configs, steps):
        b = batch or named_run_config(config).train.batch_size
        for rep in range(repeats):
            order = modes[rep % len(modes):] + modes[: rep % len(modes)]
            for mode in order:
                res = run_block(mode, config, data, n_steps, b, warmup, timeout)
                res["repeat"] = rep
                report["blocks"].append(res)
                print(json.dumps(res), flush=True)
                mine = [x for x in report["blocks"] if x["config"] == config]
                report["configs"][config] = {"batch": b, "steps": n_steps, **summarise(mine, modes)}
                report["load_average_1m_end"] = os.getloadavg()[0]
                if out is not None:
                    out.parent.mkdir(parents=True, exist_ok=True)
                    out.write_text(json.dumps(report, indent=1))
        print(json.dumps({"config": config, **report["configs"][config]}), flush=True)
    return report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="small", help="hourglass config; its flat twin is flat-<config>")
    ap.add_argument("--lengths", type=int, nargs="+", default=[1024, 4096, 16384])
    ap.add_argument("--steps", type=int, nargs="+", default=None, help="timed steps per length (default 3/2/1)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeats", type=int, default=None, help="alternate hourglass/flat runs this often, keep the "
                                                              "fastest (default 1; with --launch: rotated blocks, default 3)")
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch default)")
    ap.add_argument("--decoder-only", action="store_true",
                    help="time the decoder's training step alone (fixed encoder memory)")
    ap.add_argument("--smoke", action="store_true", help="tiny config, 256 and 512 tokens (with --launch: "
                                                         "tiny, procedural:16, 4 steps, one repeat)")
    ap.add_argument("--out", "--json", dest="out", default=None,
                    help="JSON path (default bench/results/bench_train.json, bench_train_launch.json with --launch)")
    g = ap.add_argument_group("launch modes (--launch): the real `seamgpt train`, one process per block")
    g.add_argument("--launch", action="store_true",
                   help="compare launch modes (RANKSxTHREADS) by tokens/s instead of hourglass vs flat")
    g.add_argument("--modes", nargs="+", default=list(LAUNCH_MODES),
                   help="RANKSxTHREADS each (default 1x1 1x2 2x1); ratios are to the first")
    g.add_argument("--configs", nargs="+", default=["tiny", "small"])
    g.add_argument("--launch-steps", type=int, nargs="+", default=[24, 5],
                   help="steps per block, per config (warm-up steps included)")
    g.add_argument("--warmup", type=int, default=2, help="untimed first steps of each block")
    g.add_argument("--data", default="procedural", help="--data of seamgpt train (an indexed OUT folder)")
    g.add_argument("--batch", type=int, default=None, help="global batch per step (default: the config's)")
    g.add_argument("--block-timeout", type=float, default=1200, help="seconds before a block counts as failed")
    args = ap.parse_args(argv)
    if args.launch:
        args.repeats = 3 if args.repeats is None else args.repeats
        if args.smoke:
            args.configs, args.launch_steps, args.warmup, args.repeats = ["tiny"], [4], 1, 1
            args.data = "procedural:16"
        steps = args.launch_steps * len(args.configs) if len(args.launch_steps) == 1 else args.launch_steps
        if len(steps) != len(args.configs):
            ap.error(f"--launch-steps: one value, or one per config ({len(args.configs)})")
        if min(steps) <= args.warmup:
            ap.error(f"--launch-steps must exceed --warmup ({args.warmup})")
        out = Path(args.out or REPO / "bench" / "results" / "bench_train_launch.json")
        try:
            report = launch_compare(args.configs, args.modes, steps, max(1, args.repeats), args.data,
                                    args.warmup, args.batch, args.block_timeout, out)
        except ValueError as exc:
            ap.error(str(exc))
        for config, summ in report["configs"].items():
            base = args.modes[0]
            cells = ", ".join(f"{m} {summ[m]['median_tokens_per_s']:.0f} tok/s (x{summ[m][f'ratio_to_{base}']:.2f})"
                              for m in args.modes if summ[m]["median_tokens_per_s"] is not None)
            print(f"{config}: {cells}; fastest {summ['fastest']}")
        print(f"wrote {out}")
        return 0
    args.out = args.out or str(REPO / "bench" / "results" / "bench_train.json")
    args.repeats = args.repeats or 1
    if args.smoke:
        args.config, args.lengths = "tiny", [256, 512]
    steps = args.steps or [3 if n <= 1024 else 2 if n <= 4096 else 1 for n in args.lengths]
    if len(steps) == 1:
        steps = steps * len(args.lengths)
    rows = []
    for length, n_steps in zip(args.lengths, steps):
        pair = {}
        # A B A B ...: the box is shared, so alternate and keep each config's fastest run
        for rep in range(args.repeats):
            for name in (args.config, f"flat-{args.config}"):
                res = run_one({"config": name, "length": length, "steps": n_steps, "device": args.device,
                               "threads": args.threads, "decoder_only": args.decoder_only})
                res["repeat"] = rep
                rows.append(res)
                print(json.dumps(res), flush=True)
                best = pair.get(name)
                if "error" in res or best is None or res["seconds_per_step"] < best["seconds_per_step"]:
                    pair[name] = res if best is None or "error" not in res else best
        hg, flat = pair[args.config], pair[f"flat-{args.config}"]
        if "error" not in hg and "error" not in flat:
            ratio = {"length": length, "repeats": args.repeats, "hourglass_over_flat_tokens_per_s": hg["tokens_per_s"] / flat["tokens_per_s"],
                     "hourglass_over_flat_peak_memory": hg["peak_mib"] / flat["peak_mib"]}
            rows.append(ratio)
            print(json.dumps(ratio), flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    # the CPU box is shared: the load average says how much the figures were squeezed
    out.write_text(json.dumps({"load_average_1m": os.getloadavg()[0], "threads": args.threads, "device": args.device, "config": args.config, "results": rows}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
