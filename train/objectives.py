"""What a run optimises, behind one interface the trainer's loop calls (`Objective`):

- `Imitation` (objective "ce", the paper's): next-token cross-entropy on a build's samples,
  plus the latent's KL term;
- `Preference` (objective "dpo", train/preference.py): DPO on a pairs folder against the frozen
  reference the run starts from (--init-from).

Each says where its data comes from (`sources`), how it is streamed (`stream`; both streams
resume from a checkpoint's data position), what one optimiser step's gradients are (`step`) and
how the held-out split is scored (`validate`).
"""

from __future__ import annotations

from contextlib import nullcontext
from typing import Protocol

import torch
import torch.distributed as dist
import torch.nn.functional as F

from seamgpt.tokenizer import PAD
from seamgpt.train.config import RunConfig
from seamgpt.train.data import BatchStream, SampleConfig, eval_batches, open_source
from seamgpt.train.preference import PairSource, PairStream, dpo_step, dpo_validate, reference_model


def _anchors(batch: dict, device) -> torch.Tensor | None:
    a = batch.get("anchors")
    return None if a is None else a.to(device)


def token_loss(logits: torch.Tensor, targets: torch.Tensor) -> tuple[torch.Tensor, int]:
    """Mean cross-entropy over non-PAD targets. logits (B, L, V), targets (B, L) -> (loss, n_tokens)."""
    n = int((targets != PAD).sum())
    ce = F.cross_entropy(logits.float().reshape(-1, logits.shape[-1]), targets.reshape(-1), ignore_index=PAD,
                         reduction="sum")
    return ce / max(n, 1), n


@torch.no_grad()
def evaluate(model, batches, device, amp) -> tuple[float, int]:
    """(sum of token losses, token count) over the batches, posterior mean latents."""
    total, count = 0.0, 0
    model.eval()
    for b in batches:
        tok = b["tokens"].to(device)
        with amp:
            logits, _ = model(tok[:, :-1], b["points"].to(device), b["r"].to(device), sample=False,
                              anchors=_anchors(b, device))
        loss, n = token_loss(logits, tok[:, 1:])
        total, count = total + float(loss) * n, count + n
    model.train()
    return total, count


class Objective(Protocol):
    """name: the config's objective; describe: what the run line says it trains on."""

    name: str
    describe: str

    def sources(self, data: str) -> tuple:
        """(train source, val source or None); a bad `data` is refused here, before anything is written."""
        ...

    def stream(self, train_src, *, rank: int, world: int):
        """The training stream (a torch Dataset of steps, with position / restore)."""
        ...

    def start(self, run_rec: dict | None, init_from: str | None, device) -> None:
        """What the objective needs beyond the model, once the run folder is checked."""
        ...

    def step(self, ddp, micro: list[dict], device, amp, world: int) -> tuple[float, float, int, dict | None]:
        """One step's gradients, accumulated over its micro-batches: (ce, kl, tokens, the
        objective's own figures or None; with "dpo_loss" that is the logged loss)."""
        ...

    def validate(self, model, val_src, *, rank: int, world: int, device, amp) -> tuple[float, dict]:
        """(the val loss, more figures for the log line)."""
        ...


class Imitation:
    """Next-token cross-entropy on the build's samples (augmented windows), plus kl_weight x the
    latent's KL; validated as the mean token CE of fixed windows."""

    name = "ce"
    describe = "samples"

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg, self.t = cfg, cfg.train

    def sources(self, data: str) -> tuple:
        t = self.t
        train_src = open_source(data, t.split, procedural_assets=t.procedural_assets, seed=t.seed)
        val_src = open_source(data, t.val_split, procedural_assets=t.procedural_assets, seed=t.seed) if t.eval_samples else None
        return train_src, val_src

    def stream(self, train_src, *, rank: int, world: int) -> BatchStream:
        t = self.t
        return BatchStream(train_src, SampleConfig.for_run(self.cfg, augment=True), batch_size=t.batch_size,
                           grad_accum=t.grad_accum, rank=rank, world=world, workers=t.workers,
                           shuffle_buffer=t.shuffle_buffer, token_budget=t.token_budget)

    def start(self, run_rec: dict | None, init_from: str | None, device) -> None:
        return None

    def step(self, ddp, micro: list[dict], device, amp, world: int) -> tuple[float, float, int, None]:
        """Gradients accumulated over the micro-batches (DDP syncs on the last one only); (mean
        ce, mean kl, tokens) over them."""
        ce_sum = kl_sum = 0.0
        tokens = 0
        for m, batch in enumerate(micro):
            tok = batch["tokens"].to(device)
            sync = ddp.no_sync() if (world > 1 and m < len(micro) - 1) else nullcontext()
            with sync:
                with amp:
                    logits, kl = ddp(tok[:, :-1], batch["points"].to(device), batch["r"].to(device),
                                     anchors=_anchors(batch, device))
                ce, n = token_loss(logits, tok[:, 1:])
                loss = (ce + self.t.kl_weight * kl.float()) / len(micro)
                loss.backward()
            ce_sum, kl_sum, tokens = ce_sum + float(ce.detach()), kl_sum + float(kl.detach()), tokens + n
        return ce_sum / len(micro), kl_sum / len(micro), tokens, None

    def validate(self, model, val_src, *, rank: int, world: int, device, amp) -> tuple[float, dict]:
        """Mean token loss on the validation samples, over every rank's share."""
        t = self.t
        batches = eval_batches(val_src, SampleConfig.for_run(self.cfg, augment=False), n_samples=t.eval_samples,
                               batch_size=t.batch_size, rank=rank, world=world)
        total, count = evaluate(model, batches, device, amp)
        if world > 1:
            red = torch.tensor([total, float(count)], dtype=torch.float64)
            dist.all_reduce(red)
            total, count = float(red[0]), int(red[1])
        return total / max(count, 1), {}


class Preference:
    """DPO on a pairs folder (train/preference.py) against the frozen --init-from model; the
    logged ce is the chosen sequences' token CE, kl 0; validated on the val pairs."""

    name = "dpo"

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg, self.t = cfg, cfg.train
        self.describe = f"pairs, objective dpo (beta {self.t.dpo_beta:g})"
        self.ref = None

    def sources(self, data: str) -> tuple:
        """The pairs of the split; a pairs folder without the val split validates nothing."""
        t = self.t
        train_src = PairSource(data, t.split)
        val_src = PairSource(data, t.val_split, missing_ok=True) if t.eval_samples else None
        return train_src, (val_src if val_src is not None and len(val_src) else None)

    def stream(self, train_src, *, rank: int, world: int) -> PairStream:
        t = self.t
        return PairStream(train_src, batch_size=t.batch_size, grad_accum=t.grad_accum, seed=t.seed, rank=rank, world=world)

    def start(self, run_rec: dict | None, init_from: str | None, device) -> None:
        """The frozen reference: the run's --init-from model (a resume reads it from run.json)."""
        path = (run_rec or {}).get("init_from") or init_from
        if not path:
            raise ValueError("--objective dpo needs --init-from CKPT: the imitation model the run starts from and the "
                             "frozen reference it is held to")
        self.ref = reference_model(self.cfg, path, device)

    def step(self, ddp, micro: list[dict], device, amp, world: int) -> tuple[float, float, int, dict]:
        extra, n = dpo_step(ddp, self.ref, micro, device, amp, self.t.dpo_beta, self.t.dpo_sft_weight)
        return extra["chosen_ce"], 0.0, n, extra

    def validate(self, model, val_src, *, rank: int, world: int, device, amp) -> tuple[float, dict]:
        vm = dpo_validate(model, self.ref, val_src, device, amp, self.t.dpo_beta, n_pairs=self.t.eval_samples,
                          batch_size=self.t.batch_size)
        return vm["dpo_loss"], {"val_pair_acc": vm["pair_acc"], "val_margin": vm["margin"], "val_ref_kl": vm["ref_kl"]}


OBJECTIVES = {"ce": Imitation, "dpo": Preference}


def objective_for(cfg: RunConfig) -> Objective:
    """The objective `cfg.train.objective` names."""
    try:
        return OBJECTIVES[cfg.train.objective](cfg)
    except KeyError:
        raise ValueError(f"objective must be one of {sorted(OBJECTIVES)}, got {cfg.train.objective!r}") from None
