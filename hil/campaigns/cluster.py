"""Where a campaign's cases run: a Dask ``LocalCluster`` of worker processes on this
machine (default), an existing ``dask.distributed`` cluster (``--scheduler
tcp://HOST:PORT``), or one in-process worker thread (``--workers 0``: no child
processes, the same futures code path; debugging, profiling, tests).

One thread per worker process: a case is one compiled loop that holds a core. Workers
of an existing cluster must run the same hdfra version and see the spec's files
(plant/controller TOML, trajectory CSV) at the same paths.
"""
from __future__ import annotations

import contextlib
import logging
import os

from hdfra_rt.errors import UserError


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None):
    """A connected ``distributed.Client`` (closed, with its cluster, on exit)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:  # pragma: no cover - a dependency of the campaigns
        raise UserError(f"campaigns need dask.distributed: {exc} (pip install 'hdfra[campaigns]')") from None
    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise UserError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
    else:
        n = default_workers() if workers is None else int(workers)
        if n < 0:
            raise UserError(f"--workers {n}: must be >= 0")
        if n == 0:
            cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None,
                                   silence_logs=logging.ERROR)
        else:
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                   silence_logs=logging.ERROR, memory_limit=0)
        client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def describe(client) -> dict:
    info = client.scheduler_info()
    workers = info.get("workers", {})
    return {"scheduler": info.get("address", ""), "workers": len(workers),
            "threads": sum(w.get("nthreads", 0) for w in workers.values())}
