"""The one way CTMap reaches a distributed engine: a Dask ``distributed`` client.

By default an embedded :class:`distributed.LocalCluster` of worker processes on this machine (one per
core, one thread each: the search kernels and Dr.Jit use the cores themselves); with ``scheduler``
(``--scheduler tcp://HOST:PORT``, or ``$DASK_SCHEDULER_ADDRESS``) an existing cluster, for example
``dask scheduler`` and ``dask worker tcp://HOST:8786`` processes on other machines. Workers must run
the same CTMap (they import the task functions) and see the same paths (twin directories are read
on the workers, not shipped).
"""

from __future__ import annotations

import contextlib
import logging
import os

from .errors import ClusterUnavailable, InvalidQuery

CONNECT_TIMEOUT_S = 10  # an unreachable --scheduler is reported within this


def scheduler_address(scheduler: str | None = None) -> str | None:
    """``scheduler``, else ``$DASK_SCHEDULER_ADDRESS``, else None (an embedded cluster)."""
    return scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None, progress=None):
    """A connected ``distributed.Client``: to ``scheduler`` when given (or set in the environment),
    else to an embedded LocalCluster of ``workers`` processes (default: one per core). Raises
    :class:`ClusterUnavailable` naming the address when the scheduler cannot be reached."""
    from distributed import Client, LocalCluster

    address = scheduler_address(scheduler)
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise InvalidQuery(f"--workers must be a positive whole number, got {workers!r}")
    if address:
        if "://" not in address:
            address = f"tcp://{address}"
        try:
            client = Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ClusterUnavailable(
                f"cannot reach the Dask scheduler at {address} within {CONNECT_TIMEOUT_S} s ({exc}); start one "
                "with `dask scheduler` and `dask worker ADDRESS`, or leave out --scheduler for a local cluster",
                address=address) from None
        cluster = None
    else:
        n = workers or os.cpu_count() or 1
        logging.getLogger("distributed").setLevel(logging.WARNING)
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=logging.WARNING)
        client = Client(cluster)
    try:
        if progress:
            n_workers = len(client.scheduler_info(n_workers=-1).get("workers", {}))
            progress(f"Dask: {'scheduler ' + address if address else 'local cluster'}, {n_workers} workers, "
                     f"dashboard {client.dashboard_link}")
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
