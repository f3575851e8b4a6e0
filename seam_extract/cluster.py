"""The Ray instance of a job that runs its work as Ray tasks (a data build, a pairs run):
one of its own on this machine, or a cluster joined on purpose.

    python -c "from seamgpt.seam_extract.cluster import ray_init; ray_init(None, 1, 1); import ray; ray.shutdown()"
"""

from __future__ import annotations

import os


class ClusterError(ValueError):
    """A Ray cluster that was asked for and cannot be joined; the message says which and why."""


def ray_init(address: str | None, num_cpus: int, n_tasks: int, log=print, job: str = "build") -> None:
    """Start a Ray instance of this job's own (`job` names it in the log), or join a running
    cluster when asked to (`address`, else $RAY_ADDRESS; "local" is always a new instance).

    A plain `ray.init()` attaches to whatever cluster it finds on the machine; `address="local"`
    always starts a new instance, sized to the work (at most `n_tasks` CPUs), even while another
    cluster runs here.
    """
    import ray

    addr = address or os.environ.get("RAY_ADDRESS") or None
    if addr and addr != "local":
        how = "--address" if address else "RAY_ADDRESS"
        try:
            ray.init(address=addr, include_dashboard=False, log_to_driver=False, configure_logging=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise ClusterError(f"cannot join the Ray cluster at {addr} (from {how}): {str(exc).splitlines()[0]}") from None
        res = ray.cluster_resources()
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        log(f"joined the Ray cluster at {addr} (from {how}): {len(nodes)} node(s), {res.get('CPU', 0):g} CPU(s); OUT must be on storage every node sees")
        return
    n = max(1, min(num_cpus, n_tasks))
    ray.init(address="local", num_cpus=n, include_dashboard=False, log_to_driver=False, configure_logging=False)
    log(f"started a local Ray instance of {n} CPU(s) for this {job} (join a cluster with --address or RAY_ADDRESS)")
