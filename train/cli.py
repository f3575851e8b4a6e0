"""`seamgpt train`: pretrain, resume or finetune the model.

    seamgpt train --config tiny --data procedural --out runs/tiny --max-steps 300      # CPU smoke run
    seamgpt train --out runs/tiny --resume --max-steps 600        # the run's own config and data
    seamgpt train --config tiny --data OUT --out runs/ft --init-from runs/tiny          # finetune split
    torchrun --nproc-per-node 2 -m seamgpt train --config tiny --data procedural --out runs/ddp
    seamgpt train --objective dpo --data PAIRS --init-from runs/ft --out runs/dpo       # preference finetune
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, fields
from pathlib import Path


def _parse_value(raw: str):
    try:
        return json.loads(raw)
    except json.JSONDecodeError:
        return raw


def build_config(args):
    from seamgpt.seam_extract.options import check_keys
    from seamgpt.train.config import RunConfig, TrainConfig, load_run_config

    cfg = args.config if isinstance(args.config, RunConfig) else load_run_config(args.config)
    over = {}
    for name in ("max_steps", "batch_size", "grad_accum", "lr", "eval_every", "ckpt_every", "log_every",
                 "seed", "workers", "kl_weight", "max_window", "warmup_steps"):
        val = getattr(args, name)
        if val is not None:
            over[name] = val
    if args.objective is not None:
        over["objective"] = args.objective
    if args.split is not None:
        over["split"] = args.split
    elif args.init_from:
        over["split"] = "finetune"
    sets = {}
    for item in args.set or []:
        if "=" not in item:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE")
        key, raw = item.split("=", 1)
        sets[key] = _parse_value(raw)
    check_keys(sets, (f.name for f in fields(TrainConfig)), "--set (train config)")
    over.update(sets)
    train_cfg = TrainConfig(**{**asdict(cfg.train), **over})
    return RunConfig(model=cfg.model, train=train_cfg)


def cpus_available() -> int:
    """CPUs this process may run on (its affinity mask: taskset, cgroup cpusets), else os.cpu_count()."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def auto_threads(cpus: int, local_ranks: int, load: float = 0.0) -> int:
    """The default CPU threads per training process: the CPUs other jobs leave idle (`load`, the
    1-minute load average when the run starts, rounded), shared among torchrun's ranks on the
    machine, at least 1. bench/bench_train.py --launch on the project's 2-core box: on the quiet
    box 2 threads made a tiny step 1.27x faster than 1, while with other jobs holding the cores a
    second thread gave 0.32x (tiny) and 0.58x (small) of one thread's tokens/s (its hand-offs
    wait on them), so threads go only to cores that are free (README, "Training")."""
    if cpus < 1 or local_ranks < 1:
        raise ValueError(f"auto_threads: cpus and local_ranks must be >= 1, got {cpus}, {local_ranks}")
    if not (load >= 0):  # NaN or negative: no reading, assume quiet
        load = 0.0
    free = max(0, cpus - int(load + 0.5))
    return max(1, free // local_ranks)


def load_average() -> float:
    """The 1-minute load average (runnable threads, ours included), 0 where the OS has none."""
    try:
        return float(os.getloadavg()[0])
    except (AttributeError, OSError):
        return 0.0


def parse_threads(raw: str) -> int | str:
    """--threads: 'auto', 0 (torch's own choice: one per core) or a positive count."""
    if raw == "auto":
        return raw
    try:
        n = int(raw)
    except ValueError:
        n = -1
    if n < 0:
        import argparse

        raise argparse.ArgumentTypeError(f"expected auto, 0 or a positive integer, got {raw!r}")
    return n


def resolve_threads(threads: int | str, device_type: str) -> int:
    """The thread count to set (0: leave torch's). 'auto' on CPU: `auto_threads` over this
    machine's CPUs, its load and torchrun's ranks on it; on a GPU the CPU only feeds it: torch's choice."""
    if threads != "auto":
        return int(threads)
    if device_type != "cpu":
        return 0
    return auto_threads(cpus_available(), int(os.environ.get("LOCAL_WORLD_SIZE", "1")), load_average())


def _init_config(init_from: str):
    """The RunConfig of a finetune from `init_from` with no --config: the model its weights'
    header records, with the train settings of that model's preset (the defaults when it is none)."""
    from seamgpt.seam_extract.errors import CLIError
    from seamgpt.train.checkpoint import CheckpointError, weights_config
    from seamgpt.train.config import RunConfig, TrainConfig, named_run_config

    try:
        cfg = weights_config(init_from)
    except CheckpointError as exc:
        raise CLIError(str(exc)) from None
    try:
        train = named_run_config(cfg.model.name).train
    except ValueError:
        train = TrainConfig()
    return RunConfig(model=cfg.model, train=train)


def _run_config_file(path: Path):
    """A run folder's config.json as a RunConfig; one written before checkpoint format 2 (it still
    names the dead model options) is converted as its checkpoints are (train.checkpoint.upgrade_config)."""
    from seamgpt.seam_extract.errors import CLIError
    from seamgpt.train.checkpoint import CheckpointError, names_format1_options, upgrade_config
    from seamgpt.train.config import RunConfig

    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise CLIError(f"{path}: cannot read the run's config ({exc})") from None
    try:
        return RunConfig.from_dict(upgrade_config(d, 1, path) if names_format1_options(d) else d)
    except (CheckpointError, TypeError, ValueError) as exc:
        raise CLIError(f"{path}: {exc}") from None


def run_train(args) -> int:
    from seamgpt.seam_extract.errors import CLIError
    from seamgpt.train.trainer import read_run_record, resolve_device, train

    out = Path(args.out)
    if args.resume and args.init_from:
        raise CLIError("--resume and --init-from are exclusive")
    if args.resume and args.overwrite:
        raise CLIError("--resume and --overwrite are exclusive")
    # one clear line for a device this torch cannot serve, before any work
    device = resolve_device(args.device, int(os.environ.get("LOCAL_RANK", "0")))
    if args.resume:
        # the run folder is the record: its config and data source, unless a flag names them (the
        # trainer then refuses any run-shaping value that contradicts the checkpoint)
        if args.config is None and (out / "config.json").is_file():
            args.config = _run_config_file(out / "config.json")
        record = read_run_record(out)
        if args.data is None:
            if record is None and (out / "checkpoints").is_dir():
                raise CLIError(f"{out}: no run.json records this run's data source (an older run); pass --data")
            args.data = record["data"] if record else "procedural"
    if args.data is None:
        args.data = "procedural"
    if args.config is None and args.init_from:
        args.config = _init_config(args.init_from)  # finetuning: the model the weights are of
    if args.config is None:
        args.config = "tiny"
    cfg = build_config(args)
    threads = resolve_threads(args.threads, device.type)
    if threads:
        import torch

        torch.set_num_threads(threads)  # shared CPU boxes: fewer threads can be faster (auto_threads)
    try:
        summary = train(cfg, args.data, out, resume=args.resume, init_from=args.init_from, device=args.device,
                        progress=not args.no_progress, overwrite=args.overwrite, time_limit_s=args.time_limit)
    except BaseException:
        import torch.distributed as dist

        if dist.is_available() and dist.is_initialized():  # a rank that fails leaves its group now, not at exit
            try:
                dist.destroy_process_group()
            except Exception:  # noqa: BLE001 - the error being raised is the one to report
                pass
        raise
    if summary.get("world_size", 1) == 1 or int(os.environ.get("RANK", "0")) == 0:
        last = summary.get("last") or {}
        print(json.dumps({"out": str(out), "steps": summary["steps"], "loss": last.get("loss"),
                          "val_loss": summary.get("val_loss")}))
    stopped = summary.get("stopped_by")
    rc = 0
    if stopped in ("SIGINT", "SIGTERM"):  # stopped cleanly, not finished: the shell's status for that signal
        import signal

        rc = 128 + int(getattr(signal, stopped))
    if summary.get("world_size", 1) > 1:
        # a DDP rank ends here, its files written and its process group destroyed, without the
        # interpreter's finalization: a gloo thread that touches Python then aborts the process
        # (train.distributed.finish_ddp)
        import sys

        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    return rc


def run_export(args) -> int:
    import json as _json

    from seamgpt.seam_extract.errors import CLIError
    from seamgpt.train.checkpoint import CheckpointError
    from seamgpt.train.shipped import export_weights

    prov = {}
    if args.provenance:
        try:
            prov = _json.loads(Path(args.provenance).read_text())
        except (OSError, ValueError) as exc:
            raise CLIError(f"{args.provenance}: not a readable JSON object ({exc})") from None
    try:
        info = export_weights(args.ckpt, args.output, dtype=args.dtype, provenance=prov)
    except CheckpointError as exc:
        raise CLIError(str(exc)) from None
    print(f"{info['path']}: {info['params']:,} parameters at step {info['step']}, {info['bytes'] / 2**20:.1f} MB ({args.dtype})")
    return 0


def register(sub) -> None:
    p = sub.add_parser("export-weights", help="a run's weights as one small weights-only file (fp16), e.g. for shipping",
                       description="A run folder, checkpoint folder or model.safetensors -> weights only, floating tensors "
                                   "cast to --dtype, the run config kept in the header (train.shipped).")
    p.add_argument("ckpt", help="run folder, checkpoint folder or model.safetensors")
    p.add_argument("-o", "--output", required=True, help="the .safetensors to write")
    p.add_argument("--dtype", default="float16", choices=("float16", "bfloat16", "float32"))
    p.add_argument("--provenance", default=None, help="a JSON file of provenance to store in the header (data, steps, figures)")
    p.set_defaults(func=run_export)

    p = sub.add_parser("train", help="train the model (pretrain / resume / finetune)",
                       description=__doc__.splitlines()[0])
    p.add_argument("--config", default=None, help="tiny | small | paper | flat-* | FILE.json (default tiny; the run's "
                                                  "config.json with --resume; the weights' own with --init-from)")
    p.add_argument("--data", default=None, help="OUT folder of the data engine, or 'procedural[:N]' (default "
                                               "procedural; with --resume, the run's own)")
    p.add_argument("--out", required=True, help="run folder (checkpoints, metrics.jsonl, tb/)")
    p.add_argument("--resume", action="store_true", help="continue from the run folder's latest checkpoint, with "
                                                         "its recorded config and data")
    p.add_argument("--overwrite", action="store_true", help="start again in a folder that holds a run (deletes "
                                                            "its checkpoints, metrics and tb/)")
    p.add_argument("--init-from", default=None, metavar="CKPT", help="start from these weights (finetune)")
    p.add_argument("--split", default=None, help="training split (default pretrain; finetune with --init-from)")
    p.add_argument("--objective", default=None, choices=("ce", "dpo"),
                   help="ce (default): imitation on a build; dpo: preference finetuning on a pairs folder (seamgpt pairs) "
                        "against the --init-from model, held frozen as the reference (--set dpo_beta=0.1, dpo_sft_weight=0)")
    p.add_argument("--max-steps", type=int)
    p.add_argument("--batch-size", type=int)
    p.add_argument("--grad-accum", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--warmup-steps", type=int)
    p.add_argument("--kl-weight", type=float)
    p.add_argument("--max-window", type=int)
    p.add_argument("--eval-every", type=int)
    p.add_argument("--ckpt-every", type=int)
    p.add_argument("--log-every", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--workers", type=int, help="data loader worker processes")
    p.add_argument("--threads", type=parse_threads, default="auto",
                   help="torch CPU threads per process: auto (default: the CPUs the load leaves idle, per process, at least 1; "
                        "torch's choice on a GPU), 0 (torch's choice: one per core) or N")
    p.add_argument("--device", default=None, help="cpu | cuda | cuda:N (default: cuda when present)")
    p.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                   help="end cleanly (log, eval, checkpoint) after the step that reaches this wall time")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="any other train config field")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_train)
