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
import warnings

from hdfra_rt.errors import UserError


def add_cluster_arguments(parser) -> None:
    """``--workers N`` | ``--scheduler ADDRESS`` (the sweep and tune commands)."""
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of the local Dask cluster (default: one per core; 0: one in-process worker)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="an existing dask.distributed scheduler, e.g. tcp://HOST:8786")


def require(args, *modules: str) -> None:
    """Checks before a campaign command runs: ``--workers`` >= 0 and the campaigns'
    optional dependencies (one UserError naming the extra)."""
    import importlib

    if args.workers is not None and args.workers < 0:
        raise UserError(f"--workers {args.workers}: must be >= 0")

    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise UserError(f"campaigns need {name} ({exc}): pip install 'hdfra[campaigns]'") from None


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
        # CRITICAL: a worker whose heartbeat meets the scheduler already closed (at the
        # end of a run) logs a traceback at ERROR; the cases' own errors come back
        # through their futures
        with warnings.catch_warnings():
            # the scheduler's HTTP (health) server moves to a free port when 8787 is taken
            # (another cluster on the machine): say nothing about it
            warnings.filterwarnings("ignore", message="Port .* is already in use")
            if n == 0:
                cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None,
                                       silence_logs=logging.CRITICAL)
            else:
                cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                       silence_logs=logging.CRITICAL, memory_limit=0)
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
