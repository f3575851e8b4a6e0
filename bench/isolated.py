"""Run one benchmark configuration in a fresh spawned process, so peak memory (ru_maxrss) and
thread settings belong to that configuration alone."""

from __future__ import annotations

import multiprocessing as mp


def run_isolated(worker, conf: dict) -> dict:
    """Call `worker(conf, queue)` in a spawned process; return what it put on the queue."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=worker, args=(conf, q))
    p.start()
    p.join()
    if p.exitcode != 0:
        return {**conf, "error": f"worker exit {p.exitcode}"}
    return q.get()
