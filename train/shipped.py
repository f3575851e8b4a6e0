"""The weights that ship inside the package, and how a run becomes them.

    seamgpt export-weights seamgpt_out/runs/ft -o model.safetensors          # a run -> fp16 weights only
    python -c "from seamgpt.train.shipped import shipped_weights; print(shipped_weights())"

`seamgpt infer MESH --seams model` and `seamgpt eval --methods model` use `SHIPPED` when no
`--ckpt` is given, so a fresh clone unwraps with learned seams and no training. The file is a
weights-only checkpoint of train.checkpoint (its metadata header carries the run config and
the step, so `load_model` reads it like any other) with the floating tensors in float16, which
halves it: a package may carry at most 25 MB. How it was trained, on what, and how it scores is
in `weights/MODEL_CARD.md` beside it.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from seamgpt.seam_extract.files import atomic_path
from seamgpt.train.checkpoint import FORMAT, VERSION, CheckpointError, load_checkpoint

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
SHIPPED = WEIGHTS_DIR / "seamgpt-corpus.safetensors"
MAX_SHIPPED_BYTES = 25 * 1024 * 1024
DTYPES = {"float16": torch.float16, "bfloat16": torch.bfloat16, "float32": torch.float32}


def shipped_weights() -> Path | None:
    """The package's weights file, or None in a build without it."""
    return SHIPPED if SHIPPED.is_file() else None


def shipped_info() -> dict:
    """The provenance metadata of the shipped file ({} without one)."""
    p = shipped_weights()
    if p is None:
        return {}
    with safe_open(str(p), framework="pt") as fh:
        meta = fh.metadata() or {}
    return json.loads(meta.get("provenance", "{}"))


def export_weights(src: str | Path, out: str | Path, dtype: str = "float16", provenance: dict | None = None) -> dict:
    """Write the model weights of checkpoint `src` (a run, a checkpoint folder or a
    model.safetensors) to `out`: weights only, floating tensors cast to `dtype`, the run config
    and step kept in the header, `provenance` (JSON) beside them. Returns {path, bytes, step, params}."""
    if dtype not in DTYPES:
        raise ValueError(f"dtype must be one of {sorted(DTYPES)}, got {dtype!r}")
    ck = load_checkpoint(Path(src), weights_only=True)
    cast = {k: (v.to(DTYPES[dtype]) if v.is_floating_point() else v).contiguous() for k, v in ck.model_state.items()}
    meta = {"format": FORMAT, "version": str(VERSION), "step": str(ck.step), "config": json.dumps(ck.config),
            "dtype": dtype, "provenance": json.dumps(provenance or {}, sort_keys=True)}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        save_file(cast, str(tmp), metadata=meta)
    size = out.stat().st_size
    if size > MAX_SHIPPED_BYTES and out.resolve() == SHIPPED:
        out.unlink()
        raise CheckpointError(f"{out}: {size / 2**20:.1f} MB, over the {MAX_SHIPPED_BYTES // 2**20} MB a package may carry")
    return {"path": str(out), "bytes": size, "step": ck.step, "params": int(sum(v.numel() for v in cast.values()))}
