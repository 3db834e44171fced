"""The executor interface: what the service needs from whatever runs its solves.

An executor takes job attempts out of the job store and runs them somewhere: the API talks
to it only through :class:`Executor` (``start``, ``wake`` after a submit, ``cancel``,
``stop``, and ``alive``/``busy`` for health and metrics). Each implementation runs one loop
thread that

1. claims queued jobs while it has room (:meth:`JobQueue.claim_next`, one attempt each),
2. submits each attempt to its compute (a local process, a Dask task),
3. receives progress and the outcome and writes them with the attempt-checked
   :class:`JobQueue` updates (a late result of a cancelled or re-claimed attempt matches no
   row and is dropped),
4. stops an attempt on cancel, time limit or shutdown (re-queued at shutdown),
5. renews its attempts' leases and runs the housekeeping below.

Two implementations: :class:`service.executors.local.LocalExecutor` (the default, a process
per attempt on this machine) and :class:`service.executors.dask_executor.DaskExecutor`.
"""

from __future__ import annotations

import logging
import os
import socket
import sqlite3
import threading
import time
import uuid

from .. import retention
from ..core.config import Settings
from ..core.metrics import ServiceMetrics
from ..core.problems import problem_body
from ..jobs import JobQueue
from ..storage import MeshStore

__all__ = ["Executor", "RENEW_FRACTION"]

log = logging.getLogger("service.dispatcher")

#: How often an executor renews the leases of the attempts it runs, as a part of the lease
#: (``settings.lease_s``, by default :data:`service.jobs.LEASE_S`).
RENEW_FRACTION = 1 / 3


#: Least time between two log lines about one job-store outage.
OUTAGE_LOG_S = 10.0
#: How often outcomes kept during an outage are tried again.
UNWRITTEN_RETRY_S = 2.0
#: No new attempt starts for this long after one failed on a full or read-only data folder.
INFRA_BACKOFF_S = 10.0


def _store_outage(exc: BaseException) -> bool:
    """Whether ``exc`` says the job store cannot be used now, as opposed to a bug."""
    return (type(exc).__module__.startswith("psycopg")
            or isinstance(exc, sqlite3.OperationalError)
            or (isinstance(exc, OSError) and not isinstance(exc, ConnectionError)))


class Executor:
    """Base of the executors: the interface, and what every implementation shares.

    Parameters
    ----------
    settings : Settings
    queue : JobQueue
    store : MeshStore
        Where the attempts find the STL blobs.
    metrics : ServiceMetrics
    """

    #: Shown in logs and /readyz.
    kind = "executor"

    def __init__(self, settings: Settings, queue: JobQueue, store: MeshStore,
                 metrics: ServiceMetrics):
        self.settings = settings
        self.queue = queue
        self.store = store
        self.metrics = metrics
        #: Names this executor's claims in the job store (``jobs.runner``).
        self.runner = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self._next_housekeeping = 0.0
        self._next_renew = 0.0
        #: Attempts running now, by job id (the implementation's attempt records).
        self._running: dict = {}
        #: Jobs cancelled through the API, handled by the loop at its next step.
        self._cancels: set[str] = set()
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        #: Ended attempts whose outcome could not be written (the job store was down),
        #: oldest first: ``(job, status, progress, fields)``, written again at each step.
        self._unwritten: list[tuple] = []
        self._next_unwritten_try = 0.0
        #: Attempts to put back in the queue whose release the store refused.
        self._unreleased: list = []
        self._next_tolerant_log = 0.0
        #: No attempt starts before this (monotonic): a failed start, a full data folder.
        self._start_backoff_until = 0.0

    # -- the interface ----------------------------------------------------------------------
    def start(self) -> None:
        """Recover what a previous run left running, then start the loop."""
        raise NotImplementedError

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the loop; running attempts are stopped and their jobs re-queued."""
        raise NotImplementedError

    def wake(self) -> None:
        """Look at the queue now (after a submit)."""
        raise NotImplementedError

    def cancel(self, job_id: str) -> None:
        """Stop the attempt of ``job_id`` if it runs; the job store already says cancelled."""
        with self._lock:
            self._cancels.add(job_id)
        self.wake()

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def busy(self) -> int:
        """Attempts this executor runs now."""
        return len(self._running)

    def _periodic(self, now: float) -> None:
        """Lease renewal and housekeeping, when they are due (called from each step)."""
        if now >= self._next_renew:
            self._next_renew = now + self.settings.lease_s * RENEW_FRACTION
            self._tolerant("renewing leases", self.queue.renew,
                           [(a.job.id, a.job.attempt) for a in self._running.values()],
                           self.settings.lease_s)
        if now >= self._next_housekeeping:
            self._next_housekeeping = now + self.settings.housekeeping_s
            self._housekeeping()

    # -- the loop thread, shared ------------------------------------------------------------
    def _start_loop(self, name: str) -> None:
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        outage_since = None
        next_outage_log = 0.0
        while not self._stopping.is_set():
            try:
                self._write_unwritten()
                self._step()
            except Exception as exc:
                # The loop must outlive any single failure (a locked database, a failed fork).
                if _store_outage(exc):
                    # One line now and then, not a traceback twice a second, while the job
                    # store is down (PostgreSQL restarting, a locked or read-only file).
                    now = time.monotonic()
                    outage_since = outage_since if outage_since is not None else now
                    if now >= next_outage_log:
                        next_outage_log = now + OUTAGE_LOG_S
                        log.error("%s step failed for %.0f s, the job store is unavailable "
                                  "(retrying): %s: %s", self.kind, now - outage_since,
                                  type(exc).__name__, str(exc).strip().splitlines()[0])
                else:
                    log.exception("%s step failed", self.kind)
                time.sleep(0.5)
            else:
                if outage_since is not None:
                    log.info("%s: the job store is reachable again after %.1f s", self.kind,
                             time.monotonic() - outage_since)
                    outage_since, next_outage_log = None, 0.0
        self._shutdown()

    def _step(self) -> None:
        """One round: end, cancel and start attempts. Implementations define it."""
        raise NotImplementedError

    def _shutdown(self) -> None:
        """Stop every running attempt and re-queue its job. Implementations define it."""
        raise NotImplementedError

    # -- shared -----------------------------------------------------------------------------
    def _write_end(self, job, status, progress: dict | None, **fields) -> bool | None:
        """Write an attempt's outcome (:meth:`JobQueue.finish`); ``None``: kept for later.

        A result that arrives while the job store is down is not thrown away: it is kept
        in memory and written when the store is back (the conditional update still drops it
        if the attempt was superseded meanwhile, e.g. re-queued after its lease ran out).
        """
        fields["finished_at"] = time.time()
        try:
            return self.queue.finish(job.id, job.attempt, status, progress=progress, **fields)
        except Exception as exc:
            if not _store_outage(exc):
                raise
            self._unwritten.append((job, status, progress, fields))
            log.warning("job %s attempt %d ended %s, but the job store is unavailable "
                        "(%s): the outcome is kept and written when the store is back",
                        job.id, job.attempt, status.value, type(exc).__name__)
            return None

    def _write_unwritten(self) -> None:
        """Write kept outcomes, each on its own: one that still fails stays for later.

        Never raises: while the store (or its disk) refuses writes, cancels, time limits and
        the rest of the loop go on, and the outcomes are tried again every few seconds.
        """
        if not (self._unwritten or self._unreleased) or time.monotonic() < self._next_unwritten_try:
            return
        unreleased, self._unreleased = self._unreleased, []
        for job in unreleased:
            try:
                self.queue.release(job.id, job.attempt)
                log.info("job %s attempt %d queued again after the outage", job.id,
                         job.attempt)
            except Exception as exc:
                if not _store_outage(exc):
                    raise
                self._unreleased.append(job)
        kept = []
        for item in self._unwritten:
            job, status, progress, fields = item
            try:
                written = self.queue.finish(job.id, job.attempt, status, progress=progress,
                                            **fields)
            except Exception as exc:
                if not _store_outage(exc):
                    log.exception("job %s attempt %d: writing its outcome failed", job.id,
                                  job.attempt)
                kept.append(item)
                continue
            log.info("job %s attempt %d: outcome %s written after the outage%s", job.id,
                     job.attempt, status.value,
                     "" if written else " (the attempt was superseded meanwhile: dropped)")
        self._unwritten = kept
        if kept or self._unreleased:
            self._next_unwritten_try = time.monotonic() + UNWRITTEN_RETRY_S

    def _tolerant(self, what: str, action, *args, **kwargs):
        """Run a job-store write; on an outage (a full disk too) log it now and then, and
        return ``None`` instead of raising, so that one refused write stops nothing else."""
        try:
            return action(*args, **kwargs)
        except Exception as exc:
            if not _store_outage(exc):
                raise
            now = time.monotonic()
            if now >= self._next_tolerant_log:
                self._next_tolerant_log = now + OUTAGE_LOG_S
                log.error("%s: %s failed, the job store is unavailable (going on): %s: %s",
                          self.kind, what, type(exc).__name__,
                          str(exc).strip().splitlines()[0] if str(exc).strip() else "")
            return None

    def _requeue_infrastructure(self, job, problem: dict) -> None:
        """An attempt that failed for the service's own reason (a full or read-only data
        folder): the job goes back to the queue, and no attempt starts for a while."""
        log.warning("job %s attempt %d: %s; queued again", job.id, job.attempt,
                    problem.get("detail", "infrastructure failure"))
        self._start_backoff_until = time.monotonic() + INFRA_BACKOFF_S
        try:
            self.queue.release(job.id, job.attempt)
        except Exception as exc:
            if not _store_outage(exc):
                raise
            self._unreleased.append(job)  # the store refused it too: tried again later

    def _recover(self) -> None:
        """Re-queue (or fail) interrupted attempts.

        One process per SQLite data directory (it is locked): everything still running was
        interrupted. With a shared PostgreSQL store only attempts whose lease expired are:
        another replica may be running the rest. That check runs again at each
        housekeeping, so a replica that died is taken over by the others.
        """
        requeued, failed = self.queue.recover(
            self.settings.max_attempts,
            problem_body("attempts-exhausted",
                         f"the service stopped while this job ran, "
                         f"{self.settings.max_attempts} times"),
            expired_only=self.settings.uses_postgres,
        )
        if requeued or failed:
            log.info("recovered interrupted jobs: %d re-queued, %d failed", requeued, failed)

    def _housekeeping(self) -> None:
        if self.settings.uses_postgres:
            self._recover()
        retention.sweep(self.settings, self.queue, self.store)
