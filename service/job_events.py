"""Job ends as in-process events, for requests that wait on a job (``/v1/solve?wait=``).

Every end of a job in this process goes through :class:`service.jobs.JobQueue` (the
executor's outcome write, a cancel, a recovery that fails jobs, a delete), which calls
:meth:`JobEnds.notify` after its transaction commits. A waiting request registers with
:meth:`JobEnds.watch` and sleeps on an :class:`asyncio.Event` that ``notify`` sets from the
executor's thread (``call_soon_threadsafe``), so it answers as soon as the job ends rather
than at the next tick of a poll.

Across processes: the local and the Dask executor both write outcomes from a thread of the
API process (a worker process or a Dask task only *sends* its outcome), so the notification
is local. Only with several API replicas on one PostgreSQL store may another replica end the
job; waiters therefore also re-read the job every :data:`FALLBACK_S` seconds.
"""

from __future__ import annotations

import asyncio
import threading
from contextlib import contextmanager

__all__ = ["FALLBACK_S", "JobEnds"]

#: Longest sleep of a waiter between two reads of its job (a job ended by another replica).
FALLBACK_S = 1.0


class JobEnds:
    """Who waits for which job's end; thread-safe."""

    def __init__(self):
        self._lock = threading.Lock()
        self._waiters: dict[str, set[tuple[asyncio.AbstractEventLoop, asyncio.Event]]] = {}

    def notify(self, job_id: str | None) -> None:
        """Job ``job_id`` ended (or changed state); ``None``: any number of jobs did."""
        with self._lock:
            if job_id is None:
                targets = [w for ws in self._waiters.values() for w in ws]
            else:
                targets = list(self._waiters.get(job_id, ()))
        for loop, event in targets:
            try:
                loop.call_soon_threadsafe(event.set)
            except RuntimeError:  # that loop is closed: its request is gone
                pass

    @contextmanager
    def watch(self, job_id: str):
        """An :class:`asyncio.Event` of the running loop, set when ``job_id`` ends.

        Register *before* reading the job's state, so that an end between the read and the
        wait is not missed.
        """
        entry = (asyncio.get_running_loop(), asyncio.Event())
        with self._lock:
            self._waiters.setdefault(job_id, set()).add(entry)
        try:
            yield entry[1]
        finally:
            with self._lock:
                waiting = self._waiters.get(job_id)
                if waiting is not None:
                    waiting.discard(entry)
                    if not waiting:
                        del self._waiters[job_id]

    @property
    def waiting(self) -> int:
        """Requests waiting now (for tests and metrics)."""
        with self._lock:
            return sum(len(w) for w in self._waiters.values())
