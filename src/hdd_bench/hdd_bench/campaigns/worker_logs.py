"""The logging of a local cluster's worker processes: a Dask preload (``dask_setup``) that
:func:`hdd_bench.campaigns.population.cluster.local_cluster` gives each worker.

A worker that closes sets its status to ``closing``, stops its periodic heartbeat and then
closes its connections, but a heartbeat already waiting for the scheduler's answer goes on
waiting.  It then fails, and Dask logs the failure as an error, with two tracebacks, on the
bench's stderr (seen once, on a loaded CI machine, as a population's cluster closed).  Nothing
is lost: the cluster closes because every task has ended.  So a closing worker's failed
heartbeat is not logged; a running worker's still is, since then its scheduler is gone.

The module imports nothing but ``logging`` (its packages load their names lazily), so a worker
starts as fast as without it.
"""
from __future__ import annotations

import logging

HEARTBEAT_FAILED = "Failed to communicate with scheduler during heartbeat."


class ClosingHeartbeatFilter(logging.Filter):
    """Drops ``distributed.worker``'s failed-heartbeat error once ``worker`` is closing or closed.

    Parameters
    ----------
    worker : distributed.Worker
        The worker whose status decides (anything with a ``status`` attribute).
    """

    def __init__(self, worker):
        super().__init__()
        self.worker = worker

    def filter(self, record: logging.LogRecord) -> bool:
        if record.msg != HEARTBEAT_FAILED:
            return True
        return getattr(self.worker.status, "name", "") not in ("closing", "closed")


def dask_setup(worker) -> None:
    """Dask's preload hook, called in the worker process as ``worker`` starts."""
    logging.getLogger("distributed.worker").addFilter(ClosingHeartbeatFilter(worker))
