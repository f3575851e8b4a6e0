"""Run configuration: the model config plus the trainer's, validated, saved beside every checkpoint.

    seamgpt train --config tiny --data procedural --out runs/tiny --max-steps 300   # CPU smoke run
    seamgpt train --config my_run.json ...     # {"model": "small" | {...}, "train": {...}}

Named configs (`PRESETS`, one table per name: the model's size and the trainer's settings; the
model's options are the defaults of train.model's configs, i.e. the trained model): tiny (CPU
tests in seconds), small (CPU benchmarks), medium (the shipped weights' size), paper (the
defaults), and flat-tiny / flat-small / flat-medium / flat-paper (the flat decoder of the same
width and depth, for comparison). docs/architecture.md has a table of their sizes.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from seamgpt.seam_extract.options import check_keys, from_mapping
from seamgpt.train.model import DecoderConfig, EncoderConfig, ModelConfig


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
    # "ce": imitation (next-token cross-entropy on the build's seams); "dpo": preference
    # finetuning on a pairs folder (train/preference.py) against the frozen --init-from model,
    # with dpo_beta the DPO temperature and dpo_sft_weight a chosen-sequence CE term
    objective: str = "ce"
    dpo_beta: float = 0.1
    dpo_sft_weight: float = 0.0

    def __post_init__(self) -> None:
        if self.objective not in ("ce", "dpo"):
            raise ValueError(f"TrainConfig.objective must be 'ce' or 'dpo', got {self.objective!r}")
        if not (self.dpo_beta > 0 and self.dpo_sft_weight >= 0):
            raise ValueError(f"TrainConfig: dpo_beta must be > 0 and dpo_sft_weight >= 0, got {self.dpo_beta}, {self.dpo_sft_weight}")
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
        check_keys(d, ("model", "train"), "run config")
        m = d.get("model", "tiny")
        model = named_model_config(m) if isinstance(m, str) else ModelConfig.from_dict(m)
        return cls(model=model, train=from_mapping(TrainConfig, d.get("train"), "train config"))


PRESETS: dict[str, dict[str, dict]] = {
    "tiny": {
        "encoder": dict(n_vertex_points=128, n_edge_points=128, n_latents=16, width=32, n_heads=2,
                        n_self_layers=1, latent_dim=8, n_freqs=4),
        "decoder": dict(width=64, n_heads=4, head_dim=16, pre=(1, 1), mid=2, post=(1, 1),
                        max_positions=8192, mlp_ratio=2.0, anchor_max=1024),
        # tiny learns the procedural meshes on a CPU in minutes: larger lr, short warm-up
        "train": dict(lr=2e-3, warmup_steps=20, batch_size=4, max_steps=300, max_window=384, eval_every=50,
                      eval_samples=16, log_every=10, ckpt_every=100),
    },
    "small": {
        "encoder": dict(n_vertex_points=2048, n_edge_points=2048, n_latents=256, width=256, n_heads=4,
                        n_self_layers=2, latent_dim=32, n_freqs=6),
        "decoder": dict(width=384, n_heads=6, head_dim=64, pre=(1, 2), mid=6, post=(2, 1),
                        max_positions=36864, anchor_max=4096),
        "train": dict(lr=3e-4, warmup_steps=200, batch_size=4, max_steps=5000, max_window=16384, eval_every=250,
                      eval_samples=32, ckpt_every=500),
    },
    # the shipped weights' size: 11.2M parameters, 21 MB in fp16 (a package carries at most 25 MB)
    "medium": {
        "encoder": dict(n_vertex_points=2048, n_edge_points=2048, n_latents=256, width=192, n_heads=4,
                        n_self_layers=2, latent_dim=32, n_freqs=6),
        "decoder": dict(width=256, n_heads=4, head_dim=64, pre=(1, 1), mid=4, post=(1, 1),
                        max_positions=36864, anchor_max=4096),
        "train": dict(lr=5e-4, warmup_steps=100, batch_size=4, max_steps=4000, max_window=4096, eval_every=250,
                      eval_samples=24, ckpt_every=250),
    },
    "paper": {"encoder": {}, "decoder": {}, "train": {}},  # the configs' defaults
}
_NAMES = "tiny, small, medium, paper, flat-tiny, flat-small, flat-medium, flat-paper"


def _preset(name: str, what: str) -> tuple[dict, bool]:
    """(PRESETS entry of `name`, whether it asks for the flat decoder)."""
    flat = name.startswith("flat-")
    base = name[5:] if flat else name
    if base not in PRESETS:
        raise ValueError(f"unknown {what} {name!r} ({_NAMES}{', or a JSON file' if what == 'config' else ''})")
    return PRESETS[base], flat


def _flat(dec: DecoderConfig) -> DecoderConfig:
    """The flat comparison decoder: same width, heads and total depth, no shortening."""
    return DecoderConfig(**{**asdict(dec), "shortening": (), "pre": (), "post": (), "mid": dec.n_layers})


def named_model_config(name: str) -> ModelConfig:
    """The model of preset `name`; prefix `flat-` for the flat decoder of the same width and depth."""
    preset, flat = _preset(name, "model config")
    dec = DecoderConfig(**preset["decoder"])
    return ModelConfig(name=name, encoder=EncoderConfig(**preset["encoder"]), decoder=_flat(dec) if flat else dec)


def named_run_config(name: str) -> RunConfig:
    """The model and the trainer settings of preset `name`."""
    preset, _ = _preset(name, "config")
    return RunConfig(model=named_model_config(name), train=TrainConfig(**preset["train"]))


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
