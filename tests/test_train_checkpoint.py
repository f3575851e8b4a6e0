"""Checkpoints: round trip of every named state, atomic layout, clear errors, no unpickling."""

from __future__ import annotations

import json

import pytest
import torch

from seamgpt.train.checkpoint import (
    CheckpointError,
    latest_checkpoint,
    load_checkpoint,
    load_model,
    load_weights,
    restore_training_state,
    save_checkpoint,
)
from seamgpt.train.config import RunConfig, named_run_config
from seamgpt.train.model import SeamGPT


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _trained_state(seed: int = 0):
    cfg = named_run_config("tiny")
    torch.manual_seed(seed)
    model = SeamGPT(cfg.model)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min(1.0, (s + 1) / 10))
    for _ in range(2):  # non-trivial Adam moments and scheduler position
        for p in model.parameters():
            p.grad = torch.randn_like(p)
        opt.step()
        sched.step()
    return cfg, model, opt, sched


def test_round_trip_restores_weights_optimizer_scheduler_and_rng(tmp_path):
    cfg, model, opt, sched = _trained_state()
    torch.manual_seed(123)
    path = save_checkpoint(tmp_path, step=7, config=cfg.to_dict(), model=model, optimizer=opt, scheduler=sched,
                           data_position={"samples_seen": 56, "epoch": 1})
    expected_draw = torch.rand(5)
    assert latest_checkpoint(tmp_path) == path

    cfg2 = RunConfig.from_dict(load_checkpoint(path).config)
    assert cfg2.to_dict() == cfg.to_dict()
    torch.manual_seed(999)
    model2 = SeamGPT(cfg2.model)
    opt2 = torch.optim.Adam(model2.parameters(), lr=1e-3)
    sched2 = torch.optim.lr_scheduler.LambdaLR(opt2, lambda s: min(1.0, (s + 1) / 10))
    ck = load_checkpoint(tmp_path)
    assert ck.step == 7
    load_weights(model2, ck)
    pos = restore_training_state(ck, opt2, sched2)
    assert pos == {"samples_seen": 56, "epoch": 1}
    for (n, a), b in zip(model.state_dict().items(), model2.state_dict().values()):
        assert torch.equal(a, b), n
    s1, s2 = opt.state_dict(), opt2.state_dict()
    for pid in s1["state"]:
        for key in s1["state"][pid]:
            assert torch.equal(torch.as_tensor(s1["state"][pid][key]), torch.as_tensor(s2["state"][pid][key]))
    assert sched2.last_epoch == sched.last_epoch and sched2.get_last_lr() == sched.get_last_lr()
    assert torch.equal(torch.rand(5), expected_draw)  # RNG continues where it was saved


def test_layout_is_atomic_and_pruned(tmp_path):
    cfg, model, opt, sched = _trained_state()
    for step in (1, 2, 3, 4):
        save_checkpoint(tmp_path, step=step, config=cfg.to_dict(), model=model, optimizer=opt, keep=2)
    root = tmp_path / "checkpoints"
    names = sorted(p.name for p in root.iterdir())
    assert names == ["latest", "step_00000003", "step_00000004"]  # no temporaries left behind
    assert json.loads((root / "latest").read_text())["step"] == 4
    # the weights file alone is enough for inference: config rides in the safetensors header
    m, cfg_loaded = load_model(root / "step_00000004" / "model.safetensors")
    assert cfg_loaded.model == cfg.model and not m.training
    # a stale pointer falls back to scanning the complete checkpoints
    (root / "latest").write_text("{not json")
    assert latest_checkpoint(tmp_path).name == "step_00000004"


def test_truncated_weights_fail_with_the_file_name(tmp_path):
    cfg, model, opt, _ = _trained_state()
    path = save_checkpoint(tmp_path, step=1, config=cfg.to_dict(), model=model, optimizer=opt)
    w = path / "model.safetensors"
    w.write_bytes(w.read_bytes()[: w.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="model.safetensors"):
        load_checkpoint(path)


def test_garbage_and_foreign_files_are_refused(tmp_path):
    bad = tmp_path / "model.safetensors"
    bad.write_bytes(b"\x80\x04\x95 definitely a pickle, not safetensors")
    with pytest.raises(CheckpointError, match="not a readable safetensors"):
        load_checkpoint(bad)
    from safetensors.torch import save_file

    foreign = tmp_path / "other.safetensors"
    save_file({"w": torch.zeros(2)}, str(foreign))
    with pytest.raises(CheckpointError, match="not a seamgpt checkpoint"):
        load_checkpoint(foreign)
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "missing")
    empty = tmp_path / "empty_run"
    empty.mkdir()
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(empty)


def test_mismatched_model_fails_with_a_clear_message(tmp_path):
    cfg, model, opt, _ = _trained_state()
    save_checkpoint(tmp_path, step=1, config=cfg.to_dict(), model=model, optimizer=opt)
    other = SeamGPT(named_run_config("flat-tiny").model)
    with pytest.raises(CheckpointError, match="does not match the model config"):
        load_weights(other, load_checkpoint(tmp_path))


def test_state_of_another_step_is_refused(tmp_path):
    cfg, model, opt, _ = _trained_state()
    a = save_checkpoint(tmp_path, step=1, config=cfg.to_dict(), model=model, optimizer=opt)
    b = save_checkpoint(tmp_path, step=2, config=cfg.to_dict(), model=model, optimizer=opt)
    (b / "state.json").write_text((a / "state.json").read_text())
    with pytest.raises(CheckpointError, match="step mismatch"):
        load_checkpoint(b)


def test_weights_only_file_cannot_resume(tmp_path):
    cfg, model, opt, _ = _trained_state()
    path = save_checkpoint(tmp_path, step=1, config=cfg.to_dict(), model=model, optimizer=opt)
    lone = tmp_path / "lone"
    lone.mkdir()
    (lone / "model.safetensors").write_bytes((path / "model.safetensors").read_bytes())
    ck = load_checkpoint(lone / "model.safetensors")
    with pytest.raises(CheckpointError, match="weights only"):
        restore_training_state(ck, opt)


# ------------------------------------------------------------------------- format 1 -> 2


def _format1(path, model_state, *, encoder=None, decoder=None, drop=()):
    """A weights file as format 1 wrote it: version "1", the dead options in its config."""
    from safetensors.torch import save_file

    from seamgpt.train.checkpoint import FORMAT

    cfg = named_run_config("tiny").to_dict()
    cfg["model"]["encoder"].update({"point_tokens": False, "point_freqs": 8, **(encoder or {})})
    cfg["model"]["decoder"].update({"anchor_source": "vertices", "anchor_closed": False, "anchor_closed_nats": 12.0,
                                    **(decoder or {})})
    for part, key in drop:
        del cfg["model"][part][key]
    save_file(model_state, str(path), metadata={"format": FORMAT, "version": "1", "step": "3", "config": json.dumps(cfg)})
    return path


def test_format1_files_are_converted_on_load_and_exported_as_format2(tmp_path):
    from safetensors import safe_open

    from seamgpt.train.checkpoint import VERSION
    from seamgpt.train.shipped import export_weights

    assert VERSION == 2
    cfg = named_run_config("tiny")
    torch.manual_seed(0)
    model = SeamGPT(cfg.model).eval()
    state = {k: v.contiguous() for k, v in model.state_dict().items()}
    old = _format1(tmp_path / "v1.safetensors", state)
    m2, cfg2 = load_model(old)
    assert cfg2.model.to_dict() == cfg.model.to_dict()
    assert all(torch.equal(a, b) for a, b in zip(model.state_dict().values(), m2.state_dict().values()))
    assert load_checkpoint(old, weights_only=True).config["model"] == cfg.model.to_dict()
    out = tmp_path / "v2.safetensors"
    export_weights(old, out, dtype="float32")
    with safe_open(str(out), framework="pt") as fh:
        meta = fh.metadata()
    assert meta["version"] == "2" and json.loads(meta["config"])["model"] == cfg.model.to_dict()
    assert load_model(out)[1].model.to_dict() == cfg.model.to_dict()
    # a key format 1 lacks predates its option and meant format 1's default: no anchor_adjacent
    # was a model without the neighbour bias (and without its parameter)
    no_adj = {k: v for k, v in state.items() if k != "decoder.anchor_adj_bias"}
    m3, cfg3 = load_model(_format1(tmp_path / "old.safetensors", no_adj, drop=[("decoder", "anchor_adjacent")]))
    assert cfg3.model.decoder.anchor_adjacent == 0 and not hasattr(m3.decoder, "anchor_adj_bias")
    # anchor_match -1 without the anchor head is inert: the default stands in
    plain = named_run_config("tiny")
    plain.model.decoder.anchor_pointer, plain.model.decoder.anchor_adjacent = False, 0
    torch.manual_seed(0)
    ps = {k: v.contiguous() for k, v in SeamGPT(plain.model).state_dict().items()}
    got = load_model(_format1(tmp_path / "plain.safetensors", ps, decoder={
        "anchor_pointer": False, "anchor_adjacent": 0, "anchor_match": -1, "anchor_source": "points"}))[1]
    assert got.model.to_dict() == plain.model.to_dict()


@pytest.mark.parametrize("encoder, decoder, named", [
    ({"point_tokens": True}, {}, "point_tokens"),
    ({}, {"anchor_source": "points"}, "anchor_source"),
    ({}, {"anchor_closed": True}, "anchor_closed"),
    ({}, {"anchor_match": -1}, "anchor_match"),
])
def test_format1_with_a_dead_option_on_is_refused_in_one_line(tmp_path, encoder, decoder, named):
    path = _format1(tmp_path / "v1.safetensors", {"x": torch.zeros(1)}, encoder=encoder, decoder=decoder)
    for load in (lambda: load_model(path), lambda: load_checkpoint(path, weights_only=True)):
        with pytest.raises(CheckpointError) as exc:
            load()
        msg = str(exc.value)
        assert "\n" not in msg and str(path) in msg and named in msg and "retrain" in msg


def test_an_unknown_format_version_is_refused(tmp_path):
    from safetensors.torch import save_file

    from seamgpt.train.checkpoint import FORMAT

    p = tmp_path / "v9.safetensors"
    save_file({"x": torch.zeros(1)}, str(p), metadata={"format": FORMAT, "version": "9", "step": "1",
                                                     "config": json.dumps(named_run_config("tiny").to_dict())})
    with pytest.raises(CheckpointError, match="format version '9'"):
        load_model(p)
