"""What runs inside a worker process: one attempt of one job.

The dispatcher starts one process per attempt (forkserver or spawn, never fork) with
:func:`run_job` as its target. The process loads the mesh itself, so the API process never
holds solver-sized data, and talks to the dispatcher over a one-way pipe:

- ``("progress", {...})`` at most every :data:`PROGRESS_INTERVAL_S` and at each new phase;
- then exactly one of ``("result", json_text)`` or ``("error", problem_dict)``.

Cancellation and time limits are enforced from outside by killing the process, which is
exact whatever the solver is doing; the process itself only watches for its parent going
away (the service was killed), and then stops instead of finishing work nobody will read.
"""

import os

# BLAS pools sized to the machine would oversubscribe the cores: the service already runs
# `workers` processes in parallel. This must happen before numpy is first imported in this
# interpreter, which is why it is at the very top and why `service/__init__.py` is empty.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import json  # noqa: E402
import math  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

import numpy  # noqa: E402, F401  (imported here so the forkserver preloads it once)

import fixture_core as fc  # noqa: E402

from .core.logs import log_worker_exception  # noqa: E402
from .core.problems import problem_body, problem_from_fixture_error  # noqa: E402

__all__ = ["PROGRESS_INTERVAL_S", "run_job", "solver_kwargs"]

#: Least time between two progress messages; the solver reports every iteration.
PROGRESS_INTERVAL_S = 0.2
_PARENT_POLL_S = 0.5
#: Niceness added to worker processes (bench_service.py: poll p99 7 ms instead of 230 ms
#: with both cores solving).
WORKER_NICE = 10


def solver_kwargs(params: dict) -> dict:
    """``fixture_core.solve`` keyword arguments from a job's stored params."""
    kwargs = {k: v for k, v in params.items() if k != "time_limit_s"}
    if kwargs.get("forbidden") is not None:
        # Empty kinds are left out: "cones: []" must not mean "no approach allowed".
        kwargs["forbidden"] = {k: v for k, v in kwargs["forbidden"].items() if v}
    return kwargs


def _watch_parent(parent_pid: int) -> None:
    """Exit when the parent dies: its pid changes when this process is re-parented."""
    while True:
        time.sleep(_PARENT_POLL_S)
        if os.getppid() != parent_pid:
            os._exit(3)


def _limit_memory(limit_bytes: int) -> None:
    """Cap this process's address space: an allocation beyond it raises MemoryError."""
    if limit_bytes > 0:
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))


def _out_of_memory(limit_bytes: int) -> dict:
    return problem_body(
        "out-of-memory",
        "the solver needed more memory than this worker may use"
        + (f" ({limit_bytes} bytes, the worker_memory_bytes setting)" if limit_bytes else ""),
        limit_bytes=limit_bytes or None)


def run_job(conn, job_id: str, blob_path: str, params: dict, out_dir: str,
            max_triangles: int, memory_limit: int = 0, limits: dict | None = None) -> None:
    """Solve one job and send the outcome through ``conn``; the process target.

    Parameters
    ----------
    conn : multiprocessing.connection.Connection
        Write end of the pipe to the dispatcher.
    job_id : str
    blob_path : str
        The mesh's STL file.
    params : dict
        The job's stored params.
    out_dir : str
        Where to write ``contact-mesh.stl`` and ``contact-mesh.ply``.
    max_triangles : int
    memory_limit : int
        Address-space limit in bytes (``RLIMIT_AS``); 0 for none.
    limits : dict, optional
        ``fixture_core.JobLimits`` fields, the ones the API checked the job against
        (default: the core's defaults with ``memory_limit``).
    """
    # Solving is batch work: below the API process in CPU priority, so that polls and
    # uploads are answered promptly even when every core runs a solver.
    os.nice(WORKER_NICE)
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()
    pid = os.getpid()
    # After the watcher thread (its stack is mapped already), before anything job-sized.
    _limit_memory(memory_limit)
    last = {"phase": None, "time": 0.0}

    def progress(phase: str, iteration: int, best_quality) -> None:
        now = time.monotonic()
        if phase == last["phase"] and now - last["time"] < PROGRESS_INTERVAL_S:
            return None
        last.update(phase=phase, time=now)
        conn.send(("progress", {
            "phase": phase,
            "iteration": int(iteration),
            "best_quality": None if best_quality is None else float(best_quality),
            "worker_pid": pid,
        }))
        return None

    try:
        conn.send(("progress", {"phase": "load", "iteration": 0, "best_quality": None,
                                "worker_pid": pid}))
        part = fc.load_part(blob_path, max_triangles=max_triangles)
        kwargs = solver_kwargs(params)
        # The API's check again, on the loaded part: a job queued under other limits, or
        # submitted past the API, is refused here before it allocates anything job-sized.
        fc.check_job(kwargs, fc.PartMeasure.of(part),
                     fc.JobLimits(**limits) if limits else fc.JobLimits(max_memory_bytes=memory_limit))
        result = fc.solve(part, progress=progress, **kwargs)
        text = _to_json(result.to_dict())
        _write_contact_mesh(result.contact_set.to_trimesh(), out_dir)
        conn.send(("result", text))
    except fc.FixtureError as exc:
        conn.send(("error", problem_from_fixture_error(exc)))
    except MemoryError:
        conn.send(("error", _out_of_memory(memory_limit)))
    except Exception as exc:
        # The traceback goes to the server log (stderr is inherited), never to the client.
        log_worker_exception(f"unexpected {type(exc).__name__} in the solver", job_id=job_id)
        conn.send(("error", problem_body(
            "solver-error", f"unexpected {type(exc).__name__} in the solver for job {job_id}")))
    finally:
        conn.close()


def _to_json(value) -> str:
    """Strict JSON; a stray NaN or infinity (JSON has neither) becomes null."""
    try:
        return json.dumps(value, allow_nan=False, separators=(",", ":"))
    except ValueError:
        return json.dumps(_finite(value), allow_nan=False, separators=(",", ":"))


def _finite(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _write_contact_mesh(mesh, out_dir: str) -> None:
    """Both downloads, each written to a temporary name and renamed (never half a file)."""
    os.makedirs(out_dir, exist_ok=True)
    for ext in ("stl", "ply"):
        final = os.path.join(out_dir, f"contact-mesh.{ext}")
        tmp = final + ".tmp"
        with open(tmp, "wb") as fh:
            fh.write(mesh.export(file_type=ext))
        os.replace(tmp, final)
