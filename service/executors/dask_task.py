"""What runs on a Dask worker: one attempt of one job, as one task.

The task gets the STL as a path on the shared data volume (never the bytes through the API
process), solves, writes the contact meshes next to the other replicas' job outputs and
returns ``("result", json_text)``, ``("error", problem)`` or ``("cancelled", None)``.

Progress goes to a Dask ``Variable`` named for the attempt, which the API replica that holds
the attempt reads. Cancel is cooperative: the solver calls the progress callback every
iteration, the callback looks at a Dask ``Event`` named for the job (set by whichever replica
received the ``DELETE``) and returns True, and the solver stops with ``SolveCancelled``.
"""

from __future__ import annotations

import os
import sys
import time
import traceback

__all__ = ["CANCEL_CHECK_S", "cancel_event_name", "progress_variable_name", "run_attempt"]

#: Least time between two progress publications and between two looks at the cancel event.
PROGRESS_INTERVAL_S = 0.2
CANCEL_CHECK_S = 0.1


def cancel_event_name(job_id: str) -> str:
    return f"fixture-cancel-{job_id}"


def progress_variable_name(job_id: str, attempt: int) -> str:
    return f"fixture-progress-{job_id}-{attempt}"


def run_attempt(job_id: str, attempt: int, blob_path: str, params: dict, out_dir: str,
                max_triangles: int) -> tuple[str, object]:
    """Solve one attempt on this Dask worker; see the module docstring."""
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from distributed import Event, Variable, get_worker

    import fixture_core as fc

    from ..core.problems import problem_body, problem_from_fixture_error
    from ..worker import _to_json, _write_contact_mesh, solver_kwargs

    try:
        worker = get_worker().address
    except ValueError:
        worker = None
    cancel = Event(cancel_event_name(job_id))
    channel = Variable(progress_variable_name(job_id, attempt))
    pid = os.getpid()
    last = {"phase": None, "time": 0.0, "checked": time.monotonic()}

    def publish(phase, iteration, best_quality) -> None:
        channel.set({"phase": phase, "iteration": int(iteration),
                     "best_quality": None if best_quality is None else float(best_quality),
                     "worker_pid": pid, "worker": worker})

    def progress(phase: str, iteration: int, best_quality):
        now = time.monotonic()
        if now - last["checked"] >= CANCEL_CHECK_S:
            last["checked"] = now
            if cancel.is_set():
                return True  # the solver raises SolveCancelled
        if phase == last["phase"] and now - last["time"] < PROGRESS_INTERVAL_S:
            return None
        last.update(phase=phase, time=now)
        publish(phase, iteration, best_quality)
        return None

    try:
        if cancel.is_set():
            return "cancelled", None
        publish("load", 0, None)
        part = fc.load_part(blob_path, max_triangles=max_triangles)
        result = fc.solve(part, progress=progress, **solver_kwargs(params))
        text = _to_json(result.to_dict())
        _write_contact_mesh(result.contact_set.to_trimesh(), out_dir)
        # One line per attempt that ran to completion (the scale-out tests count them).
        print(f"fixture-task completed job={job_id} attempt={attempt} worker={worker}",
              file=sys.stderr, flush=True)
        return "result", text
    except fc.SolveCancelled:
        print(f"fixture-task cancelled job={job_id} attempt={attempt} worker={worker}",
              file=sys.stderr, flush=True)
        return "cancelled", None
    except fc.FixtureError as exc:
        return "error", problem_from_fixture_error(exc)
    except MemoryError:
        return "error", problem_body("out-of-memory",
                                     "the solver needed more memory than this worker has")
    except Exception as exc:
        traceback.print_exc(file=sys.stderr)
        return "error", problem_body(
            "solver-error", f"unexpected {type(exc).__name__} in the solver for job {job_id}")
