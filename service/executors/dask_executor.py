"""The Dask executor: each job attempt is one task on a Dask distributed cluster.

Set ``executor`` to the scheduler's address (``tcp://scheduler:8786``). One loop thread per
API replica claims queued jobs from the shared job store (``FOR UPDATE SKIP LOCKED`` on
PostgreSQL, so one replica takes each job), submits ``run_attempt`` with ``pure=False``
under a key naming the job and attempt, and watches the futures:

- the STL travels as its path in the blob directory, which must be a volume every replica
  and every worker mounts at the same path (``data_dir``); outputs come back the same way;
- progress: the task sets a Dask ``Variable`` per attempt; the loop reads the running
  attempts' variables and writes them to the job store (at most every
  :data:`PROGRESS_FLUSH_S`), so any replica's poll sees it;
- cancel: the replica that receives the cancel sets a Dask ``Event`` for the job; the task
  looks at it in the solver's progress callback and stops at the next iteration. The replica
  holding the attempt also reads its jobs' statuses from the store every second, so a cancel
  made elsewhere is applied even if that replica could not reach the scheduler;
- a lost worker (killed, out of memory, its machine gone) is ``KilledWorker`` on the future
  (the scheduler should run with ``distributed.scheduler.allowed-failures: 0``, so that every
  loss reaches the service and counts as an attempt): the job is re-queued and runs again on
  another worker, up to ``max_attempts``, then fails as ``worker-crashed`` with the reason;
- time limits are cooperative too (the cancel event); a Dask worker thread cannot be killed.

Capacity: a replica claims only while the jobs running in the whole store are fewer than
the cluster's worker threads, so the queue stays in the job store (where cancel is a row
update), not in the scheduler.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import asdict, dataclass

from ..core.problems import problem_body
from ..jobs import ClaimedJob, JobStatus
from .attempt import result_fields
from .base import Executor
from .dask_task import cancel_event_name, progress_variable_name, run_attempt

__all__ = ["DaskExecutor"]

log = logging.getLogger("service.dispatcher")

PROGRESS_FLUSH_S = 0.25
#: How often the cluster's thread count and the running jobs' statuses are read.
INFO_S = 1.0
STEP_S = 0.1


@dataclass
class _DaskAttempt:
    job: ClaimedJob
    future: object
    started: float
    deadline: float
    progress: dict | None = None
    flushed: dict | None = None
    flushed_at: float = 0.0
    polled_at: float = 0.0


class DaskExecutor(Executor):
    """Runs queued jobs as tasks on the Dask scheduler at ``settings.executor``."""

    kind = "dask"

    def __init__(self, settings, queue, store, metrics):
        super().__init__(settings, queue, store, metrics)
        import distributed  # only when a Dask scheduler is configured

        self._distributed = distributed
        self.client = None
        self._running: dict[str, _DaskAttempt] = {}
        #: Attempts already ended in the store whose tasks have not returned yet.
        self._draining: list[tuple[str, object]] = []
        self._wake = threading.Event()
        self._nthreads = 0
        self._next_info = 0.0

    # -- control, from the API threads ------------------------------------------------------
    def start(self) -> None:
        self.client = self._distributed.Client(
            self.settings.executor, timeout=30, set_as_default=False,
            name=f"fixture-api-{self.runner}")
        self._recover()
        self._start_loop("dask-executor")
        log.info("Dask executor on %s", self.settings.executor)

    def stop(self, timeout: float = 10.0) -> None:
        self._stopping.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
        if self.client is not None:
            try:
                self.client.close(timeout=5)
            except Exception:
                log.exception("closing the Dask client failed")

    def wake(self) -> None:
        self._wake.set()

    def _step(self) -> None:
        self._wake.wait(STEP_S)
        self._wake.clear()
        now = time.monotonic()
        if now >= self._next_info:
            self._next_info = now + INFO_S
            self._nthreads = sum(self.client.nthreads().values())
            self._apply_remote_cancels()
        self._apply_cancels()
        self._fill()
        completed = False
        for attempt in list(self._running.values()):
            if attempt.future.done():
                self._poll_progress(attempt)
                self._complete(attempt)
                completed = True
            elif now >= attempt.deadline:
                self._time_out(attempt)
            elif now - attempt.polled_at >= PROGRESS_FLUSH_S:
                attempt.polled_at = now
                self._poll_progress(attempt)
                self._flush_progress(attempt, now)
        if completed:
            self._fill()  # the freed worker gets its next job now, not at the next step
        self._drain()
        self._periodic(now)

    def _fill(self) -> None:
        while not self._stopping.is_set() and len(self._running) < self._nthreads:
            # The whole store's running jobs: other replicas fill the same cluster.
            if self.queue.running_count() >= self._nthreads:
                return
            if time.monotonic() < self._start_backoff_until:
                return
            job = self._tolerant("claiming a job", self.queue.claim_next, self.runner,
                                 self.settings.lease_s)
            if job is None:
                return
            try:
                self._submit(job)
            except Exception:
                log.exception("could not submit job %s to Dask; it stays queued", job.id)
                self.queue.release(job.id, job.attempt)
                return

    def _submit(self, job: ClaimedJob) -> None:
        # Created empty first, so that reading it before the task's first report never waits.
        self._distributed.Variable(progress_variable_name(job.id, job.attempt),
                                   client=self.client).set(None)
        future = self.client.submit(
            run_attempt, job.id, job.attempt, str(self.store.geometry_path(job.mesh_id)),
            job.params, str(self.settings.jobs_dir / job.id), self.settings.max_triangles,
            self.settings.result_inline_max_bytes, asdict(self.settings.job_limits()),
            key=f"fixture-job-{job.id}-{job.attempt}", pure=False, retries=0)
        future.add_done_callback(lambda _: self._wake.set())  # react at once, not next step
        now = time.monotonic()
        self._running[job.id] = _DaskAttempt(job, future, now, now + job.time_limit_s)
        log.info("job %s attempt %d submitted to Dask", job.id, job.attempt)

    def _poll_progress(self, attempt: _DaskAttempt) -> None:
        name = progress_variable_name(attempt.job.id, attempt.job.attempt)
        try:
            value = self._distributed.Variable(name, client=self.client).get(timeout=5)
        except TimeoutError:
            return
        if isinstance(value, dict) and value != attempt.progress:
            value = {**value, "updated_at": time.time()}
            attempt.progress = value

    def _flush_progress(self, attempt: _DaskAttempt, now: float) -> None:
        progress = attempt.progress
        if progress is None or progress is attempt.flushed:
            return
        self._tolerant("writing progress", self.queue.update_progress, attempt.job.id,
                       attempt.job.attempt, progress)
        attempt.flushed, attempt.flushed_at = progress, now

    def _complete(self, attempt: _DaskAttempt) -> None:
        job = attempt.job
        future = attempt.future
        if future.status == "finished":
            kind, payload = future.result()
            if kind == "result":
                self._end(attempt, JobStatus.succeeded, "succeeded", **result_fields(payload))
            elif kind == "error":
                self._end(attempt, JobStatus.failed, "failed", error=payload)
            elif kind == "infrastructure":
                self._running.pop(job.id, None)
                self._requeue_infrastructure(job, payload)
            else:
                self._end(attempt, JobStatus.cancelled, "cancelled")
                # Stopped, but not by a cancel of the job (which would have ended the
                # attempt already): back to the queue. No row matches if it was cancelled.
                self.queue.release(job.id, job.attempt)
            return
        exc = None
        if future.status == "error":
            exc = future.exception()
        if exc is not None and not isinstance(exc, self._distributed.KilledWorker):
            log.warning("job %s attempt %d: %r", job.id, job.attempt, exc)
            self._end(attempt, JobStatus.failed, "failed", error=problem_body(
                "solver-error", f"unexpected {type(exc).__name__} running job {job.id} on Dask"))
            return
        # The worker was lost (KilledWorker), or the scheduler forgot the task.
        self.metrics.worker_crashes.inc()
        reason = ("the Dask worker running it was lost" if exc is not None
                  else f"its Dask task ended as {future.status!r}")
        if job.attempt < self.settings.max_attempts:
            log.warning("job %s attempt %d: %s; re-queued", job.id, job.attempt, reason)
            self._running.pop(job.id, None)
            self._forget(job, future)
            self.queue.release(job.id, job.attempt)
            return
        self._end(attempt, JobStatus.failed, "crashed", error=problem_body(
            "worker-crashed", f"{reason}, in each of {job.attempt} attempts (max_attempts)",
            attempts=job.attempt))

    def _end(self, attempt: _DaskAttempt, status: JobStatus, label: str, **kwargs) -> None:
        job = attempt.job
        self._running.pop(job.id, None)
        elapsed = time.monotonic() - attempt.started
        self.metrics.solve_seconds.observe(elapsed, outcome=label)
        if status is not JobStatus.cancelled:
            if self._write_end(job, status, attempt.progress, **kwargs) is False:
                label = "cancelled"
        log.info("job %s attempt %d %s after %.2f s", job.id, job.attempt, label, elapsed)
        if attempt.future.done():
            self._forget(job, attempt.future)
        else:
            self._draining.append((job.id, attempt.future, job.attempt))

    def _forget(self, job: ClaimedJob, future) -> None:
        """Drop what the scheduler holds for an attempt whose task has returned."""
        try:
            self._distributed.Variable(progress_variable_name(job.id, job.attempt),
                                       client=self.client).delete()
            self._distributed.Event(cancel_event_name(job.id, job.attempt),
                                    client=self.client).clear()
        except Exception:
            log.debug("cleaning up job %s on the scheduler failed", job.id, exc_info=True)
        future.release()

    def _drain(self) -> None:
        keep = []
        for job_id, future, attempt in self._draining:
            if future.done():
                self._forget(ClaimedJob(job_id, "", {}, 0.0, attempt), future)
            else:
                keep.append((job_id, future, attempt))
        self._draining = keep

    def _stop_task(self, job_id: str, attempt: int) -> None:
        """Ask the task of that attempt to stop at the solver's next iteration."""
        self._distributed.Event(cancel_event_name(job_id, attempt), client=self.client).set()

    def _time_out(self, attempt: _DaskAttempt) -> None:
        self._stop_task(attempt.job.id, attempt.job.attempt)
        limit = attempt.job.time_limit_s
        self._end(attempt, JobStatus.failed, "timed_out", error=problem_body(
            "time-limit-exceeded", f"the job ran longer than its time limit of {limit} s "
            f"and its Dask task was stopped", time_limit_s=limit))

    def _apply_cancels(self) -> None:
        with self._lock:
            cancels, self._cancels = self._cancels, set()
        if not cancels:
            return
        # Whichever replica holds the attempt: the event is on the shared scheduler. The
        # cancelled row keeps the number of the attempt that was running.
        attempts = self.queue.attempts_of(sorted(cancels))
        for job_id in cancels:
            attempt = self._running.get(job_id)
            if attempt is not None:
                self._stop_task(job_id, attempt.job.attempt)
                self._end(attempt, JobStatus.cancelled, "cancelled")
            elif job_id in attempts:
                self._stop_task(job_id, attempts[job_id])

    def _apply_remote_cancels(self) -> None:
        statuses = self.queue.statuses(list(self._running))
        for job_id, status in statuses.items():
            if status is JobStatus.cancelled and job_id in self._running:
                self._stop_task(job_id, self._running[job_id].job.attempt)
                self._end(self._running[job_id], JobStatus.cancelled, "cancelled")

    def _shutdown(self) -> None:
        for attempt in list(self._running.values()):
            self._stop_task(attempt.job.id, attempt.job.attempt)
            self.queue.release(attempt.job.id, attempt.job.attempt)
            log.info("job %s re-queued at shutdown", attempt.job.id)
        self._running.clear()
