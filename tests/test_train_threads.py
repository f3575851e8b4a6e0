"""`seamgpt train --threads`: auto (the default) picks from the CPUs this process may use, the
load on them and the torchrun ranks sharing them; 0 leaves torch's choice; anything else is refused with a clear line."""

from __future__ import annotations

import argparse

import pytest

from seamgpt.cli import build_parser
from seamgpt.train import cli as train_cli


@pytest.mark.parametrize("cpus, ranks, load, want", [
    (1, 1, 0.0, 1), (2, 1, 0.0, 2), (2, 1, 0.4, 2), (2, 1, 0.6, 1), (2, 1, 1.0, 1), (2, 1, 9.0, 1),
    (2, 2, 0.0, 1), (4, 1, 1.4, 3), (16, 1, 0.0, 16), (16, 2, 0.0, 8), (16, 2, 4.2, 6), (16, 32, 0.0, 1),
    (2, 1, float("nan"), 2), (2, 1, -1.0, 2)])
def test_auto_threads_takes_the_idle_cpus_of_its_share(cpus, ranks, load, want):
    assert train_cli.auto_threads(cpus, ranks, load) == want


def test_auto_threads_refuses_nonsense():
    with pytest.raises(ValueError, match="cpus and local_ranks"):
        train_cli.auto_threads(0, 1)
    with pytest.raises(ValueError, match="cpus and local_ranks"):
        train_cli.auto_threads(4, 0)


def test_threads_flag_default_auto_and_values():
    parser = build_parser()
    base = ["train", "--out", "x"]
    assert parser.parse_args(base).threads == "auto"
    assert parser.parse_args(base + ["--threads", "0"]).threads == 0
    assert parser.parse_args(base + ["--threads", "3"]).threads == 3
    for bad in ("-1", "two", "1.5"):
        with pytest.raises(argparse.ArgumentTypeError, match="auto, 0 or a positive integer"):
            train_cli.parse_threads(bad)


def test_resolve_threads_uses_cpus_load_and_local_ranks(monkeypatch):
    monkeypatch.setattr(train_cli, "cpus_available", lambda: 8)
    monkeypatch.setattr(train_cli, "load_average", lambda: 4.0)
    monkeypatch.delenv("LOCAL_WORLD_SIZE", raising=False)
    assert train_cli.resolve_threads("auto", "cpu") == 4
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "2")  # torchrun: two ranks on this machine
    assert train_cli.resolve_threads("auto", "cpu") == 2
    assert train_cli.resolve_threads("auto", "cuda") == 0  # the GPU trains: torch's choice for the CPU
    assert train_cli.resolve_threads(3, "cpu") == 3 and train_cli.resolve_threads(0, "cpu") == 0


def test_cpus_available_is_this_process_share():
    import os

    n = train_cli.cpus_available()
    assert 1 <= n <= (os.cpu_count() or n)
    if hasattr(os, "sched_getaffinity"):
        assert n == len(os.sched_getaffinity(0))
        # a process pinned to one CPU (taskset, a container's cpuset) counts one, not the machine's
        import subprocess
        import sys

        one = min(os.sched_getaffinity(0))
        code = (f"import os; os.sched_setaffinity(0, {{{one}}}); "
                "from seamgpt.train.cli import cpus_available; print(cpus_available())")
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0 and r.stdout.split() == ["1"], r.stderr[-500:]


def test_train_sets_the_resolved_thread_count(tmp_path, monkeypatch):
    import torch

    seen = {}

    def fake_train(cfg, data, out, **kw):
        seen["threads"] = torch.get_num_threads()
        return {"steps": 0, "last": {}, "val_loss": None, "world_size": 1}

    import seamgpt.train.trainer

    monkeypatch.setattr(seamgpt.train.trainer, "train", fake_train)
    monkeypatch.setattr(train_cli, "cpus_available", lambda: 4)
    monkeypatch.setattr(train_cli, "load_average", lambda: 2.2)
    monkeypatch.delenv("LOCAL_WORLD_SIZE", raising=False)
    before = torch.get_num_threads()
    try:
        args = build_parser().parse_args(["train", "--out", str(tmp_path / "r"), "--device", "cpu"])
        assert args.func(args) == 0 and seen["threads"] == 2  # auto: the 2 of 4 CPUs a load of 2.2 leaves
        args = build_parser().parse_args(["train", "--out", str(tmp_path / "r"), "--device", "cpu",
                                          "--threads", "1"])
        assert args.func(args) == 0 and seen["threads"] == 1
    finally:
        torch.set_num_threads(before)
