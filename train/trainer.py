"""The training loop: pretrain, resume, finetune; one process or DDP under torchrun.

    seamgpt train --config tiny --data procedural --out runs/tiny --max-steps 300        # CPU smoke run, ~2 min
    seamgpt train --config tiny --data procedural --out runs/tiny --max-steps 600 --resume
    seamgpt train --config tiny --data procedural --out runs/ft --init-from runs/tiny --max-steps 100
    torchrun --nproc-per-node 2 -m seamgpt train --config tiny --data procedural --out runs/ddp --max-steps 50

Writes RUN_DIR/config.json (the run config: every option that shapes training),
RUN_DIR/run.json (the data source, --init-from, world size), RUN_DIR/metrics.jsonl (one object
per logged step: step, loss, ce, kl, lr, grad_norm, tokens_per_s; val_loss when evaluated),
TensorBoard events under RUN_DIR/tb and checkpoints under RUN_DIR/checkpoints (see
train/checkpoint.py; each holds the data position, which a resume restores). A folder that
already holds a run is refused unless resumed (`resume=True`) or `overwrite=True`; a resume
refuses a data source or a run-shaping option that contradicts the run's record.

Test hook: SEAMGPT_TRAIN_KILL_AFTER_STEP=N makes the process SIGKILL itself right after step N
(after its log line and any checkpoint), a kill at a known step for the kill-and-resume test.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from seamgpt.train.checkpoint import (
    CheckpointError,
    latest_checkpoint,
    load_checkpoint,
    load_weights,
    restore_training_state,
    save_checkpoint,
    weights_header,
)
from seamgpt.train.config import RunConfig
from seamgpt.seam_extract.files import write_text_atomic
from seamgpt.train.data import BatchStream
from seamgpt.train.distributed import dist_env, finish_ddp
from seamgpt.train.model import SeamGPT
from seamgpt.train.objectives import objective_for
from seamgpt.train.run_folder import (  # noqa: F401  (read_run_record, resolve_device: train.cli takes them from here)
    RESUME_MUTABLE,
    check_out_folder,
    contradictions,
    data_key,
    existing_run,
    read_run_record,
    resolve_device,
)


def _step_seed(seed: int, step: int, rank: int) -> int:
    # the KL noise of step s is a function of (seed, s, rank): resumed runs draw the same noise
    return int(np.random.default_rng([seed, step, rank, 5]).integers(0, 2**62))


def _prepare_out(out: Path, data: str, device: torch.device, world: int, *, main: bool, resume: bool,
                 overwrite: bool) -> dict | None:
    """Check the run folder (and, resuming, its record against `data`), join the process group,
    and let rank 0 clear (overwrite) and make the folder; returns the run record or None."""
    check_out_folder(out, resume=resume, overwrite=overwrite)
    run_rec = read_run_record(out) if resume else None
    if run_rec is not None and data_key(run_rec["data"]) != data_key(data):
        raise ValueError(f"{out}: --data {data} contradicts the run's data source {run_rec['data']} "
                         f"({out / 'run.json'}); drop --data to resume on the run's own data")
    if device.type == "cuda":
        torch.cuda.set_device(device)  # before NCCL starts: its barrier runs on the current device
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
        dist.barrier()  # every rank has checked the folder before rank 0 writes into it
    if main:
        if overwrite:
            for name in existing_run(out):
                (shutil.rmtree if (out / name).is_dir() else os.remove)(out / name)
        out.mkdir(parents=True, exist_ok=True)
    return run_rec


def _logged_step(line: str) -> int | None:
    """The step of a metrics.jsonl line; None for a torn one (the last, of a killed run)."""
    try:
        return int(json.loads(line)["step"])
    except (ValueError, KeyError, TypeError):
        return None


def _open_logs(out: Path, metrics_path: Path, start: int):
    """Rank 0's logs: metrics.jsonl cut back to the checkpoint a resume starts from (the steps
    after it are replayed; rewritten under a temporary name and renamed), and the TensorBoard
    writer; returns the writer."""
    from torch.utils.tensorboard import SummaryWriter

    kept = []
    if start and metrics_path.is_file():
        kept = [ln for ln in metrics_path.read_text().splitlines() if ln.strip() and (_logged_step(ln) or start + 1) <= start]
    write_text_atomic(metrics_path, "".join(ln + "\n" for ln in kept) if start else "")
    return SummaryWriter(str(out / "tb"), purge_step=start + 1 if start else None)


def _restore(cfg: RunConfig, out: Path, model, optimizer, scheduler, stream: BatchStream, *, resume: bool,
             init_from: str | None, main: bool) -> int:
    """Load the run's latest checkpoint (resume: weights, optimizer, schedule, data position) or
    the weights of `init_from` (finetuning: a fresh optimizer and schedule); returns the step to
    start from. A checkpoint that contradicts `cfg` is refused."""
    start = 0
    ck_path = latest_checkpoint(out) if resume else None
    if resume and ck_path is None and main:
        print(f"seamgpt train: no checkpoint in {out}; starting from step 0", file=sys.stderr)
    shapes = {k: tuple(v.shape) for k, v in model.state_dict().items()}  # checked against a header before its tensors are read
    if ck_path is not None:
        meta, _ = weights_header(ck_path / "model.safetensors")
        try:
            saved_model = json.loads(meta.get("config", "{}")).get("model")
        except (ValueError, AttributeError):
            saved_model = None
        if saved_model is not None and saved_model != cfg.model.to_dict():
            raise CheckpointError(f"{ck_path}: model config differs from --config; resume with the run's config.json")
        ck = load_checkpoint(ck_path, expect=shapes)
        if ck.config.get("model") != cfg.model.to_dict():
            raise CheckpointError(f"{ck.path}: model config differs from --config; resume with the run's config.json")
        bad = contradictions(ck.config, cfg)
        if bad:
            raise CheckpointError(f"{ck.path}: resume contradicts the run: {'; '.join(bad)}; drop those options "
                                  f"(only {', '.join(RESUME_MUTABLE)} may change) or start a new run")
        load_weights(model, ck)
        position = restore_training_state(ck, optimizer, scheduler)
        try:
            start = stream.restore(position)
        except ValueError as exc:
            raise CheckpointError(f"{ck.path / 'state.json'}: {exc}") from None
        if start != ck.step:
            raise CheckpointError(f"{ck.path / 'state.json'}: data position is at step {start}, the checkpoint "
                                  f"at step {ck.step}")
    elif init_from:
        ck = load_checkpoint(Path(init_from), weights_only=True, expect=shapes)
        load_weights(model, ck)  # finetuning: weights only, a fresh optimizer and schedule
    return start


def _model_and_optimizer(cfg: RunConfig, device: torch.device):
    """(model, Adam, warm-up schedule); the weights are identical on every rank (one seed)."""
    t = cfg.train
    torch.manual_seed(t.seed)
    model = SeamGPT(cfg.model).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=t.lr, betas=t.betas, weight_decay=0.0)
    warmup = max(1, t.warmup_steps)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: min(1.0, (s + 1) / warmup))
    return model, optimizer, scheduler


def _write_run_files(out: Path, cfg: RunConfig, data: str, run_rec: dict | None, init_from: str | None,
                     world: int) -> None:
    """RUN_DIR/config.json and RUN_DIR/run.json (rank 0), each under a temporary name, renamed."""
    write_text_atomic(out / "config.json", json.dumps(cfg.to_dict(), indent=1))
    run = {"data": data_key(data), "init_from": (run_rec or {}).get("init_from", init_from), "world_size": world}
    write_text_atomic(out / "run.json", json.dumps(run, indent=1))


def _over_ranks(ce: float, kl: float, tokens: int, world: int) -> tuple[float, float, int]:
    """(ce, kl) averaged and tokens summed over the ranks."""
    if world == 1:
        return ce, kl, tokens
    red = torch.tensor([ce, kl, float(tokens)], dtype=torch.float64)
    dist.all_reduce(red)
    return float(red[0]) / world, float(red[1]) / world, int(red[2])


def _time_up(time_limit_s: float | None, t_start: float, world: int, signalled: bool = False) -> tuple[bool, bool]:
    """(whether the run has reached `time_limit_s`, whether a rank got SIGINT or SIGTERM);
    every rank gets the same answers."""
    up = time_limit_s is not None and time.perf_counter() - t_start >= time_limit_s
    if world > 1:
        flag = torch.tensor([float(up), float(signalled)], dtype=torch.float64)
        dist.all_reduce(flag, op=dist.ReduceOp.MAX)
        up, signalled = bool(flag[0].item()), bool(flag[1].item())
    return up, signalled


class _StopSignals:
    """SIGINT (Ctrl-C) and SIGTERM during the loop: the step that runs finishes, is logged and
    checkpointed, and the run ends with one line saying how to resume. A second signal stops at
    once (KeyboardInterrupt: the CLI's one line). Main thread only; elsewhere a no-op."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.old: dict = {}

    def __enter__(self) -> "_StopSignals":
        import threading

        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.old[sig] = signal.signal(sig, self._on_signal)
        return self

    def _on_signal(self, signum, frame) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    def __exit__(self, *exc) -> None:
        for sig, old in self.old.items():
            signal.signal(sig, old)


def _ignore_interrupts(_worker: int) -> None:
    """Loader workers leave Ctrl-C to the trainer (a terminal sends it to the whole process group)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_line(cfg: RunConfig, what: str, model, data: str, train_src, val_src, device, world: int, start: int, out: Path) -> str:
    """The first line of a run: what trains, on what, from where to where."""
    t = cfg.train
    n = sum(p.numel() for p in model.parameters())
    val = f", {t.val_split} {len(val_src)}" if val_src is not None else ""
    return (f"seamgpt train: config {cfg.model.name} ({n:,} parameters), {torch.get_num_threads()} thread(s), device {device}"
            f"{f', {world} ranks' if world > 1 else ''}; data {data}: {t.split} {len(train_src)} {what}{val}; "
            f"steps {start} -> {t.max_steps}, batch {t.batch_size} x {t.grad_accum} accumulated; run folder {out}")


class _Log:
    """The run's log lines: metrics.jsonl, TensorBoard and the progress bar on rank 0; every rank
    counts its tokens since the last line (`tokens`), which the line's tokens_per_s reads."""

    def __init__(self, out: Path, start: int, max_steps: int, *, main: bool, progress: bool) -> None:
        from tqdm import tqdm

        self.main, self.path = main, out / "metrics.jsonl"
        self.writer = _open_logs(out, self.path, start) if main else None
        self.bar = tqdm(total=max_steps, initial=start, disable=not (main and progress), desc="train",
                        dynamic_ncols=True)
        self.t_start = self.t0 = time.perf_counter()
        self.tokens = 0
        self.record: dict = {}  # the last line written

    def line(self, done: int, *, ce: float, kl: float, kl_weight: float, tokens_all: int, lr: float,
             grad_norm: float, val_loss: float | None, last_val: float | None, extra: dict | None = None) -> None:
        """Write the line of step `done` (rank 0); `val_loss` when this step evaluated; `extra`:
        the objective's own figures (dpo: its loss, which is then the line's loss, pair accuracy,
        margin, ref_kl, score_gap; val_pair_acc when evaluated)."""
        self.tokens = 0  # on every rank: the next line counts from here
        if not self.main:
            return
        dt = time.perf_counter() - self.t0
        extra = extra or {}
        record = {"step": done, "loss": extra.get("dpo_loss", ce + kl_weight * kl), "ce": ce, "kl": kl, "lr": lr,
                  "grad_norm": grad_norm, "tokens_per_s": tokens_all / max(dt, 1e-9),
                  "elapsed_s": round(time.perf_counter() - self.t_start, 3), **extra}
        if val_loss is not None:
            record["val_loss"] = val_loss
        with self.path.open("a") as fh:
            fh.write(json.dumps(record) + "\n")
        for k, v in record.items():
            if k != "step":
                self.writer.add_scalar(f"train/{k}" if k != "val_loss" else "val/loss", v, done)
        self.t0 = time.perf_counter()
        self.bar.set_postfix(loss=f"{record['loss']:.3f}", val=f"{last_val:.3f}" if last_val is not None else "-")
        self.record = record

    def close(self) -> None:
        self.bar.close()
        if self.writer is not None:
            self.writer.close()


def train(cfg: RunConfig, data: str, out: Path, *, resume: bool = False, init_from: str | None = None,
          device: str | None = None, progress: bool = True, on_step=None,
          overwrite: bool = False, time_limit_s: float | None = None) -> dict:
    """Train per `cfg`; returns a summary. `on_step(done)` is called after every step (its log
    line and checkpoint written); returning True leaves the loop there, as a kill would, without
    the final evaluation and checkpoint. `time_limit_s` ends the run cleanly (logged,
    evaluated, checkpointed) after the step that reaches it."""
    t = cfg.train
    rank, world, local = dist_env()
    device = resolve_device(device, local)
    out, main = Path(out), rank == 0
    check_out_folder(out, resume=resume, overwrite=overwrite)
    objective = objective_for(cfg)
    # the data first: a bad --data is refused before anything is written
    train_src, val_src = objective.sources(data)
    created = main and not out.exists()
    try:
        run_rec = _prepare_out(out, data, device, world, main=main, resume=resume, overwrite=overwrite)
        model, optimizer, scheduler = _model_and_optimizer(cfg, device)
        stream = objective.stream(train_src, rank=rank, world=world)
        objective.start(run_rec, init_from, device)
        start = _restore(cfg, out, model, optimizer, scheduler, stream, resume=resume, init_from=init_from, main=main)
        if main:
            _write_run_files(out, cfg, data, run_rec, init_from, world)
    except BaseException:
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # a run that never started leaves no empty folder behind
        raise
    if main:
        print(_run_line(cfg, objective.describe, model, data, train_src, val_src, device, world, start, out), file=sys.stderr, flush=True)
    amp = torch.autocast("cuda", dtype=torch.bfloat16) if device.type == "cuda" else nullcontext()
    ddp = torch.nn.parallel.DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None) \
        if world > 1 else model
    loader = iter(torch.utils.data.DataLoader(stream, batch_size=None, sampler=range(start, t.max_steps),
                                              num_workers=t.workers, persistent_workers=False,
                                              worker_init_fn=_ignore_interrupts if t.workers else None))
    log = _Log(out, start, t.max_steps, main=main, progress=progress)
    kill_after = os.environ.get("SEAMGPT_TRAIN_KILL_AFTER_STEP")
    kill_after = int(kill_after) if kill_after else None
    last_val = None
    stopped_by = None
    model.train()
    with _StopSignals() as signals:
        for step in range(start, t.max_steps):
            torch.manual_seed(_step_seed(t.seed, step, rank))
            ce, kl, n, extra = objective.step(ddp, next(loader), device, amp, world)
            grad_norm = float(torch.nn.utils.clip_grad_norm_(model.parameters(), t.grad_clip))
            optimizer.step()
            scheduler.step()
            optimizer.zero_grad(set_to_none=True)
            done = step + 1
            log.tokens += n
            ce, kl, tokens_all = _over_ranks(ce, kl, log.tokens, world)
            time_up, signalled = _time_up(time_limit_s, log.t_start, world, signals.signum is not None)
            stopping = time_up or signalled
            final = done == t.max_steps or stopping
            # a signal asks to stop soon: the checkpoint, not a validation pass
            evaluating = val_src is not None and (done % t.eval_every == 0 or final) and not signalled
            if evaluating:
                last_val, more = objective.validate(model, val_src, rank=rank, world=world, device=device, amp=amp)
                extra = {**extra, **more} if more else extra
            if done % t.log_every == 0 or evaluating or final:  # the same on every rank
                log.line(done, ce=ce, kl=kl, kl_weight=t.kl_weight, tokens_all=tokens_all, lr=scheduler.get_last_lr()[0],
                         grad_norm=grad_norm, val_loss=last_val if evaluating else None, last_val=last_val, extra=extra)
            log.bar.update(1)
            if main and (done % t.ckpt_every == 0 or final):
                save_checkpoint(out, step=done, config=cfg.to_dict(), model=model, optimizer=optimizer,
                                scheduler=scheduler, data_position=stream.position(done), keep=t.keep_checkpoints)
            if world > 1 and done % t.ckpt_every == 0:
                dist.barrier()
            if kill_after is not None and done == kill_after:
                os.kill(os.getpid(), signal.SIGKILL)  # test hook: a real kill, at a known step
            if signalled:
                stopped_by = signal.Signals(signals.signum).name if signals.signum is not None else "a signal to another rank"
            if (on_step is not None and on_step(done)) or stopping:
                break
    if stopped_by is not None and main and done < t.max_steps:
        log.bar.close()
        print(f"seamgpt train: stopped by {stopped_by} after step {done}, checkpoint {out / 'checkpoints' / f'step_{done:08d}'}; "
              f"continue with: seamgpt train --out {out} --resume", file=sys.stderr, flush=True)
    log.close()
    summary = {"steps": done if start < t.max_steps else start, "start": start,
               "last": log.record, "val_loss": last_val, "world_size": world, "stopped_by": stopped_by}
    if world > 1:
        del ddp, loader  # the wrapper's reducer holds the process group: it goes first (train.distributed.finish_ddp)
        summary["ranks_identical"] = finish_ddp(model, out, world, main)
    return summary
