"""GPU check: paper-width training throughput in bf16, then `small` on the demo build for 5 minutes.

    python bench/gpu_check.py                       # on a CUDA machine: both parts, ~15 min
    python bench/gpu_check.py --train-minutes 1 --lengths 4096    # a shorter look
    python bench/gpu_check.py --smoke               # CPU: the paths a GPU-less box can reach

Part 1 runs bench/bench_train.py at `paper` width (hourglass and its flat twin) in bf16 on
cuda: tokens/s, decoder MFU against the card's dense bf16 peak, and peak GPU memory per length.
Part 2 builds and indexes the demo data set (manifests/demo.toml) unless --data names one,
trains `--config small` for --train-minutes on it (`seamgpt train --time-limit`), and reports
loss and val loss against wall time from the run's metrics.jsonl.
Without CUDA it stops at once with one line and exit status 2 (--smoke aside: that runs the tiny
config on the CPU through the same code, to check the script itself).
Writes bench/results/gpu_check.json (or --out).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def cuda_status() -> tuple[bool, str]:
    """(usable, one-line description) of this machine's CUDA."""
    import torch

    if torch.version.cuda is None:
        return False, (f"torch {torch.__version__} is a CPU-only build; install a CUDA build "
                       f"(README, 'Training on a GPU')")
    if not torch.cuda.is_available():
        return False, f"torch {torch.__version__} (CUDA {torch.version.cuda}) sees no GPU (driver, CUDA_VISIBLE_DEVICES)"
    if not torch.cuda.is_bf16_supported():
        return False, f"{torch.cuda.get_device_name(0)} has no bf16 support; this recipe trains in bf16"
    return True, f"{torch.cuda.get_device_name(0)}, torch {torch.__version__}, CUDA {torch.version.cuda}"


def _run(cmd: list[str], log: Path, timeout: float) -> int:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    print("$", " ".join(cmd), flush=True)
    with log.open("w") as fh:
        return subprocess.run(cmd, cwd=REPO, env=env, stdout=fh, stderr=subprocess.STDOUT, timeout=timeout).returncode


def throughput(args, work: Path) -> dict:
    out = work / "bench_train.json"
    cmd = [sys.executable, "bench/bench_train.py", "--config", args.config, "--device", args.device,
           "--lengths", *map(str, args.lengths), "--steps", str(args.steps), "--out", str(out)]
    if args.threads:
        cmd += ["--threads", str(args.threads)]
    rc = _run(cmd, work / "bench_train.log", timeout=args.bench_timeout)
    if rc != 0 or not out.is_file():
        return {"error": f"bench_train exited {rc}; see {work / 'bench_train.log'}"}
    rows = json.loads(out.read_text())["results"]
    keep = ("config", "length", "tokens_per_s", "seconds_per_step", "peak_mib", "decoder_mfu", "device_name", "error")
    return {"rows": [{k: r[k] for k in keep if k in r} for r in rows if "config" in r],
            "ratios": [r for r in rows if "config" not in r]}


def demo_data(args, work: Path) -> Path:
    if args.data:
        return Path(args.data)
    data = work / "demo_out"
    if not (data / "index.duckdb").is_file():
        build = [sys.executable, "-m", "seamgpt", "data", "build", "manifests/demo.toml", "-o", str(data)]
        if args.smoke:
            build.append("--no-ray")
        if _run(build, work / "build.log", timeout=1800) != 0:
            raise SystemExit(f"gpu_check: demo build failed; see {work / 'build.log'}")
        if _run([sys.executable, "-m", "seamgpt", "data", "index", str(data)], work / "index.log", timeout=600) != 0:
            raise SystemExit(f"gpu_check: demo index failed; see {work / 'index.log'}")
    return data


def timed_training(args, work: Path, data: Path) -> dict:
    run = work / "run_small"
    cmd = [sys.executable, "-m", "seamgpt", "train", "--config", args.train_config, "--data", str(data),
           "--out", str(run), "--overwrite", "--device", args.device, "--max-steps", "1000000",
           "--time-limit", str(args.train_minutes * 60), "--eval-every", str(args.eval_every), "--no-progress",
           "--log-every", "10", "--ckpt-every", "100000"]
    for item in args.set or []:
        cmd += ["--set", item]
    if args.threads:
        cmd += ["--threads", str(args.threads)]
    t0 = time.perf_counter()
    rc = _run(cmd, work / "train.log", timeout=args.train_minutes * 60 + 900)
    wall = time.perf_counter() - t0
    metrics = run / "metrics.jsonl"
    if rc != 0 or not metrics.is_file():
        return {"error": f"train exited {rc}; see {work / 'train.log'}", "wall_s": wall}
    rows = [json.loads(ln) for ln in metrics.read_text().splitlines() if ln.strip()]
    curve = [{k: r[k] for k in ("step", "elapsed_s", "loss", "val_loss", "tokens_per_s") if k in r} for r in rows]
    val = [r for r in curve if "val_loss" in r]
    return {"config": args.train_config, "data": str(data), "minutes": args.train_minutes, "wall_s": wall,
            "steps": rows[-1]["step"] if rows else 0, "first_loss": rows[0]["loss"] if rows else None,
            "last_loss": rows[-1]["loss"] if rows else None, "last_val_loss": val[-1]["val_loss"] if val else None,
            "mean_tokens_per_s": sum(r.get("tokens_per_s", 0) for r in rows) / max(1, len(rows)), "curve": curve}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="paper", help="bench_train config (its flat twin runs beside it)")
    ap.add_argument("--lengths", type=int, nargs="+", default=[4096, 16384, 27000])
    ap.add_argument("--steps", type=int, default=3, help="timed steps per length")
    ap.add_argument("--train-config", default="small")
    ap.add_argument("--train-minutes", type=float, default=5.0)
    ap.add_argument("--eval-every", type=int, default=100)
    ap.add_argument("--data", default=None, help="an indexed OUT folder (default: build the demo set)")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE", help="train config overrides (batch_size=16 ...)")
    ap.add_argument("--skip-bench", action="store_true")
    ap.add_argument("--skip-train", action="store_true")
    ap.add_argument("--bench-timeout", type=float, default=1800)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--work", default=str(REPO / "bench" / "results" / "gpu_check"))
    ap.add_argument("--out", default=str(REPO / "bench" / "results" / "gpu_check.json"))
    ap.add_argument("--smoke", action="store_true", help="CPU: tiny config, 256 tokens, 20 s of training")
    args = ap.parse_args(argv)
    ok, what = cuda_status()
    if args.smoke:
        args.device, args.config, args.lengths, args.steps = "cpu", "tiny", [256], 1
        args.train_config, args.train_minutes, args.eval_every = "tiny", min(args.train_minutes, 1 / 3), 20
        args.threads = args.threads or 1
    elif not ok:
        print(f"gpu_check: needs a CUDA machine: {what}", file=sys.stderr)
        return 2
    else:
        args.device = "cuda"
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    result = {"device": what if ok else "cpu (smoke)", "smoke": args.smoke}
    if not args.skip_bench:
        result["throughput"] = throughput(args, work)
        print(json.dumps(result["throughput"], indent=1), flush=True)
    if not args.skip_train:
        data = demo_data(args, work)
        result["training"] = timed_training(args, work, data)
        tr = result["training"]
        print(json.dumps({k: v for k, v in tr.items() if k != "curve"}, indent=1), flush=True)
        for r in tr.get("curve", []):
            if "val_loss" in r:
                print(f"  step {r['step']:6d}  {r['elapsed_s']:8.1f} s  loss {r['loss']:.3f}  val {r['val_loss']:.3f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(f"wrote {out}")
    failed = [k for k in ("throughput", "training") if "error" in result.get(k, {})]
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
