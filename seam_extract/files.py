"""Writing files so that a reader never sees half of one, and JSON of numpy values.

    with atomic_path("out/summary.json") as tmp:   # tmp = out/.summary.json.tmp-PID
        tmp.write_text(...)                         # renamed over the target on success

Every writer of the project goes through `atomic_path`: the temporary name is a hidden sibling
(same folder, so the rename is atomic on one file system), unique per process, and is removed
when the body raises. Readers that list a folder skip names starting with ".".
"""

from __future__ import annotations

import hashlib
import os
import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np


def temp_sibling(path: str | Path) -> Path:
    """The temporary name `atomic_path` writes before renaming: .NAME.tmp-PID beside `path`."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


@contextmanager
def atomic_path(path: str | Path, *, fsync: bool = False, replace_dir: bool = False) -> Iterator[Path]:
    """Yield a temporary sibling of `path` to write (a file, or a folder the body makes); on
    success rename it over `path`, on an exception remove it. `fsync`: flush a file to disk
    before the rename. `replace_dir`: an existing folder at `path` is removed first (a folder
    cannot be renamed over a non-empty one)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_sibling(path)
    if tmp.is_dir():
        shutil.rmtree(tmp)
    try:
        yield tmp
        if fsync and tmp.is_file():
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
        if replace_dir and path.is_dir():
            shutil.rmtree(path)
        os.replace(tmp, path)
    except BaseException:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)
        raise


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process: alive
        return True
    return True


def remove_stale_temps(path: str | Path) -> list[Path]:
    """Remove the temporary siblings of `path` (.NAME.tmp-PID and anything after it, a DuckDB
    write-ahead log .NAME.tmp-PID.wal included) left by processes that no longer run: a write
    killed with SIGKILL, or a disk that filled. A live writer's are left alone. Returns what was
    removed."""
    path = Path(path)
    gone = []
    if not path.parent.is_dir():
        return gone
    for p in path.parent.glob(f".{path.name}.tmp-*"):  # NAME may be a glob: "step_*"
        pid = p.name.rsplit(".tmp-", 1)[1].split(".", 1)[0]
        if not pid.isdigit() or _pid_alive(int(pid)) and int(pid) != os.getpid():
            continue
        try:
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
            gone.append(p)
        except OSError:
            pass
    return gone


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def json_default(x):
    """`json.dumps(..., default=json_default)`: numpy scalars and arrays as Python values."""
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def file_sha256(path: str | Path) -> str:
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()
