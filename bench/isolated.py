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


def start_torch_worker(conf: dict) -> int:
    """Import torch in a benchmark worker, apply conf["threads"]; return peak RSS (KiB) so far,
    the baseline that the worker's own memory growth is measured from."""
    import resource

    import torch

    if conf.get("threads"):
        torch.set_num_threads(conf["threads"])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
