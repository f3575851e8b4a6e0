"""The one checkpoint module, used by `train/` and `infer/`.

    python -c "from seamgpt.train.checkpoint import load_model; print(load_model('runs/tiny')[1])"

A checkpoint is a folder `RUN_DIR/checkpoints/step_XXXXXXXX/` holding
    model.safetensors   weights; its metadata header carries the run config (JSON) and the step,
                        so this one file is enough for inference (`--ckpt model.safetensors`)
    state.safetensors   optimizer tensors (Adam moments, step counts) and RNG byte states
    state.json          step, optimizer hyper-parameters, scheduler state, data position, RNG
                        state of numpy / python, run config, format version
Both carry the format version (`VERSION`): a file of format 1 (before the dead model options
were deleted) loads through `upgrade_config`, and is refused in one line where its model used
an option that is gone; every file written now is format 2.
It is written under a temporary name and renamed, and `RUN_DIR/checkpoints/latest` (also
replaced atomically) names the newest complete one, so a run killed at any moment leaves either
the previous or the new checkpoint, never half of one. Nothing here unpickles: weights and
states are safetensors, everything else is JSON.
"""

from __future__ import annotations

import json
import os
import random
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from seamgpt.seam_extract.files import atomic_path, json_default, remove_stale_temps, write_text_atomic

FORMAT = "seamgpt-checkpoint"
# 2: the dead model options are gone and the config defaults are the trained model. A format-1
# file still loads: its config is converted on read (`upgrade_config`), never rewritten on disk.
VERSION = 2


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt or does not match the model; message names the file."""


# Format 1's defaults where format 2's differ (a key a format-1 file lacks predates it, and meant
# this value), and its options that are gone.
_V1_DEFAULTS = {
    "encoder": {"logvar_init": 0.0, "point_tokens": False, "point_freqs": 8},
    "decoder": {"value_freqs": 0, "pointer": False, "anchor_pointer": False, "anchor_radius": 16, "anchor_max": 2048,
                "anchor_sigma": 4.0, "anchor_source": "points", "anchor_match": -1, "pointer_order": False,
                "anchor_closed": False, "anchor_closed_nats": 12.0, "anchor_adjacent": 0},
}
_V1_DEAD = {"encoder": ("point_tokens", "point_freqs"), "decoder": ("anchor_source", "anchor_closed", "anchor_closed_nats")}


def names_format1_options(config: dict) -> bool:
    """Whether a run config dict still names an option format 2 deleted (a config.json written
    before format 2); such a dict is read through `upgrade_config(config, 1, ...)`."""
    m = config.get("model") if isinstance(config, dict) else None
    return isinstance(m, dict) and any(isinstance(m.get(part), dict) and any(k in m[part] for k in keys)
                                       for part, keys in _V1_DEAD.items())


def format_version(meta: dict, where: Path) -> int:
    """The format version a weights header (or state.json) names; 1 where it names none."""
    v = meta.get("version", 1)
    try:
        v = int(v)
    except (TypeError, ValueError):
        v = None
    if v not in (1, VERSION):
        raise CheckpointError(f"{where}: checkpoint format version {meta.get('version')!r}; this seamgpt reads 1 and "
                              f"{VERSION} (a newer file wants a newer seamgpt)")
    return v


def upgrade_config(config: dict, version: int, where: Path) -> dict:
    """A run config dict (`RunConfig.to_dict()` shape) of format `version` as this code reads it.
    Format 1: its missing model keys get format 1's defaults, then its dead options are dropped
    where they hold their inert value or the one that stayed (anchors from the mesh's vertices);
    one that is on, with a path that no longer exists, is a CheckpointError naming `where` and
    what to do."""
    m = config.get("model") if isinstance(config, dict) else None
    if version == VERSION or not isinstance(m, dict) or not all(isinstance(m.get(p), dict) for p in _V1_DEFAULTS):
        return config  # not a model table: RunConfig.from_dict names what is wrong
    enc, dec = ({**_V1_DEFAULTS[p], **m[p]} for p in ("encoder", "decoder"))
    anchors = bool(dec["anchor_pointer"])
    match_off = isinstance(dec["anchor_match"], (int, float)) and dec["anchor_match"] < 0
    gone = []
    if enc["point_tokens"]:
        gone.append("encoder.point_tokens (the decoder reading every point beside the latents)")
    if anchors and dec["anchor_source"] != "vertices":
        gone.append(f"decoder.anchor_source={dec['anchor_source']!r} (anchors from the jittered vertex points)")
    elif anchors and dec["anchor_closed"]:
        gone.append("decoder.anchor_closed (the token head's share cut where the anchors are the whole vertex set)")
    if anchors and match_off:
        gone.append("decoder.anchor_match=-1 (anchors without the prefix rule)")
    if gone:
        raise CheckpointError(f"{where}: a format-1 model with {'; '.join(gone)}, which this seamgpt no longer has; "
                              f"retrain it (the presets are the trained model), or load it with a seamgpt from "
                              f"before checkpoint format 2")
    for part, d in (("encoder", enc), ("decoder", dec)):
        for key in _V1_DEAD[part]:
            del d[key]
    if match_off:
        del dec["anchor_match"]  # -1 without the anchor head: inert, the default stands in
    return {**config, "model": {**m, "encoder": enc, "decoder": dec}}


@dataclass
class Checkpoint:
    path: Path  # the checkpoint folder (or the model.safetensors file for weights-only)
    step: int
    config: dict  # RunConfig.to_dict()
    model_state: dict  # name -> tensor
    state: dict | None  # state.json contents (None for a weights-only file)
    state_tensors: dict | None


# ------------------------------------------------------------------------------------- writing


def _optimizer_split(opt_state: dict) -> tuple[dict, dict]:
    """torch optimizer state_dict -> (tensors by 'opt/<param>/<key>', JSON-able rest)."""
    tensors, state_json = {}, {}
    for pid, st in opt_state["state"].items():
        entry = {}
        for key, val in st.items():
            if torch.is_tensor(val):
                tensors[f"opt/{pid}/{key}"] = val.detach().cpu().contiguous()
            else:
                entry[key] = val
        state_json[str(pid)] = entry
    groups = [{k: (list(v) if isinstance(v, tuple) else v) for k, v in g.items()} for g in opt_state["param_groups"]]
    return tensors, {"state": state_json, "param_groups": groups}


def _json_fields(d: dict) -> dict:
    """The entries of `d` that JSON can hold; the rest (e.g. LambdaLR's lr_lambdas: code) is
    rebuilt from the config on load."""
    out = {}
    for k, v in d.items():
        try:
            json.dumps(v, default=json_default)
        except TypeError:
            continue
        out[k] = v
    return out


def save_checkpoint(run_dir: Path, *, step: int, config: dict, model: torch.nn.Module,
                    optimizer: torch.optim.Optimizer | None = None, scheduler=None,
                    data_position: dict | None = None, keep: int = 3) -> Path:
    """Write checkpoint `step` atomically under run_dir/checkpoints; returns its folder."""
    root = Path(run_dir) / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"step_{step:08d}"
    # a save killed with SIGKILL (or whose disk filled) left its temporary folder behind
    remove_stale_temps(root / "step_*")
    remove_stale_temps(root / "latest")
    try:
        with atomic_path(final, replace_dir=True) as tmp:
            tmp.mkdir()
            _write_step(tmp, step, config, model, optimizer, scheduler, data_position)
        write_text_atomic(root / "latest", json.dumps({"step": step, "path": final.name}, indent=1))
    except (OSError, SafetensorError, RuntimeError) as exc:
        prev = latest_checkpoint(run_dir)
        kept = f"{root / 'latest'} still names {prev.name}" if prev is not None else "no earlier checkpoint"
        raise CheckpointError(f"{final}: cannot write the checkpoint ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__}); "
                              f"{kept}") from None
    _prune(root, keep)
    return final


def _write_step(tmp: Path, step: int, config: dict, model, optimizer, scheduler, data_position) -> None:
    meta = {"format": FORMAT, "version": str(VERSION), "step": str(step), "config": json.dumps(config)}
    weights = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    save_file(weights, str(tmp / "model.safetensors"), metadata=meta)
    tensors, opt_json = ({}, None)
    if optimizer is not None:
        tensors, opt_json = _optimizer_split(optimizer.state_dict())
    tensors["rng/torch"] = torch.get_rng_state()
    if torch.cuda.is_available():
        tensors["rng/cuda"] = torch.cuda.get_rng_state()
    save_file(tensors, str(tmp / "state.safetensors"), metadata={"format": FORMAT})
    py_state = random.getstate()
    state = {
        "format": FORMAT,
        "version": VERSION,
        "step": step,
        "config": config,
        "optimizer": opt_json,
        "scheduler": _json_fields(scheduler.state_dict()) if scheduler is not None else None,
        "data_position": data_position or {},
        "rng": {"numpy": np.random.get_state(legacy=False), "python": [py_state[0], list(py_state[1]), py_state[2]]},
    }
    with open(tmp / "state.json", "w") as fh:  # inside the temporary folder: renamed with it
        fh.write(json.dumps(state, indent=1, default=json_default))
        fh.flush()
        os.fsync(fh.fileno())


def _prune(root: Path, keep: int) -> None:
    done = sorted(p for p in root.glob("step_*") if p.is_dir())
    for p in done[:-keep]:
        shutil.rmtree(p, ignore_errors=True)


# ------------------------------------------------------------------------------------- reading


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint folder of a run, or None. A `latest` pointer that leads
    outside RUN_DIR/checkpoints is refused (CheckpointError); an unreadable or stale one falls
    back to scanning the complete checkpoints."""
    root = Path(run_dir) / "checkpoints"
    pointer = root / "latest"
    if pointer.is_file():
        try:
            name = json.loads(pointer.read_text())["path"]
        except (OSError, ValueError, KeyError, TypeError):
            name = None  # fall back to scanning: the pointer is only a shortcut
        if name is not None:
            if not isinstance(name, str) or not name:
                raise CheckpointError(f"{pointer}: 'path' must name a checkpoint folder, got {name!r}")
            p = root / name
            inside = p.resolve().parent == root.resolve() and Path(name).name == name
            if not inside:
                raise CheckpointError(f"{pointer}: points outside the run folder ({name}); refusing it "
                                      f"(a pointer names a step_* folder beside it)")
            if (p / "state.json").is_file():
                return p
    done = sorted(p for p in root.glob("step_*") if (p / "state.json").is_file())
    return done[-1] if done else None


def _resolve(path: Path) -> tuple[Path, Path | None]:
    """A run folder, a checkpoint folder or a model.safetensors -> (weights file, folder or None)."""
    path = Path(path)
    if path.is_dir():
        if (path / "model.safetensors").is_file():
            return path / "model.safetensors", path
        ck = latest_checkpoint(path)
        if ck is None:
            raise CheckpointError(f"{path}: no checkpoint found (expected model.safetensors or checkpoints/step_*)")
        return ck / "model.safetensors", ck
    if not path.exists():
        raise CheckpointError(f"{path}: checkpoint not found")
    return path, (path.parent if (path.parent / "state.json").is_file() else None)


def weights_file(path: str | Path) -> Path:
    """The model.safetensors a run folder, checkpoint folder or weights file names (a run: its latest)."""
    return _resolve(Path(path))[0]


def weights_config(path: str | Path):
    """The RunConfig recorded in the header of the weights `path` names (`weights_file`), checked
    and converted as `load_model` reads it; nothing but the header is read."""
    w = weights_file(path)
    return _header_config(w, weights_header(w)[0])


def load_checkpoint(path: Path, *, weights_only: bool = False, expect: dict | None = None) -> Checkpoint:
    """Read a checkpoint (run folder, checkpoint folder, or model.safetensors) without unpickling.
    `expect` ({name: shape}, a model's state_dict shapes): the header's tensors are compared
    with it before any tensor is read."""
    weights, folder = _resolve(path)
    meta, shapes = weights_header(weights)
    if expect is not None and meta.get("format") == FORMAT:
        bad = shape_mismatch({k: tuple(v) for k, v in expect.items()}, shapes)
        if bad:
            raise CheckpointError(f"{weights}: checkpoint does not match the model config ({bad})")
    try:
        model_state = load_file(str(weights))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{weights}: not a readable safetensors file ({exc})") from None
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{weights}: not a seamgpt checkpoint (metadata format={meta.get('format')!r})")
    try:
        config = json.loads(meta["config"])
        step = int(meta["step"])
    except (KeyError, ValueError) as exc:
        raise CheckpointError(f"{weights}: checkpoint metadata is incomplete ({exc})") from None
    config = upgrade_config(config, format_version(meta, weights), weights)
    state = state_tensors = None
    if folder is not None and not weights_only:
        sj, st = folder / "state.json", folder / "state.safetensors"
        try:
            state = json.loads(sj.read_text())
            state_tensors = load_file(str(st))
        except (OSError, ValueError, SafetensorError) as exc:
            raise CheckpointError(f"{folder}: corrupt training state ({exc})") from None
        if not isinstance(state, dict):
            raise CheckpointError(f"{sj}: training state must be a JSON object")
        if state.get("format") != FORMAT or state.get("step") != step:
            raise CheckpointError(f"{sj}: training state does not belong to {weights.name} (step mismatch)")
    return Checkpoint(Path(folder or weights), step, config, model_state, state, state_tensors)


def load_weights(model: torch.nn.Module, ck: Checkpoint) -> None:
    """Load weights strictly; a shape or name mismatch names the checkpoint and the first offenders."""
    differs = shape_mismatch({k: tuple(v.shape) for k, v in model.state_dict().items()},
                             {k: tuple(v.shape) for k, v in ck.model_state.items()})
    if differs:
        raise CheckpointError(f"{ck.path}: checkpoint does not match the model config ({differs})")
    model.load_state_dict(ck.model_state, strict=True)


def restore_training_state(ck: Checkpoint, optimizer: torch.optim.Optimizer, scheduler=None) -> dict:
    """Optimizer, scheduler and RNG state from `ck`; returns the data position. A state that is
    incomplete or hand-edited (a missing RNG entry, a wrong type) is a CheckpointError naming the
    file and the entry, never a traceback: resuming without it would not be exact."""
    if ck.state is None or ck.state_tensors is None:
        raise CheckpointError(f"{ck.path}: weights only; cannot resume training from it (use --init-from)")
    sj, st = ck.path / "state.json", ck.path / "state.safetensors"
    for key, kind in (("optimizer", (dict, type(None))), ("scheduler", (dict, type(None))), ("rng", dict),
                      ("data_position", dict)):
        if key not in ck.state:
            raise CheckpointError(f"{sj}: no {key!r} entry; cannot resume exactly from this checkpoint")
        if not isinstance(ck.state[key], kind):
            raise CheckpointError(f"{sj}: {key!r} has the wrong type ({type(ck.state[key]).__name__})")
    rng = ck.state["rng"]
    for key in ("numpy", "python"):
        if key not in rng:
            raise CheckpointError(f"{sj}: no rng.{key} entry (RNG state); cannot resume exactly")
    if "rng/torch" not in ck.state_tensors:
        raise CheckpointError(f"{st}: no 'rng/torch' entry (RNG state); cannot resume exactly")
    opt = ck.state["optimizer"]
    try:
        if opt is not None:
            state = {}
            for pid, entry in opt["state"].items():
                s = dict(entry)
                prefix = f"opt/{pid}/"
                for name, t in ck.state_tensors.items():
                    if name.startswith(prefix):
                        s[name[len(prefix):]] = t
                state[int(pid)] = s
            optimizer.load_state_dict({"state": state, "param_groups": opt["param_groups"]})
    except (ValueError, KeyError, TypeError, AttributeError, RuntimeError) as exc:
        raise CheckpointError(f"{sj}: optimizer state does not match ({type(exc).__name__}: {exc})") from None
    try:
        if scheduler is not None and ck.state.get("scheduler"):
            sd = scheduler.state_dict()
            sd.update(ck.state["scheduler"])
            scheduler.load_state_dict(sd)
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise CheckpointError(f"{sj}: scheduler state is invalid ({type(exc).__name__}: {exc})") from None
    try:
        torch.set_rng_state(ck.state_tensors["rng/torch"])
        if "rng/cuda" in ck.state_tensors and torch.cuda.is_available():
            torch.cuda.set_rng_state(ck.state_tensors["rng/cuda"])
    except (RuntimeError, TypeError) as exc:
        raise CheckpointError(f"{st}: RNG state rng/torch is invalid ({exc})") from None
    try:
        _set_np(rng["numpy"])
        v, internal, gauss = rng["python"]
        random.setstate((v, tuple(internal), gauss))
    except (ValueError, KeyError, TypeError, AttributeError, OverflowError) as exc:
        raise CheckpointError(f"{sj}: RNG state is invalid ({type(exc).__name__}: {exc})") from None
    return dict(ck.state["data_position"])


def _set_np(state: dict) -> None:
    bg = np.random.get_state(legacy=False)
    if not isinstance(state, dict) or state.get("bit_generator") != bg.get("bit_generator"):
        raise ValueError(f"rng.numpy is not a {bg.get('bit_generator')} state")
    inner = dict(state["state"])
    inner["key"] = np.asarray(inner["key"], dtype=np.uint32)
    np.random.set_state({**state, "state": inner})


# More blocks than any config of this code has by far: a header asking for them is refused
# before even a meta-device model is built (a million empty modules take minutes and GBs).
MAX_BLOCKS = 1024


def weights_header(weights: Path) -> tuple[dict, dict[str, tuple[int, ...]]]:
    """(metadata, {tensor name: shape}) of a safetensors file from its header alone: no tensor is read."""
    from safetensors import safe_open

    try:
        with safe_open(str(weights), framework="pt") as fh:
            meta = fh.metadata() or {}
            shapes = {k: tuple(fh.get_slice(k).get_shape()) for k in fh.keys()}
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{weights}: not a readable safetensors file ({exc})") from None
    return meta, shapes


def _header_config(weights: Path, meta: dict):
    """The RunConfig a weights file's header carries, checked; CheckpointError naming the file."""
    from seamgpt.train.config import RunConfig

    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{weights}: not a seamgpt checkpoint (metadata format={meta.get('format')!r})")
    try:
        d = json.loads(meta["config"])
        int(meta["step"])
    except (KeyError, ValueError, TypeError) as exc:
        raise CheckpointError(f"{weights}: checkpoint metadata is incomplete ({exc})") from None
    if not isinstance(d, dict):
        raise CheckpointError(f"{weights}: config in checkpoint is invalid (not a JSON object)")
    d = upgrade_config(d, format_version(meta, weights), weights)
    try:
        return RunConfig.from_dict(d)
    except (TypeError, ValueError, KeyError, AttributeError, OverflowError, RecursionError) as exc:
        raise CheckpointError(f"{weights}: config in checkpoint is invalid ({exc})") from None


def shape_mismatch(own: dict[str, tuple], theirs: dict[str, tuple]) -> str | None:
    """What differs between a model's tensor shapes and a checkpoint's, or None."""
    missing = sorted(set(own) - set(theirs))
    unexpected = sorted(set(theirs) - set(own))
    shapes = [k for k in own if k in theirs and tuple(own[k]) != tuple(theirs[k])]
    parts = []
    if missing:
        parts.append(f"missing {missing[:3]}")
    if unexpected:
        parts.append(f"unexpected {unexpected[:3]}")
    if shapes:
        k = shapes[0]
        parts.append(f"shape of {k}: checkpoint {tuple(theirs[k])} vs model {tuple(own[k])}")
    return "; ".join(parts) or None


def model_memory(cfg, *, batch: int = 1) -> dict:
    """{'parameters', 'parameter_bytes', 'activation_bytes', 'shapes'} of the model `cfg`
    describes, from a model built on the meta device (no memory behind its tensors)."""
    from seamgpt.train.model import SeamGPT, inference_activation_bytes

    m, d = cfg.model.encoder, cfg.model.decoder
    blocks = m.n_self_layers + d.n_layers
    if blocks > MAX_BLOCKS:
        raise ValueError(f"{blocks} attention blocks (encoder {m.n_self_layers}, decoder {d.n_layers}), over the "
                         f"{MAX_BLOCKS} any model of this code has")
    with torch.device("meta"):
        model = SeamGPT(cfg.model)
    n = sum(p.numel() for p in model.parameters())
    return {"parameters": n, "parameter_bytes": 4 * n, "activation_bytes": inference_activation_bytes(cfg.model, batch),
            "shapes": {k: tuple(v.shape) for k, v in model.state_dict().items()}}


def load_model(path: Path, device: str | torch.device = "cpu", memory_mb: int = 0):
    """(SeamGPT model in eval mode, RunConfig) from a run folder, checkpoint folder or model.safetensors.

    Nothing is allocated before the header has been checked: its config is validated, the
    model's parameters and one generation's activations are estimated from it (a meta-device
    build) and refused past `memory_mb` (0: no cap), and the header's tensor names and shapes
    are compared with that model's. Only then is the model built and the tensors read, one at
    a time, into it."""
    from seamgpt.train.model import SeamGPT

    weights, _ = _resolve(path)
    meta, shapes = weights_header(weights)
    cfg = _header_config(weights, meta)
    try:
        need = model_memory(cfg)
    except (ValueError, RuntimeError, OverflowError, MemoryError) as exc:
        raise CheckpointError(f"{weights}: config in checkpoint is invalid ({exc})") from None
    total = need["parameter_bytes"] + need["activation_bytes"]
    if memory_mb and total > memory_mb * (1 << 20):
        e, d = cfg.model.encoder, cfg.model.decoder
        raise CheckpointError(
            f"{weights}: its config (decoder width {d.width}, {d.n_layers} layers; encoder width {e.width}, {e.n_points} points) "
            f"needs about {total >> 20} MB ({need['parameters']:,} parameters: {need['parameter_bytes'] >> 20} MB; "
            f"activations {need['activation_bytes'] >> 20} MB), over the {memory_mb} MB cap (--memory-mb); refused before building it")
    bad = shape_mismatch(need["shapes"], shapes)
    if bad:
        raise CheckpointError(f"{weights}: checkpoint does not match its own config ({bad})")
    from safetensors import safe_open

    model = SeamGPT(cfg.model)
    own = model.state_dict()
    try:
        with safe_open(str(weights), framework="pt") as fh, torch.no_grad():
            for k in own:  # one tensor at a time: the peak is the model plus its largest tensor
                t = fh.get_tensor(k)
                if not (t.is_floating_point() or t.dtype == own[k].dtype):
                    raise CheckpointError(f"{weights}: tensor {k} is {t.dtype}, the model's is {own[k].dtype}")
                own[k].copy_(t)
                del t
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{weights}: tensor data unreadable ({exc})") from None
    return model.to(device).eval(), cfg
