"""`seamgpt train`: pretrain, resume or finetune the model.

    seamgpt train --config tiny --data procedural --out runs/tiny --max-steps 300      # CPU smoke run
    seamgpt train --out runs/tiny --resume --max-steps 600        # the run's own config and data
    seamgpt train --config tiny --data OUT --out runs/ft --init-from runs/tiny          # finetune split
    torchrun --nproc-per-node 2 -m seamgpt train --config tiny --data procedural --out runs/ddp
"""

from __future__ import annotations

import json
from dataclasses import asdict, fields
from pathlib import Path


def _parse_value(raw: str):
    try:
        return json.loads(raw)
    except json.JSONDecodeError:
        return raw


def build_config(args):
    from train.config import RunConfig, TrainConfig, load_run_config

    cfg = load_run_config(args.config)
    over = {}
    for name in ("max_steps", "batch_size", "grad_accum", "lr", "eval_every", "ckpt_every", "log_every",
                 "seed", "workers", "kl_weight", "max_window", "warmup_steps"):
        val = getattr(args, name)
        if val is not None:
            over[name] = val
    if args.split is not None:
        over["split"] = args.split
    elif args.init_from:
        over["split"] = "finetune"
    known = {f.name for f in fields(TrainConfig)}
    for item in args.set or []:
        if "=" not in item:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE")
        key, raw = item.split("=", 1)
        if key not in known:
            raise ValueError(f"--set {key}: unknown train config key")
        over[key] = _parse_value(raw)
    train_cfg = TrainConfig(**{**asdict(cfg.train), **over})
    return RunConfig(model=cfg.model, train=train_cfg)


def run_train(args) -> int:
    from seam_extract.errors import CLIError
    from train.trainer import read_run_record, resolve_device, train

    out = Path(args.out)
    if args.resume and args.init_from:
        raise CLIError("--resume and --init-from are exclusive")
    if args.resume and args.overwrite:
        raise CLIError("--resume and --overwrite are exclusive")
    resolve_device(args.device)  # one clear line for a device this torch cannot serve, before any work
    if args.resume:
        # the run folder is the record: its config and data source, unless a flag names them (the
        # trainer then refuses any run-shaping value that contradicts the checkpoint)
        if args.config is None and (out / "config.json").is_file():
            args.config = str(out / "config.json")
        record = read_run_record(out)
        if args.data is None:
            if record is None and (out / "checkpoints").is_dir():
                raise CLIError(f"{out}: no run.json records this run's data source (an older run); pass --data")
            args.data = record["data"] if record else "procedural"
    if args.data is None:
        args.data = "procedural"
    if args.config is None:
        args.config = "tiny"
    cfg = build_config(args)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)  # shared CPU boxes: fewer threads can be faster
    summary = train(cfg, args.data, out, resume=args.resume, init_from=args.init_from, device=args.device,
                    progress=not args.no_progress, overwrite=args.overwrite, time_limit_s=args.time_limit)
    if summary.get("world_size", 1) == 1 or int(__import__("os").environ.get("RANK", "0")) == 0:
        last = summary.get("last") or {}
        print(json.dumps({"out": str(out), "steps": summary["steps"], "loss": last.get("loss"),
                          "val_loss": summary.get("val_loss")}))
    return 0


def register(sub) -> None:
    p = sub.add_parser("train", help="train the model (pretrain / resume / finetune)",
                       description=__doc__.splitlines()[0])
    p.add_argument("--config", default=None, help="tiny | small | paper | flat-* | FILE.json (default tiny, or "
                                                  "the run's config.json with --resume)")
    p.add_argument("--data", default=None, help="OUT folder of the data engine, or 'procedural[:N]' (default "
                                               "procedural; with --resume, the run's own)")
    p.add_argument("--out", required=True, help="run folder (checkpoints, metrics.jsonl, tb/)")
    p.add_argument("--resume", action="store_true", help="continue from the run folder's latest checkpoint, with "
                                                         "its recorded config and data")
    p.add_argument("--overwrite", action="store_true", help="start again in a folder that holds a run (deletes "
                                                            "its checkpoints, metrics and tb/)")
    p.add_argument("--init-from", default=None, metavar="CKPT", help="start from these weights (finetune)")
    p.add_argument("--split", default=None, help="training split (default pretrain; finetune with --init-from)")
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
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (default: torch's choice)")
    p.add_argument("--device", default=None, help="cpu | cuda | cuda:N (default: cuda when present)")
    p.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                   help="end cleanly (log, eval, checkpoint) after the step that reaches this wall time")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="any other train config field")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_train)
