"""Training throughput: hourglass vs flat decoder at equal width and depth.

    python bench/bench_train.py --smoke                          # CPU smoke run, tiny config, < 1 min
    python bench/bench_train.py                                  # CPU, small config, 1K / 4K / 16K tokens
    python bench/bench_train.py --decoder-only --lengths 1024 4096   # decoders alone (fixed memory)
    python bench/bench_train.py --config paper --device cuda --lengths 4096 16384 --steps 5   # GPU, bf16

Each (decoder, length) runs in a fresh subprocess so its peak memory is its own: peak RSS growth
over the process right after `import torch` on CPU (model, optimizer, activations), torch.cuda.max_memory_allocated on CUDA.
A step is one full training step (encoder, decoder, loss, backward, Adam) on one sequence of the
given length; with --decoder-only the encoder's memory is fixed and only the decoder trains, which
isolates the hourglass-vs-flat difference from the (shared) encoder cost. The figure is the ratio hourglass / flat tokens/s measured in the same run.
Writes bench/results/bench_train.json (or --out).
"""

from __future__ import annotations

import argparse
import json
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

    from tokenizer import N_BINS
    from train.model import SeamGPT, named_model_config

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
        # the decoders alone: the encoder's memory is computed once and held fixed
        with torch.no_grad(), amp:
            mem_fixed, _ = model.memory(pts, r, sample=False)
        opt = torch.optim.Adam(model.decoder.parameters(), lr=1e-4)

    def step():
        with amp:
            if conf.get("decoder_only"):
                logits, kl = model.decoder(tok[:, :-1], mem_fixed), torch.zeros((), device=dev)
            else:
                logits, kl = model(tok[:, :-1], pts, r)
        loss = torch.nn.functional.cross_entropy(logits.float().flatten(0, 1), tok[:, 1:].flatten()) + 1e-3 * kl
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)

    step()  # warm-up: allocator, kernels, Adam state
    if dev.type == "cuda":
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    for _ in range(conf["steps"]):
        step()
    if dev.type == "cuda":
        torch.cuda.synchronize()
    dt = (time.perf_counter() - t0) / conf["steps"]
    if dev.type == "cuda":
        peak = torch.cuda.max_memory_allocated() / 2**20
    else:
        # ru_maxrss is a high-water mark: the warm-up step already set it, so report the peak itself
        peak = (max(rss0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) - rss_import) / 1024
    n_mem = e.n_latents + cfg.decoder.n_r_tokens
    out = {"config": conf["config"], "length": conf["length"], "decoder_only": bool(conf.get("decoder_only")),
           "seconds_per_step": dt,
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="small", help="hourglass config; its flat twin is flat-<config>")
    ap.add_argument("--lengths", type=int, nargs="+", default=[1024, 4096, 16384])
    ap.add_argument("--steps", type=int, nargs="+", default=None, help="timed steps per length (default 3/2/1)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--repeats", type=int, default=1, help="alternate hourglass/flat runs this often, keep the fastest")
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch default)")
    ap.add_argument("--decoder-only", action="store_true",
                    help="time the decoder's training step alone (fixed encoder memory)")
    ap.add_argument("--smoke", action="store_true", help="tiny config, 256 and 512 tokens")
    ap.add_argument("--out", default=str(REPO / "bench" / "results" / "bench_train.json"))
    args = ap.parse_args(argv)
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
    import os

    # the CPU box is shared: the load average says how much the figures were squeezed
    out.write_text(json.dumps({"load_average_1m": os.getloadavg()[0], "threads": args.threads, "device": args.device, "config": args.config, "results": rows}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
