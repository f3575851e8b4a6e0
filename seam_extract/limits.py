"""Time and memory limits for the one-mesh commands (`seamgpt seams`, `tokens`, `infer`).

    seamgpt infer mesh.glb -o out.glb --timeout 300 --memory-mb 8192     (the defaults; 0: no limit)

The data engine runs each asset in an isolated child with a timeout and an address-space cap
(pipeline/isolate.py, spec keys build.asset_timeout_s and build.asset_memory_mb). The one-mesh
commands get the same limits, with the same defaults, in their own process, so that tests and
callers that run them in-process keep working:

- memory: RLIMIT_AS is lowered to what the process already holds plus `memory_mb` for the
  duration of the command, so an allocation past it fails (MemoryError) instead of swapping the
  machine; the soft limit is restored afterwards. `data sql` caps RLIMIT_DATA instead (DuckDB's
  threads reserve address space they never use), and a model on CUDA gets a thread that
  watches the resident set (CUDA maps far more address space than it uses).
- time: a thread of the command signals it after `timeout_s` (SIGUSR2: the handler raises
  LimitExceeded wherever Python code runs); native code that does not return within a few more
  seconds (a packer stuck on a hostile mesh) is ended by that thread with the line and exit
  status 2, and native code that holds the interpreter lock (libigl's SLIM: no thread of ours
  runs) by faulthandler's timer, exit status 1, the line printed by a small watchdog process,
  which also kills (SIGKILL) a process that is still there after all that.
Both end in one clear line naming the input and the limit.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager

# the data engine's per-asset defaults (pipeline.spec.BuildConfig; a test keeps them equal)
DEFAULT_TIMEOUT_S = 300.0
DEFAULT_MEMORY_MB = 8192
KILL_GRACE_S = 5.0

# The watchdog process: faulthandler's timer (a C thread, which runs while native code holds the
# interpreter lock) writes into its stdin when it ends the command (exit status 1): the watchdog
# then prints the line. EOF: the command ended by itself. Neither within `t`: it prints and kills.
_WATCHDOG = r"""
import os, select, signal, sys
pid, t, msg = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
ready, _, _ = select.select([0], [], [], t)
if ready:
    if os.read(0, 65536):
        sys.stderr.write(msg + "\n")
        sys.stderr.flush()
        while os.read(0, 65536):  # the rest of faulthandler's dump, until the command is gone
            pass
    sys.exit(0)
try:
    with open(f"/proc/{pid}/stat") as fh:  # a zombie (ended, not yet reaped) has nothing to stop
        if fh.read().rsplit(")", 1)[1].split()[0] == "Z":
            sys.exit(0)
    os.kill(pid, 0)
except (ProcessLookupError, FileNotFoundError):
    sys.exit(0)
except OSError:
    pass
sys.stderr.write(msg + "\n")
sys.stderr.flush()
os.kill(pid, signal.SIGKILL)
"""
MEMORY_MODES = ("as", "data", "rss")
RSS_POLL_S = 0.05


class LimitExceeded(BaseException):
    """An input that needs more time or memory than the command's limit allows. A BaseException,
    like KeyboardInterrupt, so that the `except Exception` fallbacks inside the unwrap do not
    swallow it; the CLI turns it into its one-line error."""


def add_limit_args(p) -> None:
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="S",
                   help=f"stop after S seconds (default {DEFAULT_TIMEOUT_S:g}, as the data engine; 0: none)")
    p.add_argument("--memory-mb", type=int, default=DEFAULT_MEMORY_MB, metavar="MB",
                   help=f"memory beyond what the program holds at start (default {DEFAULT_MEMORY_MB}, as the data engine; 0: none)")


def _statm_bytes(column: int) -> int:
    """Column `column` of /proc/self/statm in bytes (0: address space, 1: resident set), 0 where unreadable."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[column]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def _address_space_bytes() -> int:
    return _statm_bytes(0)


def _rss_bytes() -> int:
    return _statm_bytes(1)


def _data_bytes() -> int:
    """VmData: the private writable mappings RLIMIT_DATA counts."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmData:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 0


def _stderr_line(msg: str) -> None:
    try:
        sys.stderr.flush()
    except (OSError, ValueError):
        pass
    os.write(2, (msg + "\n").encode("utf-8", "replace"))


@contextmanager
def resource_limits(what: str, timeout_s: float = DEFAULT_TIMEOUT_S, memory_mb: int = DEFAULT_MEMORY_MB,
                    grace_s: float = KILL_GRACE_S, memory_mode: str = "as"):
    """Run the body under a time limit and a memory cap; raises LimitExceeded naming `what`.

    memory_mode: "as" caps the address space (RLIMIT_AS; an allocation past it fails); "data"
    caps private writable memory (RLIMIT_DATA: threads' reserved stacks and malloc arenas do not
    count, so a threaded engine such as DuckDB keeps working); "rss" watches the resident set
    from a thread (a CUDA process maps far more address space than it uses: the host-side cap
    there). A limit reached raises LimitExceeded in Python; native code that does not return
    within `grace_s` ends the process with the line and exit status 2 (from a thread, when the
    native code lets one run) or, past another grace, is killed by the backstop process."""
    if timeout_s < 0 or memory_mb < 0:
        raise ValueError(f"limits must be >= 0 (timeout {timeout_s:g} s, memory {memory_mb} MB)")
    if memory_mode not in MEMORY_MODES:
        raise ValueError(f"memory_mode must be one of {MEMORY_MODES}, got {memory_mode!r}")
    old_rlimit = None
    kind = None
    if memory_mb and memory_mode in ("as", "data"):
        import resource

        kind = resource.RLIMIT_AS if memory_mode == "as" else resource.RLIMIT_DATA
        old_rlimit = resource.getrlimit(kind)
        cap = (_address_space_bytes() if memory_mode == "as" else _data_bytes()) + memory_mb * 1024 * 1024
        hard = old_rlimit[1]
        if hard == resource.RLIM_INFINITY or cap < hard:
            resource.setrlimit(kind, (cap, hard))
        else:
            old_rlimit = None
    time_msg = f"{what}: over the {timeout_s:g} s time limit (--timeout)"
    mem_msg = f"{what}: out of memory: over the {memory_mb} MB cap (--memory-mb)" if memory_mb else f"{what}: out of memory"
    watch_rss = bool(memory_mb) and memory_mode == "rss"
    on_main = threading.current_thread() is threading.main_thread()  # signal handlers live there
    why: list[str] = []
    backstop: list = []  # the watchdog process, for the watcher to stop before it ends the process
    done = threading.Event()
    watchdog = watcher = old_handler = to_watchdog = None
    if on_main and (timeout_s or watch_rss):
        def on_limit(signum, frame):
            if why and not done.is_set():
                raise LimitExceeded(why[0])

        old_handler = signal.signal(signal.SIGUSR2, on_limit)
        main_id = threading.main_thread().ident
        base_rss = _rss_bytes()
        deadline = time.monotonic() + timeout_s if timeout_s else None

        def watch() -> None:
            while not done.wait(RSS_POLL_S if watch_rss else max(0.0, deadline - time.monotonic())):
                if watch_rss and _rss_bytes() - base_rss > memory_mb * 1024 * 1024:
                    why.append(mem_msg)
                elif deadline is not None and time.monotonic() >= deadline:
                    why.append(time_msg)
                else:
                    continue
                signal.pthread_kill(main_id, signal.SIGUSR2)
                if not done.wait(grace_s):  # the body did not return: native code that ignores signals
                    for w in backstop:
                        w.kill()
                    _stderr_line(f"seamgpt: error: {why[0]}; stopped")
                    os._exit(2)
                return

        if timeout_s:
            r, w = os.pipe()
            watchdog = subprocess.Popen([sys.executable, "-S", "-c", _WATCHDOG, str(os.getpid()), str(timeout_s + 3 * grace_s),
                                         f"seamgpt: error: {time_msg}; stopped"],
                                        stdin=r, stdout=subprocess.DEVNULL, close_fds=True)
            os.close(r)
            to_watchdog = open(w, "wb", buffering=0)
            backstop.append(watchdog)
            faulthandler.dump_traceback_later(timeout_s + 1.5 * grace_s, exit=True, file=to_watchdog)
        watcher = threading.Thread(target=watch, name="seamgpt-limits", daemon=True)
        watcher.start()
    try:
        yield
    except MemoryError:
        raise LimitExceeded(mem_msg) from None
    finally:
        done.set()
        if watcher is not None:
            signal.signal(signal.SIGUSR2, signal.SIG_IGN)  # a signal racing the end is dropped
            watcher.join()
            if watchdog is not None:
                faulthandler.cancel_dump_traceback_later()
                watchdog.kill()
                watchdog.wait()
                to_watchdog.close()
            signal.signal(signal.SIGUSR2, old_handler if old_handler is not None else signal.SIG_DFL)
        if old_rlimit is not None:
            import resource

            resource.setrlimit(kind, old_rlimit)
