"""The run folder of `seamgpt train` and the checks before a run starts: the device, a folder
that already holds a run, the run record (RUN_DIR/run.json) and what a resume may change.

    python -c "from seamgpt.train.run_folder import resolve_device; print(resolve_device(None))"
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch

from seamgpt.train.config import RunConfig


# options that may change on --resume: they decide what is logged, evaluated and kept, not the
# weights (every other TrainConfig field, the model, the data and the world size shape the run)
RESUME_MUTABLE = ("max_steps", "eval_every", "eval_samples", "log_every", "ckpt_every", "keep_checkpoints")

_RUN_FILES = ("config.json", "run.json", "metrics.jsonl", "checkpoints", "tb", "ddp_check.json")


def resolve_device(device: str | None, local_rank: int = 0) -> torch.device:
    """The torch device to train on; a CUDA request that this torch cannot serve is one clear error."""
    if device is None:
        return torch.device(f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError):
        raise ValueError(f"--device {device!r}: not a torch device (cpu, cuda, cuda:N)") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        if torch.version.cuda is None:
            raise ValueError(f"--device {device}: this torch ({torch.__version__}) is a CPU-only build; install a "
                             f"CUDA build of torch (README, 'Training on a GPU') or use --device cpu")
        raise ValueError(f"--device {device}: torch {torch.__version__} has CUDA {torch.version.cuda} but sees no "
                         f"GPU (driver, CUDA_VISIBLE_DEVICES)")
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise ValueError(f"--device {device}: only {torch.cuda.device_count()} CUDA device(s) visible")
    return dev


def existing_run(out: Path) -> list[str]:
    """The run files already in `out` (empty for a new or empty folder)."""
    return [n for n in _RUN_FILES if (out / n).exists()]


def holds_run(folder: Path) -> bool:
    """Whether `folder` is a run folder: its config.json beside a run.json or a checkpoints/."""
    return (folder / "config.json").is_file() and ((folder / "run.json").is_file() or (folder / "checkpoints").is_dir())


def check_out_folder(out: Path, *, resume: bool, overwrite: bool) -> None:
    if resume and overwrite:
        raise ValueError("--resume and --overwrite are exclusive")
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a folder")
    for parent in Path(os.path.abspath(out)).parents:
        if holds_run(parent):
            raise ValueError(f"{out}: inside the run folder {parent} (its config.json, checkpoints); give the new run "
                             f"a folder of its own, e.g. {parent.parent / (parent.name + '_2')}")
    found = existing_run(out)
    if resume and not found:
        raise ValueError(f"{out}: no run to resume ({'an empty folder' if out.is_dir() else 'no such folder'}: no config.json, "
                         f"run.json or checkpoints/); start it without --resume")
    if found and not resume and not overwrite:
        raise ValueError(f"{out}: already holds a run ({', '.join(found)}); continue it with --resume, or start "
                         f"again with --overwrite (deletes its checkpoints, metrics and tb/)")


def read_run_record(out: Path) -> dict | None:
    """RUN_DIR/run.json ({"data", "init_from", "world_size"}), None when absent; clear error when unreadable."""
    path = Path(out) / "run.json"
    if not path.is_file():
        return None
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: unreadable run record ({exc})") from None
    if not isinstance(rec, dict) or not isinstance(rec.get("data"), str):
        raise ValueError(f"{path}: run record must be a JSON object with a 'data' string")
    return rec


def data_key(data: str) -> str:
    """A data source as compared on resume: procedural[:N] as written, folders by absolute path."""
    return data if data == "procedural" or data.startswith("procedural:") else str(Path(data).resolve())


def contradictions(saved: dict, cfg: RunConfig) -> list[str]:
    """Run-shaping train options where `cfg` differs from a checkpoint's saved config."""
    from dataclasses import asdict

    from seamgpt.train.config import TrainConfig

    mine = cfg.to_dict()["train"]
    defaults = json.loads(json.dumps(asdict(TrainConfig())))  # tuples as lists, as saved
    theirs = {**defaults, **saved.get("train", {})}  # fields added since the run was saved: defaults
    return [f"train.{k}={mine[k]!r} (the run has {theirs[k]!r})" for k in mine
            if k not in RESUME_MUTABLE and mine[k] != theirs.get(k)]
