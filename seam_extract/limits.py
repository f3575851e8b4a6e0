"""Time and memory limits for the one-mesh commands (`seamgpt seams`, `tokens`, `infer`).

    seamgpt infer mesh.glb -o out.glb --timeout 300 --memory-mb 8192     (the defaults; 0: no limit)

The data engine runs each asset in an isolated child with a timeout and an address-space cap
(pipeline/isolate.py, spec keys build.asset_timeout_s and build.asset_memory_mb). The one-mesh
commands get the same limits, with the same defaults, in their own process, so that tests and
callers that run them in-process keep working:

- memory: RLIMIT_AS is lowered to what the process already holds plus `memory_mb` for the
  duration of the command, so an allocation past it fails (MemoryError) instead of swapping the
  machine; the soft limit is restored afterwards.
- time: a small watchdog process signals the command after `timeout_s` (SIGUSR2: the handler
  raises LimitExceeded wherever Python code runs); native code that does not return within a
  few more seconds (a packer stuck on a hostile mesh) is stopped with SIGKILL after the
  watchdog prints the reason.
Both end in one clear line naming the input and the limit.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from contextlib import contextmanager

# the data engine's per-asset defaults (pipeline.spec.BuildConfig; a test keeps them equal)
DEFAULT_TIMEOUT_S = 300.0
DEFAULT_MEMORY_MB = 8192
KILL_GRACE_S = 5.0

_WATCHDOG = r"""
import os, signal, sys, time
pid, t, grace, msg = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
time.sleep(t)
try:
    os.kill(pid, signal.SIGUSR2)
    time.sleep(grace)
    os.kill(pid, 0)
except ProcessLookupError:
    sys.exit(0)
sys.stderr.write(msg + "\n")
sys.stderr.flush()
os.kill(pid, signal.SIGKILL)
"""


class LimitExceeded(BaseException):
    """An input that needs more time or memory than the command's limit allows. A BaseException,
    like KeyboardInterrupt, so that the `except Exception` fallbacks inside the unwrap do not
    swallow it; the CLI turns it into its one-line error."""


def add_limit_args(p) -> None:
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="S",
                   help=f"stop after S seconds (default {DEFAULT_TIMEOUT_S:g}, as the data engine; 0: none)")
    p.add_argument("--memory-mb", type=int, default=DEFAULT_MEMORY_MB, metavar="MB",
                   help=f"memory beyond what the program holds at start (default {DEFAULT_MEMORY_MB}, as the data engine; 0: none)")


def _address_space_bytes() -> int:
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


@contextmanager
def resource_limits(what: str, timeout_s: float = DEFAULT_TIMEOUT_S, memory_mb: int = DEFAULT_MEMORY_MB,
                    grace_s: float = KILL_GRACE_S):
    """Run the body under a time limit and a memory cap; raises LimitExceeded naming `what`."""
    if timeout_s < 0 or memory_mb < 0:
        raise ValueError(f"limits must be >= 0 (timeout {timeout_s:g} s, memory {memory_mb} MB)")
    old_rlimit = None
    if memory_mb:
        import resource

        old_rlimit = resource.getrlimit(resource.RLIMIT_AS)
        cap = _address_space_bytes() + memory_mb * 1024 * 1024
        hard = old_rlimit[1]
        if hard == resource.RLIM_INFINITY or cap < hard:
            resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
        else:
            old_rlimit = None
    watchdog, old_handler = None, None
    if timeout_s and threading.current_thread() is threading.main_thread():  # signal handlers live there
        msg = f"seamgpt: error: {what}: over the {timeout_s:g} s time limit (--timeout); stopped"

        def on_timeout(signum, frame):
            raise LimitExceeded(f"{what}: over the {timeout_s:g} s time limit (--timeout)")

        old_handler = signal.signal(signal.SIGUSR2, on_timeout)
        watchdog = subprocess.Popen([sys.executable, "-S", "-c", _WATCHDOG, str(os.getpid()), str(timeout_s), str(grace_s), msg],
                                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, close_fds=True)
    try:
        yield
    except MemoryError:
        raise LimitExceeded(f"{what}: out of memory: over the {memory_mb} MB cap (--memory-mb)" if memory_mb
                            else f"{what}: out of memory") from None
    finally:
        if watchdog is not None:
            signal.signal(signal.SIGUSR2, signal.SIG_IGN)  # a signal racing the end is dropped
            watchdog.kill()
            watchdog.wait()
            signal.signal(signal.SIGUSR2, old_handler if old_handler is not None else signal.SIG_DFL)
        if old_rlimit is not None:
            import resource

            resource.setrlimit(resource.RLIMIT_AS, old_rlimit)
