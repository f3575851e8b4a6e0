"""bench/gpu_check.py without a GPU: one clear line and exit status 2, before any work."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]


def test_gpu_check_refuses_a_machine_without_cuda(tmp_path):
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA: the check would run for real")
    r = subprocess.run([sys.executable, "bench/gpu_check.py", "--work", str(tmp_path / "w"),
                        "--out", str(tmp_path / "gpu.json")], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().startswith("gpu_check: needs a CUDA machine") and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "w").exists() and not (tmp_path / "gpu.json").exists()
