"""What runs on a Dask worker: one attempt of one job, as one task.

The task gets the STL as a path on the shared data volume (never the bytes through the API
process) and runs :func:`service.executors.attempt.run_solve`, as the local executor's
workers do: it solves, writes every artefact into the job's folder on that volume and
returns ``("result", payload)``, ``("error", problem)`` or ``("cancelled", None)``.

Progress goes to a Dask ``Variable`` named for the attempt, which the API replica that holds
the attempt reads. Cancel is cooperative: a helper thread of the task long-polls a Dask
``Event`` named for the attempt (set by whichever replica received the cancel); the solver calls
the progress callback every iteration, the callback sees the flag and returns True, and the
solver stops with ``SolveCancelled``.
"""

from __future__ import annotations

import os
import sys
import threading
import time

__all__ = ["PROGRESS_INTERVAL_S", "cancel_event_name", "progress_variable_name", "run_attempt"]

#: Least time between two progress publications; also the longest wait of one long poll of
#: the cancel event (a set event ends the wait at once).
PROGRESS_INTERVAL_S = 0.2


def cancel_event_name(job_id: str, attempt: int) -> str:
    # Per attempt: stopping an attempt (cancel, time limit, shutdown) never stops the next.
    return f"fixture-cancel-{job_id}-{attempt}"


def progress_variable_name(job_id: str, attempt: int) -> str:
    return f"fixture-progress-{job_id}-{attempt}"


def run_attempt(job_id: str, attempt: int, blob_path: str, params: dict, out_dir: str,
                max_triangles: int, inline_max: int = 1 << 20,
                limits: dict | None = None) -> tuple[str, object]:
    """Solve one attempt on this Dask worker; see the module docstring."""
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from distributed import Event, Variable, get_worker

    from .attempt import run_solve

    try:
        worker = get_worker().address
    except ValueError:
        worker = None
    cancel = Event(cancel_event_name(job_id, attempt))
    channel = Variable(progress_variable_name(job_id, attempt))
    pid = os.getpid()
    # The solver thread never waits on the scheduler: a helper thread publishes the latest
    # progress and long-polls the cancel event (each Dask call from the solver thread would
    # wait for the worker's event loop, which needs the GIL the solver holds).
    stop = threading.Event()
    done = threading.Event()
    latest: dict = {"value": None, "sent": None, "phase": None, "time": 0.0}

    def record(phase, iteration, best_quality) -> None:
        latest["value"] = {"phase": phase, "iteration": int(iteration),
                           "best_quality": None if best_quality is None else float(best_quality),
                           "worker_pid": pid, "worker": worker}

    def publish() -> None:
        value = latest["value"]
        if value is not None and value is not latest["sent"]:
            channel.set(value)
            latest["sent"] = value

    def helper() -> None:
        while not done.is_set():
            try:
                publish()
                if done.is_set():
                    return
                if cancel.wait(timeout=PROGRESS_INTERVAL_S):
                    stop.set()
                    return
            except Exception:  # the scheduler is unreachable for a moment: try again
                time.sleep(PROGRESS_INTERVAL_S)

    def progress(phase: str, iteration: int, best_quality):
        if stop.is_set():
            return True  # the solver raises SolveCancelled
        now = time.monotonic()
        if phase != latest["phase"] or now - latest["time"] >= PROGRESS_INTERVAL_S:
            latest.update(phase=phase, time=now)
            record(phase, iteration, best_quality)
        return None

    watcher = threading.Thread(target=helper, name=f"fixture-{job_id}", daemon=True)
    try:
        if cancel.is_set():
            return "cancelled", None
        record("load", 0, None)
        publish()
        watcher.start()
        kind, payload = run_solve(job_id, blob_path, params, out_dir,
                                  max_triangles=max_triangles, inline_max=inline_max,
                                  progress=progress, limits=limits)
        done.set()
        publish()
        # One line per attempt that ran to completion or was stopped (the scale-out tests
        # count them).
        if kind == "cancelled":
            print(f"fixture-task cancelled job={job_id} attempt={attempt} worker={worker}",
                  file=sys.stderr, flush=True)
        elif kind == "result":
            print(f"fixture-task completed job={job_id} attempt={attempt} worker={worker}",
                  file=sys.stderr, flush=True)
        return kind, payload
    finally:
        # Not joined: it may be in a long poll of the cancel event, and ends after it.
        done.set()
