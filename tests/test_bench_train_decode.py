"""bench/bench_train.py and bench/bench_decode.py: the launch modes run the commands a user runs,
block figures come from the run's own log, and both benches drive the model with its anchors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

import bench_decode  # noqa: E402
import bench_train  # noqa: E402


def test_launch_modes_are_the_users_commands(tmp_path):
    one, env1 = bench_train.launch_command("1x2", "tiny", "procedural", tmp_path / "a", 10, 4)
    assert one[:4] == [sys.executable, "-m", "seamgpt", "train"]
    assert one[one.index("--threads") + 1] == "2" and one[one.index("--batch-size") + 1] == "4"
    assert "OMP_NUM_THREADS" not in env1  # a plain shell: the CLI's --threads decides
    ddp, env2 = bench_train.launch_command("2x1", "tiny", "procedural", tmp_path / "b", 10, 4)
    assert ddp[:3] == [sys.executable, "-m", "torch.distributed.run"]
    assert ddp[ddp.index("--nproc-per-node") + 1] == "2"
    # ranks split the batch: every mode trains on the same global batch per step
    assert ddp[ddp.index("--batch-size") + 1] == "2" and ddp[ddp.index("--threads") + 1] == "1"
    assert env2["OMP_NUM_THREADS"] == "1"
    with pytest.raises(ValueError, match="does not split"):
        bench_train.launch_command("3x1", "tiny", "procedural", tmp_path / "c", 10, 4)
    for bad in ("2", "ax1", "0x1", "1x0"):
        with pytest.raises(ValueError, match="launch mode"):
            bench_train.parse_mode(bad)


def test_block_figures_median_and_time_weighted_mean():
    # 2 warm-up steps, then steps of 1 s at 100 tok/s, 2 s at 50 tok/s, 1 s at 300 tok/s
    rows = [{"elapsed_s": 5.0, "tokens_per_s": 1.0}, {"elapsed_s": 6.0, "tokens_per_s": 1.0},
            {"elapsed_s": 7.0, "tokens_per_s": 100.0}, {"elapsed_s": 9.0, "tokens_per_s": 50.0},
            {"elapsed_s": 10.0, "tokens_per_s": 300.0}]
    f = bench_train.block_figures(rows, warmup=2)
    assert f["timed_steps"] == 3 and f["tokens_per_s"] == 100.0
    assert f["mean_tokens_per_s"] == pytest.approx((100 + 100 + 300) / 4)
    assert f["seconds_per_step"] == pytest.approx(4 / 3) and f["loop_s"] == 10.0
    with pytest.raises(ValueError, match="no timed steps"):
        bench_train.block_figures(rows[:2], warmup=2)


def test_summarise_ratios_within_each_repeat():
    def blk(rep, mode, tps, err=False):
        b = {"repeat": rep, "mode": mode, "tokens_per_s": tps, "outside_loop_s": 10.0}
        return {**b, "error": "exit 1"} if err else b

    # the box got 2x slower in repeat 1: ratios within a repeat stay 2.0 and 0.5
    blocks = [blk(0, "1x1", 100), blk(0, "1x2", 200), blk(0, "2x1", 50),
              blk(1, "1x2", 100), blk(1, "2x1", 25), blk(1, "1x1", 50),
              blk(2, "2x1", 40), blk(2, "1x1", 0, err=True)]
    s = bench_train.summarise(blocks, ["1x1", "1x2", "2x1"])
    assert s["1x2"]["ratios_to_1x1_per_repeat"] == [2.0, 2.0] and s["1x2"]["ratio_to_1x1"] == 2.0
    assert s["2x1"]["ratios_to_1x1_per_repeat"] == [0.5, 0.5]  # repeat 2 has no 1x1 to compare with
    assert s["1x1"]["ok_blocks"] == 2 and s["2x1"]["median_tokens_per_s"] == 40
    assert s["fastest"] == "1x2"


def test_train_bench_step_runs_the_anchor_head():
    for decoder_only in (False, True):
        res = bench_train.run_one({"config": "tiny", "length": 60, "steps": 2, "device": "cpu", "threads": 1,
                                   "decoder_only": decoder_only})
        assert "error" not in res, res
        assert res["anchors"] == 128  # tiny: 128 vertex points
        assert res["tokens_per_s"] == pytest.approx(60 / res["seconds_per_step"])
        # the timed steps are training steps: three Adam steps on one batch lower its loss, which
        # starts within a few nats of uniform over the vocabulary (ln 1026 = 6.93; tiny starts at 7.9)
        assert 5.5 < res["loss_first"] < 9.5 and res["loss_last"] < res["loss_first"] - 1e-3, res


def test_decode_bench_runs_the_anchor_head_at_the_tools_threads():
    from seamgpt.train.generate import GenerateConfig

    res = bench_decode.run_one({"config": "tiny", "length": 24, "device": "cpu", "threads": GenerateConfig().threads,
                                "uncached_samples": 1})
    assert "error" not in res, res
    assert res["anchors"] == 128 and res["threads"] == GenerateConfig().threads
    assert res["cached_tokens_per_s"] > 0 and res["uncached_tokens_per_s"] > 0
    # the timed cached steps computed the model: the last step's log-probabilities equal one
    # uncached forward over the same 24 tokens (float32 on CPU)
    assert res["cached_vs_uncached_max_abs"] < 1e-4, res


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_launch_smoke_writes_every_mode(tmp_path):
    out = tmp_path / "launch.json"
    r = subprocess.run([sys.executable, "bench/bench_train.py", "--launch", "--smoke", "--out", str(out)],
                       cwd=REPO, capture_output=True, text=True, timeout=580)
    assert r.returncode == 0, r.stderr[-2000:]
    rep = json.loads(out.read_text())
    tiny = rep["configs"]["tiny"]
    assert [b["mode"] for b in rep["blocks"]] == ["1x1", "1x2", "2x1"]
    assert all("error" not in b and b["timed_steps"] == 3 for b in rep["blocks"])
    assert tiny["1x1"]["ratio_to_1x1"] == 1.0 and tiny["fastest"] in ("1x1", "1x2", "2x1")
    # DDP counts every rank's tokens: its tokens per step match the single process's (same global batch)
    per_step = {b["mode"]: b["mean_tokens_per_s"] * b["seconds_per_step"] for b in rep["blocks"]}
    assert per_step["2x1"] == pytest.approx(per_step["1x1"], rel=0.35)
