"""What runs inside a worker process: one attempt of one job.

The dispatcher starts one process per attempt (forkserver or spawn, never fork) with
:func:`run_job` as its target. The process loads the mesh itself, so the API process never
holds solver-sized data, and talks to the dispatcher over a one-way pipe:

- ``("progress", {...})`` at most every :data:`PROGRESS_INTERVAL_S` and at each new phase;
- then exactly one of ``("result", payload)`` or ``("error", problem_dict)``, as
  :func:`service.executors.attempt.run_solve` returns them (the attempt itself, shared with
  the Dask executor: load, solve, and write every artefact into the job's folder).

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
# No huge-page advice on numpy's large arrays (an operator may set it back to 1): a worker or
# inspector is short-lived and its arrays are fresh, and where the kernel's THP defrag is
# "madvise" each advised fault may compact memory first. bench/bench_size.py --no-thp: a
# 1M-triangle part's load_part 2.2 s -> 1.1 s, the whole native case 3.6 s -> 2.4 s.
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")

import threading  # noqa: E402
import time  # noqa: E402

import numpy  # noqa: E402, F401  (imported here so the forkserver preloads it once)

import fixture_core  # noqa: E402, F401  (likewise: the solver, trimesh and scipy)

from .executors.attempt import run_solve, solver_kwargs  # noqa: E402

__all__ = ["PROGRESS_INTERVAL_S", "run_job", "solver_kwargs"]

#: Least time between two progress messages; the solver reports every iteration.
PROGRESS_INTERVAL_S = 0.2
_PARENT_POLL_S = 0.5
#: Niceness added to worker processes (bench_service.py: poll p99 7 ms instead of 230 ms
#: with both cores solving).
WORKER_NICE = 10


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


def run_job(conn, job_id: str, blob_path: str, params: dict, out_dir: str,
            max_triangles: int, memory_limit: int = 0, inline_max: int = 1 << 20,
            limits: dict | None = None) -> None:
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
        The job's folder: where the artefacts go (``service.executors.attempt``).
    max_triangles : int
    memory_limit : int
        Address-space limit in bytes (``RLIMIT_AS``); 0 for none.
    inline_max : int
        Results up to this many bytes of JSON also come back through the pipe.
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
        conn.send(run_solve(job_id, blob_path, params, out_dir, max_triangles=max_triangles,
                            inline_max=inline_max, progress=progress,
                            memory_limit=memory_limit, limits=limits))
    finally:
        conn.close()
