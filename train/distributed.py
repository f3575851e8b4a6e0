"""DDP plumbing of the trainer (torchrun's environment, the end-of-run weight check); the model
knows nothing of it (STYLE.md 4)."""

from __future__ import annotations

import gc
import json
import os
from pathlib import Path

import torch
import torch.distributed as dist

from seamgpt.seam_extract.files import write_text_atomic


def dist_env() -> tuple[int, int, int]:
    """(rank, world size, local rank) from torchrun's environment; (0, 1, 0) otherwise."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0"))


def ranks_identical(model: torch.nn.Module, world: int, keep: list | None = None) -> bool:
    """Whether every rank ends with the same weights: a per-parameter sum gathered from all
    ranks (collective: every rank calls it). `keep` gets the collective's tensors (see finish_ddp)."""
    digest = torch.tensor([float(p.detach().double().sum()) for p in model.parameters()], dtype=torch.float64)
    gathered = [torch.zeros_like(digest) for _ in range(world)]
    dist.all_gather(gathered, digest)
    if keep is not None:
        keep.extend([digest, *gathered])
    return all(torch.equal(gathered[0], g) for g in gathered[1:])


def finish_ddp(model: torch.nn.Module, out: Path, world: int, main: bool) -> bool:
    """End a DDP run: check the ranks agree (written to RUN_DIR/ddp_check.json by rank 0),
    then leave the process group. Returns the check.

    Why the care (tests/test_train_ddp.py failed once under load with `terminate called without
    an active exception`, SIGABRT): gloo runs each collective on a worker thread of its own,
    which drops its reference to the collective's tensors a moment after Python's wait returns.
    Where Python had already let go of a tensor, that last release runs Python code (the
    tensor's Python object), so the thread takes the interpreter lock; a thread that does so
    after the interpreter began finalizing is ended by Python with pthread_exit, which unwinds
    C++ frames that may not unwind: std::terminate. So the tensors of the last collectives are
    held here until the group is destroyed (its threads joined, the interpreter alive), the
    caller drops the DDP wrapper (its reducer holds the group) first, and `seamgpt train` ends a
    DDP rank without finalizing at all (train.cli)."""
    keep: list = []
    same = ranks_identical(model, world, keep)
    if main:
        write_text_atomic(out / "ddp_check.json", json.dumps({"ranks_identical": same, "world_size": world}))
    dist.barrier()
    dist.destroy_process_group()
    gc.collect()  # anything else that held the group: released now, not at finalization
    del keep
    return same
