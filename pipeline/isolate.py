"""Crash isolation: run the per-asset pipeline in a child process with a timeout.

    python -m pytest tests/test_pipeline.py -q -k isolat

`IsolatedRunner` keeps one child (`python -m seamgpt.pipeline.isolate`) alive across assets; it runs the
build's per-asset pipeline, or (task "fingerprint") only the load and the geometry descriptor of
pipeline.dedup, or (task "review") the cards of `data review`. Messages
are length-prefixed pickles over the child's stdin/stdout (the child's own prints go to
stderr). The child reports the stage it enters, so a segfault, an abort, a hang past the
timeout or a memory-limit kill becomes a reject record naming that stage; the child is then
replaced and the build goes on.
"""

from __future__ import annotations

import os
import pickle
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from seamgpt.pipeline.stages import reject_record

_HDR = struct.Struct("<Q")
# the child runs pipeline.stages.AssetPipeline, pipeline.dedup.FingerprintPipeline or pipeline.review.ReviewCard
TASKS = ("build", "fingerprint", "review")
STARTUP_TIMEOUT_S = 120.0  # a child's imports and pipeline set-up, before any asset's own timeout
# The folder that holds the seamgpt package (a checkout's root, or site-packages): the child runs
# there, with it first on PYTHONPATH, so it imports this same seamgpt whatever the working
# folder holds. (Not parents[1] of this file: installed, this file is seamgpt/pipeline/isolate.py.)
_REPO = str(Path(sys.modules[__package__.partition(".")[0]].__file__).resolve().parents[1])


def _send(fd: int, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    buf = _HDR.pack(len(data)) + data
    view = memoryview(buf)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _read_exact(fd: int, n: int, deadline: float | None) -> bytes | None:
    """n bytes from fd, or None on EOF; raises TimeoutError past the deadline."""
    chunks, got = [], 0
    while got < n:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            r, _, _ = select.select([fd], [], [], left)
            if not r:
                raise TimeoutError
        b = os.read(fd, min(n - got, 1 << 20))
        if not b:
            return None
        chunks.append(b)
        got += len(b)
    return b"".join(chunks)


def _recv(fd: int, deadline: float | None):
    hdr = _read_exact(fd, _HDR.size, deadline)
    if hdr is None:
        return None
    (n,) = _HDR.unpack(hdr)
    data = _read_exact(fd, n, deadline)
    if data is None:
        return None
    return pickle.loads(data)


class IsolatedRunner:
    """One long-lived child that runs a per-asset pipeline of `task` (TASKS) on manifest rows.
    Each child gets a temporary folder of its own (its TMPDIR), removed by the parent whenever
    the child ends, killed or not: a member extracted from an archive by a child that was
    killed mid-asset does not stay behind."""

    def __init__(self, spec, timeout_s: float | None = None, memory_mb: int | None = None, task: str = "build"):
        """spec: the build's pipeline.spec.BuildSpec, serialised only where it crosses into the
        child; timeout_s / memory_mb: per asset, by default the spec's build.asset_timeout_s /
        build.asset_memory_mb."""
        if task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {task!r}")
        self.task = task
        self.spec = spec
        self.timeout_s = float(spec.build.asset_timeout_s if timeout_s is None else timeout_s)
        self.memory_mb = int(spec.build.asset_memory_mb if memory_mb is None else memory_mb)
        self.tmp: str | None = None
        self.proc: subprocess.Popen | None = None
        self.restarts = 0
        self.peak_rss_kb = 0
        self.cpu_s = 0.0  # CPU seconds the children spent (user + system), imports included
        self.ready = False
        self._child_cpu = 0.0

    def _start(self) -> None:
        env = dict(os.environ)
        env["PYTHONPATH"] = _REPO + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        # one native thread per child: parallelism comes from workers, not BLAS
        for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            env[k] = "1"
        self._remove_tmp()
        self.tmp = tempfile.mkdtemp(prefix="seamgpt-child-")
        env["TMPDIR"] = self.tmp
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "seamgpt.pipeline.isolate"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
            cwd=_REPO,
            close_fds=True,
        )
        self._child_cpu = 0.0
        self.ready = False
        _send(self.proc.stdin.fileno(), ("init", self.spec.to_dict(), self.memory_mb, self.task))

    def _remove_tmp(self) -> None:
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None

    def _wait_ready(self) -> None:
        """Let a fresh child finish its imports before an asset's clock starts: on a loaded node
        start-up can take longer than a short per-asset timeout. A child that dies or stalls here
        is left to run(), which turns it into the asset's crash or timeout reject."""
        try:
            msg = _recv(self.proc.stdout.fileno(), time.monotonic() + max(STARTUP_TIMEOUT_S, self.timeout_s))
        except TimeoutError:
            return
        self.ready = msg is not None and msg[0] == "ready"

    def close(self) -> None:
        if self.proc is not None:
            try:
                _send(self.proc.stdin.fileno(), ("exit",))
                self.proc.wait(timeout=5)
            except (OSError, subprocess.TimeoutExpired, BrokenPipeError):
                self._kill()
            self.proc = None
        self._remove_tmp()

    def _kill(self) -> None:
        if self.proc is not None:
            try:
                self.proc.kill()
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                pass
            for s in (self.proc.stdin, self.proc.stdout):
                try:
                    s.close()
                except OSError:
                    pass
            self.proc = None
        self._remove_tmp()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def run(self, manifest_row: dict) -> tuple[str, dict, dict]:
        """-> ("sample", row, timing) or ("reject", record, timing); never raises for the asset."""
        if self.proc is None or self.proc.poll() is not None:
            self._kill()
            self._start()
        if not self.ready:
            self._wait_ready()
        stage = "load"
        t0 = time.monotonic()
        deadline = t0 + self.timeout_s
        try:
            _send(self.proc.stdin.fileno(), ("run", manifest_row))
            while True:
                msg = _recv(self.proc.stdout.fileno(), deadline)
                if msg is None:
                    rc = self.proc.wait(timeout=10)
                    self._kill()
                    self.restarts += 1
                    how = f"signal {signal.Signals(-rc).name}" if rc < 0 else f"exit status {rc}"
                    return "reject", reject_record(manifest_row, stage, "crash", f"isolated child died in stage {stage} ({how})"), {stage: time.monotonic() - t0}
                if msg[0] == "ready":
                    continue
                if msg[0] == "stage":
                    stage = msg[1]
                elif msg[0] == "result":
                    _, kind, payload, timing, rss, cpu = msg
                    self.peak_rss_kb = max(self.peak_rss_kb, rss)
                    self.cpu_s += cpu - self._child_cpu
                    self._child_cpu = cpu
                    return kind, payload, timing
        except TimeoutError:
            self._kill()
            self.restarts += 1
            return "reject", reject_record(manifest_row, stage, "timeout", f"over {self.timeout_s:g} s in stage {stage}"), {stage: self.timeout_s}
        except (BrokenPipeError, OSError, subprocess.TimeoutExpired) as exc:
            self._kill()
            self.restarts += 1
            return "reject", reject_record(manifest_row, stage, "crash", f"isolated child lost in stage {stage} ({type(exc).__name__})"), {}


def _child_main() -> None:
    import resource

    # the protocol owns the real stdout; anything printed by libraries goes to stderr
    out_fd = os.dup(1)
    os.dup2(2, 1)
    in_fd = 0
    msg = _recv(in_fd, None)
    if not msg or msg[0] != "init":
        sys.exit(3)
    _, spec_dict, memory_mb, task = msg
    if memory_mb:
        limit = memory_mb * 1024 * 1024
        try:
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        except (ValueError, OSError):
            pass
    from seamgpt.pipeline.spec import BuildSpec

    if task == "fingerprint":
        from seamgpt.pipeline.dedup import FingerprintPipeline as Pipeline
    elif task == "review":
        from seamgpt.pipeline.review import ReviewCard as Pipeline
    else:
        from seamgpt.pipeline.stages import AssetPipeline as Pipeline
    pipeline = Pipeline(BuildSpec.from_dict(spec_dict))
    _send(out_fd, ("ready",))
    while True:
        msg = _recv(in_fd, None)
        if msg is None or msg[0] == "exit":
            return
        if msg[0] == "run":
            row = msg[1]
            # test hook: a manifest row can ask the child to crash or hang, to exercise isolation
            hook = os.environ.get("SEAMGPT_TEST_CHILD_HOOK")
            if hook and row.get("source_uid", "").endswith(hook.split(":", 1)[1]):
                _send(out_fd, ("stage", "load"))
                if hook.startswith("segv:"):
                    os.kill(os.getpid(), signal.SIGSEGV)
                elif hook.startswith("hang:"):
                    time.sleep(3600)
            kind, payload, timing = pipeline(row, on_stage=lambda s: _send(out_fd, ("stage", s)))
            ru = resource.getrusage(resource.RUSAGE_SELF)
            _send(out_fd, ("result", kind, payload, timing, ru.ru_maxrss, ru.ru_utime + ru.ru_stime))


if __name__ == "__main__":
    _child_main()
