"""The local executor: hands queued jobs to worker processes of this machine and watches them.

One thread in the API process runs the loop of :class:`service.executors.base.Executor`. Each job attempt gets its own
process, started from a forkserver (or spawn) context, never forked from the threaded API
process. At most ``workers`` run at once, and a job leaves the SQLite queue only when a slot
is free. One process per attempt makes every way of stopping a job exact: a cancel, a time
limit or a shutdown kills that process, and a worker that dies (killed, out of memory) takes
only its own job with it; the next job gets a fresh process, so there is no pool to repair.
The forkserver pre-imports :mod:`service.worker` (numpy, scipy, trimesh, fixture_core), so
starting a process costs a fork, not an interpreter start-up.

The loop sleeps in ``multiprocessing.connection.wait`` on the workers' pipes, their process
sentinels and a wake-up pipe (written on submit, cancel and stop), so it reacts at once and
uses no CPU while idle.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import threading
import time
from dataclasses import asdict, dataclass
from multiprocessing.connection import Connection, wait

from ..core.config import Settings
from ..core.metrics import ServiceMetrics
from ..core.problems import problem_body
from ..jobs import ClaimedJob, JobQueue, JobStatus
from ..storage import MeshStore
from ..worker import run_job
from .attempt import result_fields
from .base import Executor

__all__ = ["LocalExecutor"]

log = logging.getLogger("service.dispatcher")

#: Least time between two progress writes of one job (the worker sends more often).
PROGRESS_FLUSH_S = 0.25


@dataclass
class _Attempt:
    """A running attempt: its process, the read end of its pipe and what it reported."""

    job: ClaimedJob
    process: multiprocessing.process.BaseProcess
    conn: Connection
    started: float
    deadline: float
    eof: bool = False
    outcome: tuple | None = None
    progress: dict | None = None
    flushed: dict | None = None
    flushed_at: float = 0.0


def _exit_reason(exitcode: int | None) -> str:
    if exitcode is None:
        return "the worker process did not exit"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        hint = " (the out-of-memory killer or an operator)" if -exitcode == signal.SIGKILL else ""
        return f"the worker process was killed by {name}{hint}"
    if exitcode == 0:
        return "the worker process exited without reporting a result"
    return f"the worker process exited with status {exitcode}"


class LocalExecutor(Executor):
    """Runs queued jobs in worker processes, at most ``settings.workers`` at once.

    Parameters
    ----------
    settings : Settings
    queue : JobQueue
    store : MeshStore
        Where the workers find the STL blobs.
    metrics : ServiceMetrics
    """

    kind = "dispatcher"

    def __init__(self, settings: Settings, queue: JobQueue, store: MeshStore,
                 metrics: ServiceMetrics):
        super().__init__(settings, queue, store, metrics)
        self.capacity = settings.workers
        self._ctx = multiprocessing.get_context(settings.start_method)
        if settings.start_method == "forkserver":
            # The swap kernels too: numba and the compiled code (from its cache) load once
            # in the forkserver instead of in every job's process; never in this process.
            # (And the load and pass kernels: a job's load_part and solve of a large mesh
            # take the compiled passes, fixture_core.compiled.)
            self._ctx.set_forkserver_preload(["service.worker", "fixture_core.swapkernel",
                                              "fixture_core.searchkernel",
                                              "fixture_core.loadkernel",
                                              "fixture_core.passkernel",
                                              "fixture_core.chainkernel"])
        self._running: dict[str, _Attempt] = {}
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_w, False)
        self._next_status_check = 0.0
        self._warming = threading.Event()  # set while _warm_up runs, before any claim

    # -- control, from the API threads ------------------------------------------------------
    def start(self) -> None:
        """Recover jobs the last run left running, then start the loop thread."""
        self._recover()
        self._start_loop("dispatcher")

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the loop; running attempts are killed and their jobs re-queued."""
        self._stopping.set()
        self.wake()
        if self._thread is not None:
            # Still starting the forkserver: nothing is claimed yet, so nothing needs the
            # loop's shutdown; waiting would only hold the stop until the imports end (up to
            # `timeout` on a busy machine, paid by every short-lived service).
            self._thread.join(0.5 if self._warming.is_set() else timeout)
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    def wake(self) -> None:
        """Make the loop look at the queue now (after a submit)."""
        try:
            os.write(self._wake_w, b"x")
        except (BlockingIOError, OSError):
            pass  # the pipe is full or closed: the loop is awake or gone anyway

    def _loop(self) -> None:
        self._warm_up()
        super()._loop()

    def _warm_up(self) -> None:
        """Start the forkserver (it imports :mod:`service.worker`) before claiming a job.

        The first process started from a forkserver context waits until the server has
        imported numpy, scipy and trimesh: seconds on a busy machine (4.3 s measured with
        both cores loaded). Paid during a launch, that ran past a short lease before the
        first renewal, so another replica took over a job that was starting fine.
        """
        if self.settings.start_method != "forkserver" or self._stopping.is_set():
            return
        self._warming.set()
        try:
            process = self._ctx.Process(target=os.getpid, name="fixture-warm-up", daemon=True)
            process.start()
            process.join(60.0)
        except Exception:
            log.exception("could not start the worker forkserver in advance")
        finally:
            self._warming.clear()

    def _step(self) -> None:
        if self.settings.uses_postgres and time.monotonic() >= self._next_status_check:
            # Replicas share the store: a cancel may have reached another replica, and an
            # attempt whose lease ran out (this loop stalled) may have been taken over.
            self._next_status_check = time.monotonic() + 1.0
            held = self.queue.held([(a.job.id, a.job.attempt) for a in self._running.values()])
            with self._lock:
                self._cancels.update(job_id for job_id, status in held.items()
                                     if status is JobStatus.cancelled)
            for job_id, status in held.items():
                if status is None or status is JobStatus.queued:
                    self._drop_taken_over(self._running[job_id])
        self._apply_cancels()
        self._fill()
        waitables: list = [self._wake_r]
        for attempt in self._running.values():
            waitables.append(attempt.process.sentinel)
            if not attempt.eof:
                waitables.append(attempt.conn)
        ready = set(wait(waitables, self._timeout()))
        if self._wake_r in ready:
            try:
                os.read(self._wake_r, 4096)
            except BlockingIOError:
                pass
        now = time.monotonic()
        for attempt in list(self._running.values()):
            if attempt.conn in ready:
                self._drain(attempt)
            if attempt.process.sentinel in ready:
                self._drain(attempt)
                self._reap(attempt)
            elif now >= attempt.deadline:
                self._time_out(attempt)
        self._flush_progress(now)
        self._periodic(now)

    def _timeout(self) -> float:
        now = time.monotonic()
        until = [now + 1.0, self._next_housekeeping]
        for attempt in self._running.values():
            until.append(attempt.deadline)
            if attempt.progress is not attempt.flushed:
                until.append(attempt.flushed_at + PROGRESS_FLUSH_S)
        return max(0.0, min(until) - now)

    def _fill(self) -> None:
        if time.monotonic() < self._start_backoff_until:
            return
        while len(self._running) < self.capacity and not self._stopping.is_set():
            job = self._tolerant("claiming a job", self.queue.claim_next, self.runner,
                                 self.settings.lease_s)
            if job is None:
                return
            try:
                self._launch(job)
            except Exception:
                log.exception("could not start a worker for job %s; it stays queued", job.id)
                self.queue.release(job.id, job.attempt)
                self._start_backoff_until = time.monotonic() + 1.0
                return
            # The lease was taken at the claim: renew it now that the (possibly slow)
            # process start is behind us, not up to a renewal period later.
            self.queue.renew([(job.id, job.attempt)], self.settings.lease_s)

    def _launch(self, job: ClaimedJob) -> None:
        reader, writer = self._ctx.Pipe(duplex=False)
        out_dir = self.settings.jobs_dir / job.id
        process = self._ctx.Process(
            target=run_job,
            name=f"fixture-job-{job.id}",
            args=(writer, job.id, os.fspath(self.store.geometry_path(job.mesh_id)), job.params,
                  os.fspath(out_dir), self.settings.max_triangles,
                  self.settings.worker_memory_bytes, self.settings.result_inline_max_bytes),
            kwargs={"limits": asdict(self.settings.job_limits())},
            daemon=True,
        )
        try:
            process.start()
        finally:
            writer.close()  # the child has its copy; closing ours makes its exit an EOF here
        now = time.monotonic()
        self._running[job.id] = _Attempt(job, process, reader, now, now + job.time_limit_s)
        log.info("job %s attempt %d started in pid %s", job.id, job.attempt, process.pid)

    def _drain(self, attempt: _Attempt) -> None:
        while not attempt.eof:
            try:
                if not attempt.conn.poll():
                    return
                kind, payload = attempt.conn.recv()
            except (EOFError, OSError):
                attempt.eof = True
                return
            if kind == "progress":
                payload["updated_at"] = time.time()
                attempt.progress = payload
            else:
                attempt.outcome = (kind, payload)

    def _flush_progress(self, now: float) -> None:
        for attempt in self._running.values():
            progress = attempt.progress
            if progress is None or progress is attempt.flushed:
                continue
            new_phase = attempt.flushed is None or progress["phase"] != attempt.flushed["phase"]
            if new_phase or now - attempt.flushed_at >= PROGRESS_FLUSH_S:
                # A refused progress write (a full disk) is skipped: the next one may pass.
                self._tolerant("writing progress", self.queue.update_progress,
                               attempt.job.id, attempt.job.attempt, progress)
                attempt.flushed, attempt.flushed_at = progress, now

    def _end(self, attempt: _Attempt, status: JobStatus, outcome_label: str, **kwargs) -> None:
        self._running.pop(attempt.job.id, None)
        attempt.conn.close()
        elapsed = time.monotonic() - attempt.started
        self.metrics.solve_seconds.observe(elapsed, outcome=outcome_label)
        if status is not JobStatus.cancelled:
            written = self._write_end(attempt.job, status, attempt.progress, **kwargs)
            if written is False:
                outcome_label = "cancelled"  # cancelled while its result was on the way
        log.info("job %s attempt %d %s after %.2f s", attempt.job.id, attempt.job.attempt,
                 outcome_label, elapsed)

    def _reap(self, attempt: _Attempt) -> None:
        attempt.process.join(1.0)
        if attempt.outcome is not None:
            kind, payload = attempt.outcome
            if kind == "result":
                self._end(attempt, JobStatus.succeeded, "succeeded", **result_fields(payload))
            elif kind == "infrastructure":
                self._running.pop(attempt.job.id, None)
                attempt.conn.close()
                self._requeue_infrastructure(attempt.job, payload)
            else:
                self._end(attempt, JobStatus.failed, "failed", error=payload)
            return
        exitcode = attempt.process.exitcode
        self.metrics.worker_crashes.inc()
        reason = _exit_reason(exitcode)
        log.warning("job %s: %s", attempt.job.id, reason)
        self._end(attempt, JobStatus.failed, "crashed", error=problem_body(
            "worker-crashed", f"{reason}; only this job was affected",
            exit_code=exitcode, worker_pid=attempt.process.pid))

    def _kill(self, attempt: _Attempt) -> None:
        attempt.process.kill()
        attempt.process.join(5.0)

    def _time_out(self, attempt: _Attempt) -> None:
        self._kill(attempt)
        self._drain(attempt)
        if attempt.outcome is not None:  # it finished just in time
            self._reap(attempt)
            return
        limit = attempt.job.time_limit_s
        self._end(attempt, JobStatus.failed, "timed_out", error=problem_body(
            "time-limit-exceeded", f"the job ran longer than its time limit of {limit} s "
            f"and its worker was stopped", time_limit_s=limit))

    def _drop_taken_over(self, attempt: _Attempt) -> None:
        """Stop an attempt the store no longer gives this executor; write nothing for it."""
        self._kill(attempt)
        self._running.pop(attempt.job.id, None)
        attempt.conn.close()
        log.warning("job %s attempt %d was taken over (its lease ran out): worker stopped",
                    attempt.job.id, attempt.job.attempt)

    def _apply_cancels(self) -> None:
        with self._lock:
            cancels, self._cancels = self._cancels, set()
        for job_id in cancels:
            attempt = self._running.get(job_id)
            if attempt is not None:
                self._kill(attempt)
                self._end(attempt, JobStatus.cancelled, "cancelled")

    def _shutdown(self) -> None:
        for attempt in list(self._running.values()):
            self._kill(attempt)
            attempt.conn.close()
            self.queue.release(attempt.job.id, attempt.job.attempt)
            log.info("job %s re-queued at shutdown", attempt.job.id)
        self._running.clear()

