"""Decoding throughput: per-level KV cache vs uncached (full-prefix recompute) generation.

    python bench/bench_decode.py --smoke                         # CPU smoke run, tiny config, < 1 min
    python bench/bench_decode.py                                 # CPU: tiny and small, 1K and 4K tokens
    python bench/bench_decode.py --configs paper --device cuda --lengths 1024 4096   # GPU, bf16

Cached: greedy decoding of exactly L tokens (EOS masked so every run has the same length) through
`HourglassDecoder.step` with the anchor head pointing at the condition's vertex points, the
model path of `train/generate.py`, timed end to end; CPU threads default to the inference
tool's (`GenerateConfig.threads`). Uncached: every step re-runs the decoder on the whole
prefix; running all L steps would take hours at 4K on a CPU, so its cost is the forward time at
prefix lengths sampled at the midpoints of `--uncached-samples` equal slices of [1, L], averaged
(midpoint rule), i.e. the mean seconds per generated token of a full uncached run. Memory: the
KV cache bytes (exact, from the cache tensors) and the process's peak RSS growth. Each (config,
length) runs in its own subprocess. Writes bench/results/bench_decode.json (or --out).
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


def _worker(conf: dict, q) -> None:
    rss_import = start_torch_worker(conf)
    import torch

    from seamgpt.tokenizer import BOS, EOS, N_BINS
    from seamgpt.train.config import named_model_config
    from seamgpt.train.model import SeamGPT
    from seamgpt.train.model.layers import KVCache

    dev = torch.device(conf["device"])
    length = conf["length"]
    torch.manual_seed(0)
    cfg = named_model_config(conf["config"])
    cfg.decoder.max_positions = max(cfg.decoder.max_positions, length + 1)
    model = SeamGPT(cfg).to(dev).eval()
    e = cfg.encoder
    pts = torch.rand(1, e.n_points, 7, device=dev) * 2 - 1
    pts[:, : e.n_vertex_points, 6], pts[:, e.n_vertex_points :, 6] = 1, 0
    amp = torch.autocast("cuda", dtype=torch.bfloat16) if dev.type == "cuda" else torch.autocast("cpu", enabled=False)

    def sync():
        if dev.type == "cuda":
            torch.cuda.synchronize()

    with torch.no_grad(), amp:
        mem, _ = model.memory(pts, torch.full((1,), 0.2, device=dev), sample=False)
        # the anchor head points at the condition's vertex points, as in train/generate.py
        anchors = model.anchors(pts)
        # cached: L greedy steps
        cache = model.decoder.new_cache(mem, length + 1, anchors)
        tok = torch.full((1,), BOS, device=dev)
        fed = []  # the tokens the cached steps read, for the check below
        sync()
        t0 = time.perf_counter()
        for _ in range(length):
            fed.append(tok)
            logits = model.decoder.step(tok, cache)
            last = logits
            logits = logits.clone()
            logits[:, N_BINS:] = float("-inf")  # no EOS / BOS / PAD: fixed-length runs
            tok = logits.argmax(-1)
        sync()
        cached_s = time.perf_counter() - t0
        # what was timed is the model: the last cached step's log-probabilities against one
        # uncached forward over the same prefix
        full = model.decoder(torch.stack(fed, 1), mem, anchors)[:, -1]
        cached_vs_full = float((last.float() - full.float()).abs().max())
        kv_bytes = 0
        stack = [cache.mid] + [lv.pre + lv.post for lv in cache.levels]
        for group in stack:
            for kvc in group:
                if isinstance(kvc, KVCache):
                    kv_bytes += kvc.k.numel() * kvc.k.element_size() * 2
        # uncached: forward over the whole prefix at sampled prefix lengths
        n_s = conf["uncached_samples"]
        seq = torch.randint(0, N_BINS, (1, length), device=dev)
        seq[:, 0] = BOS
        times = []
        for i in range(n_s):
            t_len = max(1, int(round((i + 0.5) * length / n_s)))
            model.decoder(seq[:, :t_len], mem, anchors)  # warm-up at this shape
            sync()
            t0 = time.perf_counter()
            out = model.decoder(seq[:, :t_len], mem, anchors)[:, -1]
            sync()
            times.append(time.perf_counter() - t0)
            del out
    uncached_per_token = sum(times) / len(times)
    peak = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_import) / 1024
    res = {"config": conf["config"], "length": length, "cached_tokens_per_s": length / cached_s,
           "uncached_tokens_per_s": 1.0 / uncached_per_token,
           "cached_over_uncached": (length / cached_s) * uncached_per_token,
           "kv_cache_mib": kv_bytes / 2**20, "cached_vs_uncached_max_abs": cached_vs_full, "peak_rss_growth_mib": peak, "uncached_samples": n_s,
           "eos_token": EOS, "anchors": 0 if anchors is None else int(anchors.shape[1]),
           "threads": torch.get_num_threads()}
    if dev.type == "cuda":
        res["peak_cuda_mib"] = torch.cuda.max_memory_allocated() / 2**20
    q.put(res)


def run_one(conf: dict) -> dict:
    return run_isolated(_worker, conf)


def main(argv=None) -> int:
    from seamgpt.train.generate import GenerateConfig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", default=["tiny", "small"])
    ap.add_argument("--lengths", type=int, nargs="+", default=[1024, 4096])
    ap.add_argument("--uncached-samples", type=int, default=4)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, default=GenerateConfig().threads,
                    help="torch CPU threads (default: the inference tool's, train.generate.GenerateConfig; 0: torch's)")
    ap.add_argument("--smoke", action="store_true", help="tiny config, 128 and 256 tokens")
    ap.add_argument("--out", default=str(REPO / "bench" / "results" / "bench_decode.json"))
    args = ap.parse_args(argv)
    if args.smoke:
        args.configs, args.lengths = ["tiny"], [128, 256]
    rows = []
    for name in args.configs:
        for length in args.lengths:
            res = run_one({"config": name, "length": length, "device": args.device, "threads": args.threads,
                           "uncached_samples": args.uncached_samples})
            rows.append(res)
            print(json.dumps(res), flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    import os

    # the CPU box is shared: the load average says how much the figures were squeezed
    out.write_text(json.dumps({"load_average_1m": os.getloadavg()[0], "threads": args.threads, "device": args.device, "results": rows}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
