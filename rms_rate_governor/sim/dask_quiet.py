"""
A Dask worker plugin that keeps a worker's own close from printing a heartbeat traceback.

A closing worker sets its status to closing and then closes its connections, while a heartbeat
may still be waiting for the scheduler's answer; distributed logs that heartbeat's ``OSError``
with its traceback at ERROR, though nothing failed (the campaign's workers print to its
stderr). :class:`QuietHeartbeatAtClose` drops exactly that record: a heartbeat failure of a
worker that is not closing (the scheduler lost) is still logged.

Layer: sim (imported by :mod:`.engine` only where it starts a ``LocalCluster``).
"""

import logging
import weakref

from distributed.core import Status
from distributed.diagnostics.plugin import WorkerPlugin

_HEARTBEAT_FAILED = 'Failed to communicate with scheduler during heartbeat'
_CLOSING = (Status.closing, Status.closing_gracefully, Status.closed)


class _ClosingHeartbeat(logging.Filter):
    """Drop the heartbeat failure of one worker once it is closing."""

    def __init__(self, worker):
        super().__init__()
        self._worker = weakref.ref(worker)

    def filter(self, record: logging.LogRecord) -> bool:  # noqa: A003 (logging's name)
        """Keep every record but a heartbeat failure of the closing worker."""
        if not record.getMessage().startswith(_HEARTBEAT_FAILED):
            return True
        worker = self._worker()
        return worker is None or worker.status not in _CLOSING


class QuietHeartbeatAtClose(WorkerPlugin):
    """Install :class:`_ClosingHeartbeat` on the worker's log (once per worker)."""

    name = 'rms-quiet-heartbeat-at-close'

    def setup(self, worker) -> None:
        """Add the filter to ``distributed.worker``'s logger."""
        log = logging.getLogger('distributed.worker')
        if not any(isinstance(f, _ClosingHeartbeat) for f in log.filters):
            log.addFilter(_ClosingHeartbeat(worker))
