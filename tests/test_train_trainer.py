"""Trainer invariants: exact resume, finetune init, data stream sharding, shard reader, CLI errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from seamgpt.tokenizer import BOS, EOS, canonical_segments, decode
from seamgpt.train.config import load_run_config, named_run_config
from seamgpt.train.data import BatchStream, ProceduralSource, SampleConfig, ShardSource, make_sample, procedural_records
from seamgpt.train.trainer import train


pytestmark = pytest.mark.usefixtures("one_torch_thread")

REPO = Path(__file__).resolve().parents[1]


def _tiny(**over):
    cfg = named_run_config("tiny")
    t = cfg.train
    # short windows and few samples: these tests check bookkeeping, not learning
    t.max_steps, t.ckpt_every, t.log_every, t.eval_every, t.eval_samples = 6, 3, 1, 3, 2
    t.batch_size, t.procedural_assets, t.max_window = 2, 16, 60
    for k, v in over.items():
        setattr(t, k, v)
    return cfg


def _losses(run: Path) -> list[tuple[int, float, float | None]]:
    rows = [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines()]
    return [(r["step"], r["loss"], r.get("val_loss")) for r in rows]


def test_stop_and_resume_reproduces_the_uninterrupted_curve(tmp_path):
    cfg = _tiny(grad_accum=2)
    train(cfg, "procedural", tmp_path / "a", progress=False)
    train(cfg, "procedural", tmp_path / "b", progress=False, on_step=lambda done: done >= 5)  # stops 2 steps past a checkpoint
    assert [s for s, _, _ in _losses(tmp_path / "b")] == list(range(1, 6))
    summary = train(cfg, "procedural", tmp_path / "b", progress=False, resume=True)
    assert summary["start"] == 3
    assert _losses(tmp_path / "a") == _losses(tmp_path / "b")  # bit-identical, log rewritten after step 4
    from seamgpt.train.checkpoint import load_checkpoint

    ca, cb = load_checkpoint(tmp_path / "a"), load_checkpoint(tmp_path / "b")
    assert ca.step == cb.step == 6
    for k in ca.model_state:
        assert torch.equal(ca.model_state[k], cb.model_state[k]), k


def test_killed_cli_run_resumes_to_the_same_curve(tmp_path):
    """A real `seamgpt train` process SIGKILLed at a known step (one past a checkpoint, through the
    trainer's test hook: no race with the machine's speed), resumed, compared with a clean run."""
    common = [sys.executable, "-m", "seamgpt", "train", "--config", "tiny", "--data", "procedural:16",
              "--max-steps", "10", "--ckpt-every", "3", "--log-every", "1", "--eval-every", "100",
              "--batch-size", "2", "--max-window", "60", "--no-progress", "--set", "eval_samples=0"]
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    subprocess.run(common + ["--out", str(tmp_path / "clean")], check=True, env=env, cwd=REPO,
                   capture_output=True, timeout=300)
    killed = subprocess.run(common + ["--out", str(tmp_path / "killed")], cwd=REPO, capture_output=True,
                            env={**env, "SEAMGPT_TRAIN_KILL_AFTER_STEP": "7"}, timeout=300)
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-2000:]
    assert [s for s, _, _ in _losses(tmp_path / "killed")] == list(range(1, 8))  # steps 7 logged, 8 never ran
    assert json.loads((tmp_path / "killed" / "checkpoints" / "latest").read_text())["step"] == 6
    # resume names neither --data nor the config: the run folder records them
    subprocess.run([sys.executable, "-m", "seamgpt", "train", "--out", str(tmp_path / "killed"), "--resume",
                    "--no-progress"], check=True, env=env, cwd=REPO, capture_output=True, timeout=300)
    assert _losses(tmp_path / "clean") == _losses(tmp_path / "killed")


def test_init_from_loads_pretrained_weights_and_uses_the_finetune_split(tmp_path):
    from seamgpt.train.checkpoint import load_checkpoint

    train(_tiny(max_steps=3, ckpt_every=3), "procedural", tmp_path / "pre", progress=False)
    # one step at a negligible lr: the finetune run's weights are the pretrained ones, not a fresh init
    ft = _tiny(max_steps=1, ckpt_every=1, eval_every=1, lr=1e-12, warmup_steps=1, seed=5)
    train(ft, "procedural", tmp_path / "ft", progress=False, init_from=str(tmp_path / "pre"))
    fresh = _tiny(max_steps=1, ckpt_every=1, eval_every=1, lr=1e-12, warmup_steps=1, seed=5)
    train(fresh, "procedural", tmp_path / "fresh", progress=False)
    pre, got, new = (load_checkpoint(tmp_path / d).model_state for d in ("pre", "ft", "fresh"))
    for k in pre:
        assert torch.allclose(pre[k], got[k], atol=1e-8), k
    assert any(not torch.allclose(pre[k], new[k], atol=1e-3) for k in pre)
    ck = load_checkpoint(tmp_path / "ft")
    assert ck.step == 1 and ck.state["scheduler"]["last_epoch"] == 1  # a fresh schedule, not step 4


def test_cli_init_from_defaults_to_the_finetune_split(tmp_path, capsys):
    train(_tiny(max_steps=1, ckpt_every=1), "procedural", tmp_path / "pre", progress=False)
    rc, err = _cli(capsys, "--data", "procedural:16", "--out", str(tmp_path / "ft"), "--init-from",
                   str(tmp_path / "pre"), "--max-steps", "1", "--no-progress", "--set", "eval_samples=0",
                   "--batch-size", "2", "--max-window", "60")
    assert rc == 0, err
    saved = json.loads((tmp_path / "ft" / "config.json").read_text())
    assert saved["train"]["split"] == "finetune"


def test_cli_resumes_a_run_whose_config_json_predates_checkpoint_format_2(tmp_path, capsys):
    """A run folder written before format 2 names the dead model options (inert) in config.json:
    --resume converts it as its checkpoints are converted, and continues."""
    train(_tiny(max_steps=1, ckpt_every=1, eval_samples=0), "procedural", tmp_path / "run", progress=False)
    cj = tmp_path / "run" / "config.json"
    d = json.loads(cj.read_text())
    d["model"]["encoder"].update(point_tokens=False, point_freqs=8)
    d["model"]["decoder"].update(anchor_source="vertices", anchor_closed=False, anchor_closed_nats=12.0)
    cj.write_text(json.dumps(d))
    rc, err = _cli(capsys, "--out", str(tmp_path / "run"), "--resume", "--max-steps", "2", "--no-progress")
    assert rc == 0, err
    assert [s for s, _, _ in _losses(tmp_path / "run")] == [1, 2]
    d["model"]["decoder"]["anchor_closed"] = True  # an option that was on: refused by name
    cj.write_text(json.dumps(d))
    rc, err = _cli(capsys, "--out", str(tmp_path / "run"), "--resume", "--max-steps", "3", "--no-progress")
    assert rc == 2 and "config.json" in err and "anchor_closed" in err, err


def test_loader_workers_zero_and_one_read_the_same_lane(tmp_path):
    train(_tiny(max_steps=3, ckpt_every=3), "procedural", tmp_path / "w0", progress=False)
    train(_tiny(max_steps=3, ckpt_every=3, workers=1), "procedural", tmp_path / "w1", progress=False)
    assert _losses(tmp_path / "w0") == _losses(tmp_path / "w1")


def test_resume_with_two_loader_workers_and_a_token_budget_is_exact(tmp_path):
    """Two worker processes own one lane each; the resumed loader (its first step on the other
    worker) continues both lanes where the checkpoint's data position says."""
    cfg = _tiny(max_steps=5, ckpt_every=2, workers=2, token_budget=150, batch_size=3)
    train(cfg, "procedural", tmp_path / "a", progress=False)
    train(cfg, "procedural", tmp_path / "b", progress=False, on_step=lambda done: done >= 3)
    summary = train(cfg, "procedural", tmp_path / "b", progress=False, resume=True)
    assert summary["start"] == 2
    assert _losses(tmp_path / "a") == _losses(tmp_path / "b")


def test_resume_with_another_model_config_is_refused(tmp_path):
    train(_tiny(max_steps=2, ckpt_every=2), "procedural", tmp_path / "r", progress=False)
    other = named_run_config("flat-tiny")
    other.train.max_steps = 4
    with pytest.raises(ValueError, match="model config differs"):
        train(other, "procedural", tmp_path / "r", progress=False, resume=True)


def test_ranks_and_workers_take_disjoint_lanes_that_cover_every_record():
    src = ProceduralSource("pretrain", 48)
    cfg = SampleConfig(n_vertex_points=16, n_edge_points=16, max_window=64, augment=False)
    world, workers, bs, accum = 3, 2, 2, 2
    streams = [BatchStream(src, cfg, batch_size=bs, grad_accum=accum, rank=r, world=world, workers=workers,
                           shuffle_buffer=4) for r in range(world)]
    lanes = streams[0].lane_units
    assert len(lanes) == world * workers
    units = np.concatenate(lanes)
    assert sorted(units) == list(range(len(src)))  # disjoint and complete
    steps = 2 * max(len(x) for x in lanes)
    seen: dict[int, list[int]] = {lane: [] for lane in range(world * workers)}
    for r, st in enumerate(streams):
        for step in range(steps):
            lane = r * workers + step % workers
            for micro in st.samples(step):
                assert len(micro) == bs
                seen[lane] += [g for _, g, _ in micro]
    for lane, gids in seen.items():
        assert set(gids) <= set(lanes[lane].tolist())  # a lane reads only its own units
        n = len(lanes[lane])
        for e in range(len(gids) // n):  # each epoch of a lane visits its records once
            assert sorted(gids[e * n : (e + 1) * n]) == sorted(lanes[lane].tolist())


def test_augmented_samples_stay_canonical_and_in_frame():
    rec, _ = procedural_records(3)[1]
    cfg = SampleConfig(n_vertex_points=64, n_edge_points=64, max_window=48, augment=True, jitter=0.0)
    for epoch in range(4):
        s = make_sample(rec, cfg, epoch, 0)
        tok = s["tokens"]
        assert s["start"] % 6 == 0 and len(tok) <= 48
        assert tok[0] == BOS or s["start"] > 0
        q = decode(np.concatenate([[BOS], tok[1:]]))  # token 0 is BOS or the previous segment's last
        assert len(q) > 0
        assert np.array_equal(canonical_segments(q)[0], q)  # still sorted, lower endpoint first
        assert np.all(np.abs(s["points"][:, :3]) <= 1.0 + 1e-5)
    # fresh points every epoch, same points for the same epoch
    a, b, c = (make_sample(rec, cfg, e, 0)["points"] for e in (0, 0, 1))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def _write_fake_out(root: Path, records, *, view: bool = False) -> None:
    """A data-engine OUT folder in the agreed schema: shards/*.parquet + index.duckdb splits."""
    import duckdb
    import pyarrow as pa
    import pyarrow.parquet as pq

    (root / "shards").mkdir(parents=True)
    rows = [r for r, _ in records]
    table = pa.table({
        "asset_id": [r.asset_id for r in rows],
        "tokens": pa.array([r.tokens.astype(np.uint16) for r in rows], type=pa.list_(pa.uint16())),
        "n_tokens": [len(r.tokens) for r in rows],
        "vertices": pa.array([r.vertices.reshape(-1) for r in rows], type=pa.list_(pa.float32())),
        "faces": pa.array([r.faces.reshape(-1).astype(np.int32) for r in rows], type=pa.list_(pa.int32())),
        "R": [r.r for r in rows],
    })
    half = len(rows) // 2
    pq.write_table(table.slice(0, half), root / "shards" / "shard-00000.parquet")
    pq.write_table(table.slice(half), root / "shards" / "shard-00001.parquet")
    con = duckdb.connect(str(root / "index.duckdb"))
    con.execute("CREATE TABLE splits (asset_id VARCHAR, split VARCHAR)")
    con.executemany("INSERT INTO splits VALUES (?, ?)", [(r.asset_id, s) for r, ss in records for s in ss])
    if view:  # as `seamgpt data index` writes it: a view over the completed shards, absolute paths
        files = ", ".join(f"'{p}'" for p in sorted((root / "shards").resolve().glob("*.parquet")))
        con.execute(f"CREATE VIEW samples AS SELECT * FROM read_parquet([{files}])")
    con.close()


def test_shard_source_reads_a_split_joined_on_asset_id(tmp_path):
    records = procedural_records(16)
    _write_fake_out(tmp_path, records)
    _write_fake_out(tmp_path / "with_view", records, view=True)
    for split in ("pretrain", "finetune", "val"):
        want = sorted(r.asset_id for r, ss in records if split in ss)
        for root in (tmp_path, tmp_path / "with_view"):
            src = ShardSource(root, split)
            assert [src[i].asset_id for i in range(len(src))] == want
    src = ShardSource(tmp_path, "val")
    by_id = {r.asset_id: r for r, _ in records}
    got = src[0]
    ref = by_id[got.asset_id]
    assert np.array_equal(got.tokens, ref.tokens) and np.array_equal(got.faces, ref.faces)
    assert got.tokens[0] == BOS and got.tokens[-1] == EOS
    cfg = _tiny(max_steps=2, ckpt_every=2, eval_every=2)
    summary = train(cfg, str(tmp_path), tmp_path / "run", progress=False)
    assert np.isfinite(summary["val_loss"])


def _cli(capsys, *args):
    """`seamgpt train ARGS` in this process: (exit status, stderr)."""
    from seamgpt.cli import main

    rc = main(["train", *args])
    return rc, capsys.readouterr().err


def test_cli_errors_name_the_file_and_reason(tmp_path, capsys):
    rc, err = _cli(capsys, "--data", str(tmp_path), "--out", str(tmp_path / "run"), "--max-steps", "1")
    assert rc == 2 and "index.duckdb" in err and str(tmp_path) in err
    bad = tmp_path / "cfg.json"
    bad.write_text('{"model": "tiny", "train": {"lr": -1}}')
    rc, err = _cli(capsys, "--config", str(bad), "--out", str(tmp_path / "run"))
    assert rc == 2 and "cfg.json" in err and "lr" in err
    rc, err = _cli(capsys, "--out", str(tmp_path / "run"), "--set", "nope=1")
    assert rc == 2 and "nope" in err
    bad.write_text("{oops")
    rc, err = _cli(capsys, "--config", str(bad), "--out", str(tmp_path / "run"))
    assert rc == 2 and "cfg.json" in err and "JSON" in err


def test_config_file_with_base_and_overrides(tmp_path):
    p = tmp_path / "c.json"
    p.write_text(json.dumps({"base": "tiny", "model": {"decoder": {"mid": 3}}, "train": {"lr": 0.01}}))
    cfg = load_run_config(str(p))
    assert cfg.model.decoder.mid == 3 and cfg.train.lr == 0.01 and cfg.model.decoder.width == 64


@pytest.mark.parametrize("name", ["tiny", "small", "medium", "paper", "flat-tiny", "flat-small", "flat-medium", "flat-paper"])
def test_named_configs_are_valid_and_round_trip(name):
    from seamgpt.train.config import RunConfig

    cfg = named_run_config(name)
    assert RunConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))).to_dict() == cfg.to_dict()
    assert cfg.train.max_window <= cfg.model.decoder.max_positions


# ------------------------------------------------------------------ run record and resume guards

_SMALL = ["--batch-size", "2", "--max-window", "60", "--no-progress", "--set", "eval_samples=0",
          "--ckpt-every", "2", "--log-every", "1"]


def test_resume_uses_the_recorded_data_and_refuses_contradicting_flags(tmp_path, capsys):
    run = tmp_path / "run"
    rc, err = _cli(capsys, "--data", "procedural:16", "--out", str(run), "--max-steps", "2", *_SMALL)
    assert rc == 0, err
    assert json.loads((run / "run.json").read_text())["data"] == "procedural:16"
    rc, err = _cli(capsys, "--out", str(run), "--resume", "--data", "procedural:24", "--max-steps", "3")
    assert rc == 2 and "procedural:24" in err and "procedural:16" in err and "Traceback" not in err
    rc, err = _cli(capsys, "--out", str(run), "--resume", "--batch-size", "3", "--max-steps", "3")
    assert rc == 2 and "train.batch_size=3" in err and "the run has 2" in err
    rc, err = _cli(capsys, "--out", str(run), "--resume", "--set", "jitter=0.5", "--max-steps", "3")
    assert rc == 2 and "train.jitter" in err
    before = (run / "metrics.jsonl").read_text()
    rc, err = _cli(capsys, "--out", str(run), "--resume", "--max-steps", "4", "--eval-every", "50")
    assert rc == 0, err  # max_steps and eval cadence may change
    assert json.loads((run / "config.json").read_text())["train"]["max_steps"] == 4
    assert (run / "metrics.jsonl").read_text().startswith(before)
    # the same four steps straight through, on the data the run recorded (not the default procedural)
    rc, err = _cli(capsys, "--data", "procedural:16", "--out", str(tmp_path / "straight"), "--max-steps", "4",
                   *_SMALL)
    assert rc == 0, err
    assert _losses(run) == _losses(tmp_path / "straight")


def test_existing_run_folder_is_refused_without_resume_or_overwrite(tmp_path, capsys):
    run = tmp_path / "run"
    rc, err = _cli(capsys, "--data", "procedural:16", "--out", str(run), "--max-steps", "2", *_SMALL)
    assert rc == 0, err
    metrics = (run / "metrics.jsonl").read_text()
    rc, err = _cli(capsys, "--data", "procedural:16", "--out", str(run), "--max-steps", "1", *_SMALL)
    assert rc == 2 and "already holds a run" in err and "--resume" in err and "--overwrite" in err
    assert (run / "metrics.jsonl").read_text() == metrics  # nothing truncated
    assert json.loads((run / "checkpoints" / "latest").read_text())["step"] == 2
    rc, err = _cli(capsys, "--data", "procedural:16", "--out", str(run), "--max-steps", "1", "--overwrite", *_SMALL)
    assert rc == 0, err
    assert [s for s, _, _ in _losses(run)] == [1]
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["latest", "step_00000001"]


def test_device_cuda_on_a_cpu_torch_is_one_clear_line(tmp_path, capsys):
    if torch.cuda.is_available():
        pytest.skip("this torch sees a GPU")
    rc, err = _cli(capsys, "--out", str(tmp_path / "run"), "--device", "cuda", "--max-steps", "1")
    assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "--device cuda" in err and ("CPU-only" in err or "sees no GPU" in err)
    assert not (tmp_path / "run").exists()
    rc, err = _cli(capsys, "--out", str(tmp_path / "run"), "--device", "gpu0", "--max-steps", "1")
    assert rc == 2 and "not a torch device" in err


def _run_with_checkpoint(tmp_path) -> tuple:
    cfg = _tiny(max_steps=2, ckpt_every=2, eval_samples=0)
    train(cfg, "procedural:16", tmp_path / "r", progress=False)
    ck = tmp_path / "r" / "checkpoints" / "step_00000002"
    return cfg, ck


def test_data_position_is_restored_and_a_foreign_one_refused(tmp_path):
    cfg, ck = _run_with_checkpoint(tmp_path)
    state = json.loads((ck / "state.json").read_text())
    pos = state["data_position"]
    assert pos["step"] == 2 and pos["samples_seen"] == 4 and pos["lanes"] == [[4, 0, 4]]
    cfg.train.max_steps = 3
    for key, value in (("fingerprint", "0" * 16), ("lanes", [[4, 0, 4], [0, 0, 0]]), ("step", 1)):
        bad = json.loads(json.dumps(state))
        bad["data_position"][key] = value
        (ck / "state.json").write_text(json.dumps(bad))
        with pytest.raises(ValueError, match="data position"):
            train(cfg, "procedural:16", tmp_path / "r", progress=False, resume=True)
    # a position that sits one batch further on is honoured: the resumed step 3 reads samples 6..7,
    # which an uninterrupted run reads at step 4
    moved = json.loads(json.dumps(state))
    moved["data_position"]["lanes"] = [[6, 0, 6]]
    (ck / "state.json").write_text(json.dumps(moved))
    from seamgpt.train.data import BatchStream, open_source
    from seamgpt.train.data import SampleConfig

    st = BatchStream(open_source("procedural:16", "pretrain"), SampleConfig.for_run(cfg, augment=True), batch_size=2,
                     grad_accum=1)
    want = [g for _, g, _ in st.samples(3)[0]]
    st.restore(moved["data_position"])
    assert [g for _, g, _ in st.samples(2)[0]] == want
    train(cfg, "procedural:16", tmp_path / "r", progress=False, resume=True)  # accepted


@pytest.mark.parametrize("edit", ["drop_rng", "drop_numpy_rng", "optimizer_string", "not_an_object",
                                  "drop_torch_rng", "latest_outside"])
def test_hand_edited_checkpoint_gives_one_clear_line(tmp_path, capsys, edit):
    _, ck = _run_with_checkpoint(tmp_path)
    sj = ck / "state.json"
    state = json.loads(sj.read_text())
    if edit == "drop_rng":
        del state["rng"]
    elif edit == "drop_numpy_rng":
        del state["rng"]["numpy"]
    elif edit == "optimizer_string":
        state["optimizer"] = "adam"
    elif edit == "not_an_object":
        state = [1, 2]
    sj.write_text(json.dumps(state))
    if edit == "drop_torch_rng":
        from safetensors.torch import load_file, save_file

        tensors = load_file(str(ck / "state.safetensors"))
        del tensors["rng/torch"]
        save_file(tensors, str(ck / "state.safetensors"), metadata={"format": "seamgpt-checkpoint"})
    if edit == "latest_outside":
        outside = tmp_path / "elsewhere" / "step_00000002"
        outside.parent.mkdir()
        import shutil

        shutil.copytree(ck, outside)
        (ck.parent / "latest").write_text(json.dumps({"step": 2, "path": "../../elsewhere/step_00000002"}))
    capsys.readouterr()  # the first run's own lines
    rc, err = _cli(capsys, "--out", str(tmp_path / "r"), "--resume", "--max-steps", "3", "--no-progress")
    assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    want = {"drop_rng": "'rng'", "drop_numpy_rng": "rng.numpy", "optimizer_string": "'optimizer'",
            "not_an_object": "JSON object", "drop_torch_rng": "rng/torch", "latest_outside": "outside the run folder"}
    assert want[edit] in err, err
