"""What a build runs: the spec, the manifest in OUT, the shard plan, and which shards are done.

    python -c "from seamgpt.pipeline.plan import read_spec_arg, plan_shards; print(read_spec_arg('manifests/demo.toml').build)"

Shard k holds manifest rows [k * shard_rows, (k + 1) * shard_rows) of the asset_id order, so
names and contents depend only on the manifest and the spec; a shard counts as done when its
completion marker names the sizes of both its files (`shard_done`). The main path is
pipeline/build.py's `run_build`.
"""

from __future__ import annotations

import json
import os
import socket
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa

from seamgpt.pipeline.spec import BuildSpec, default_spec_for_manifest, load_spec
from seamgpt.seam_extract.files import write_text_atomic


class BuildError(ValueError):
    """A build that cannot start or finish; the message names the file and the reason."""


def shard_name(k: int) -> str:
    return f"shard-{k:05d}"


def read_spec_arg(spec_path: str | Path) -> BuildSpec:
    """A TOML spec, or a manifest Parquet file (built with the default spec)."""
    p = Path(spec_path)
    if p.suffix.lower() == ".parquet":
        if not p.is_file():
            raise BuildError(f"{p}: no such file")
        return default_spec_for_manifest(p)
    return load_spec(p)


def prepare_manifest(spec: BuildSpec, out: Path, log=print) -> pa.Table:
    """Scan the spec's sources into OUT/manifest.parquet and OUT/manifest.missing.parquet
    (reused when present), the spec's `where` applied (pipeline.manifest.sources.manifest_for_spec)."""
    from seamgpt.pipeline.manifest.sources import manifest_for_spec

    return manifest_for_spec(spec, out, log=log)


# Manifest columns the per-asset work reads (raw metadata stays in the manifest and the index).
ROW_COLUMNS = ("asset_id", "source", "source_uid", "path", "file_type", "license")


@dataclass
class ShardTask:
    shard: int
    name: str
    offset: int  # first manifest row (asset_id order)
    length: int

    def rows(self, manifest: pa.Table) -> list[dict]:
        # materialised per shard: a 1.9M-row manifest never becomes one list of dicts
        return manifest.slice(self.offset, self.length).select(list(ROW_COLUMNS)).to_pylist()


def plan_shards(manifest: pa.Table, shard_rows: int) -> list[ShardTask]:
    n = manifest.num_rows
    return [ShardTask(k, shard_name(k), i, min(shard_rows, n - i)) for k, i in enumerate(range(0, n, shard_rows))]


def shard_done(out: Path, name: str) -> bool:
    marker = out / "_done" / f"{name}.json"
    if not marker.is_file():
        return False
    try:
        m = json.loads(marker.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    for key, sub, prefix in (("shard_bytes", "shards", "shard"), ("reject_bytes", "rejects", "rejects")):
        f = out / sub / f"{name.replace('shard', prefix, 1)}.parquet"
        if not f.is_file() or f.stat().st_size != m.get(key):
            return False
    return True


def check_out(spec: BuildSpec, out: Path) -> None:
    """Make OUT and record the spec in OUT/spec.json; refuse an OUT built with another spec."""
    out.mkdir(parents=True, exist_ok=True)
    sp = out / "spec.json"
    record = {"content_hash": spec.content_hash, "spec": spec.to_dict(), "spec_path": spec.spec_path}
    if sp.is_file():
        try:
            old = json.loads(sp.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise BuildError(f"{sp}: unreadable ({exc}); remove OUT or pick another") from None
        if old.get("content_hash") != spec.content_hash:
            raise BuildError(f"{out}: built with another spec (hash {old.get('content_hash')} != {spec.content_hash}); use a new OUT")
    write_text_atomic(sp, json.dumps(record, indent=1, sort_keys=True))


@contextmanager
def build_lock(out: Path):
    """Hold OUT/.build.lock (an exclusive flock) for the build: a second `data build` into the
    same OUT is refused at once, by name, instead of dying on the first one's temporary files
    (or removing them as stale). The lock goes with the process, however it ends."""
    import fcntl

    out.mkdir(parents=True, exist_ok=True)
    path = out / ".build.lock"
    fh = open(path, "a+")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.seek(0)
        holder = fh.read().strip() or "another process"
        fh.close()
        raise BuildError(f"{out}: another `seamgpt data build` ({holder}) is building into this folder; wait for it "
                         "to finish, or give this one another -o") from None
    try:
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()} on {socket.gethostname()}")
        fh.flush()
        yield
    finally:
        fh.close()


def remove_stale_temps(out: Path) -> None:
    """Temporary files of a killed run (never read: only renamed files count)."""
    for sub in ("", "shards", "rejects", "_done", "demo_assets"):
        d = out / sub
        if d.is_dir():
            for p in d.glob(".*.tmp*"):
                try:
                    p.unlink()
                except OSError:
                    pass
