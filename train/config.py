"""Run configuration: the model config plus the trainer's, validated, saved beside every checkpoint.

    seamgpt train --config tiny --data procedural --out runs/tiny --max-steps 300   # CPU smoke run
    seamgpt train --config my_run.json ...     # {"model": "small" | {...}, "train": {...}}

Named run configs: tiny, small, paper, and flat-tiny / flat-small / flat-paper (the flat decoder
of the same width and depth, for comparison).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from train.model import ModelConfig, named_model_config


@dataclass
class TrainConfig:
    lr: float = 1e-4
    warmup_steps: int = 1000
    betas: tuple = (0.9, 0.95)
    grad_clip: float = 0.5
    kl_weight: float = 1e-3
    batch_size: int = 8  # per process, per micro-batch
    grad_accum: int = 1
    max_steps: int = 100_000
    max_window: int = 27_000  # training windows of at most this many tokens, on segment boundaries
    split: str = "pretrain"
    val_split: str = "val"
    eval_every: int = 1000
    eval_samples: int = 64
    log_every: int = 10
    ckpt_every: int = 1000
    keep_checkpoints: int = 3
    seed: int = 0
    workers: int = 0
    # augmentation, applied to points and seams together
    scale_range: tuple = (0.95, 1.05)
    rotate: str = "y"  # "none" | "y" (about the vertical axis: keeps y vertical for the (y,z,x) order)
    jitter: float = 0.01  # std of Gaussian noise on point positions
    mask_prob: float = 0.5  # probability that a sample gets part of its points masked
    mask_max: float = 0.2  # at most this fraction of points masked (replaced by copies of kept points)
    procedural_assets: int = 64  # size of the in-memory procedural data set (--data procedural)
    # data stream (train/data.py BatchStream): shuffle within blocks of about this many samples;
    # token_budget > 0 packs each micro-batch with up to batch_size samples while
    # samples * longest window <= token_budget
    shuffle_buffer: int = 256
    token_budget: int = 0

    def __post_init__(self) -> None:
        self.betas = tuple(float(b) for b in self.betas)
        self.scale_range = tuple(float(s) for s in self.scale_range)
        if not (self.lr > 0 and self.grad_clip > 0 and self.kl_weight >= 0):
            raise ValueError("TrainConfig: lr and grad_clip must be > 0, kl_weight >= 0")
        for name in ("batch_size", "grad_accum", "max_window", "eval_every", "log_every", "ckpt_every",
                     "keep_checkpoints", "procedural_assets"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.max_steps < 0 or self.warmup_steps < 0 or self.workers < 0 or self.eval_samples < 0:
            raise ValueError("TrainConfig: max_steps, warmup_steps, workers, eval_samples must be >= 0")
        if self.shuffle_buffer < 1 or self.token_budget < 0:
            raise ValueError("TrainConfig: shuffle_buffer must be >= 1 and token_budget >= 0")
        if self.token_budget and self.token_budget < self.max_window:
            raise ValueError(f"TrainConfig.token_budget {self.token_budget} must be 0 or >= max_window {self.max_window}")
        if self.max_window < 7:
            raise ValueError("TrainConfig.max_window must hold at least one segment (>= 7)")
        if len(self.betas) != 2 or not all(0 <= b < 1 for b in self.betas):
            raise ValueError(f"TrainConfig.betas must be two numbers in [0, 1), got {self.betas}")
        lo, hi = self.scale_range
        if not (0 < lo <= hi):
            raise ValueError(f"TrainConfig.scale_range must be 0 < lo <= hi, got {self.scale_range}")
        if self.rotate not in ("none", "y"):
            raise ValueError(f"TrainConfig.rotate must be 'none' or 'y', got {self.rotate!r}")
        if self.jitter < 0 or not (0 <= self.mask_prob <= 1) or not (0 <= self.mask_max < 1):
            raise ValueError("TrainConfig: jitter >= 0, mask_prob in [0, 1], mask_max in [0, 1)")


@dataclass
class RunConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def __post_init__(self) -> None:
        if self.train.max_window > self.model.decoder.max_positions:
            raise ValueError(
                f"train.max_window {self.train.max_window} exceeds model max_positions "
                f"{self.model.decoder.max_positions}"
            )

    def to_dict(self) -> dict:
        t = asdict(self.train)
        t["betas"], t["scale_range"] = list(t["betas"]), list(t["scale_range"])
        return {"model": self.model.to_dict(), "train": t}

    @classmethod
    def from_dict(cls, d: dict) -> "RunConfig":
        unknown = set(d) - {"model", "train"}
        if unknown:
            raise ValueError(f"run config: unknown keys {sorted(unknown)}")
        m = d.get("model", "tiny")
        model = named_model_config(m) if isinstance(m, str) else ModelConfig.from_dict(m)
        t = dict(d.get("train", {}))
        known = {f.name for f in fields(TrainConfig)}
        bad = set(t) - known
        if bad:
            raise ValueError(f"train config: unknown keys {sorted(bad)}")
        return cls(model=model, train=TrainConfig(**t))


_TRAIN_PRESETS = {
    # tiny learns the procedural meshes on a CPU in minutes: larger lr, short warm-up
    "tiny": dict(lr=2e-3, warmup_steps=20, batch_size=4, max_steps=300, max_window=384, eval_every=50,
                 eval_samples=16, log_every=10, ckpt_every=100),
    "small": dict(lr=3e-4, warmup_steps=200, batch_size=4, max_steps=5000, max_window=16384, eval_every=250,
                  eval_samples=32, ckpt_every=500),
    "paper": dict(),
}


def named_run_config(name: str) -> RunConfig:
    base = name[5:] if name.startswith("flat-") else name
    if base not in _TRAIN_PRESETS:
        raise ValueError(f"unknown config {name!r} (tiny, small, paper, flat-tiny, flat-small, flat-paper, or a JSON file)")
    return RunConfig(model=named_model_config(name), train=TrainConfig(**_TRAIN_PRESETS[base]))


def load_run_config(name_or_path: str) -> RunConfig:
    """A named config, or a JSON file {"model": NAME | {...}, "train": {...}}."""
    p = Path(name_or_path)
    if p.suffix == ".json" or p.is_file():
        try:
            d = json.loads(p.read_text())
        except OSError as exc:
            raise ValueError(f"{p}: cannot read config ({exc.strerror or exc})") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"{p}: not valid JSON ({exc})") from None
        if not isinstance(d, dict):
            raise ValueError(f"{p}: config must be a JSON object")
        base = d.pop("base", None)
        if base is not None:
            cfg = named_run_config(base).to_dict()
            m = d.get("model")
            if isinstance(m, dict):
                cfg["model"]["encoder"].update(m.get("encoder", {}))
                cfg["model"]["decoder"].update(m.get("decoder", {}))
            elif isinstance(m, str):
                cfg["model"] = m
            cfg["train"].update(d.get("train", {}))
            d = cfg
        try:
            return RunConfig.from_dict(d)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{p}: {exc}") from None
    return named_run_config(name_or_path)
