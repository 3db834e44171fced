"""One attempt of one job, as both executors run it: load, solve, write every artefact.

:func:`run_solve` is the part of an attempt that is the same wherever it runs: the local
executor's worker process (:mod:`service.worker`) and a Dask task
(:mod:`service.executors.dask_task`) both call it and differ only in how progress travels,
how a cancel arrives and how the outcome gets back. It returns the outcome instead of
sending it:

- ``("result", payload)`` with ``payload`` from :func:`write_artefacts`;
- ``("error", problem)`` (a problem object, as a failed job's ``error``);
- ``("cancelled", None)`` when the progress callback asked the solver to stop;
- ``("infrastructure", problem)`` when the job's folder could not be written (a full or
  read-only data folder): not the job's fault, so the executor queues it again.

Every artefact a client can download (:data:`service.store.ARTEFACTS`) is written here, in
the worker, before the result is reported: the API process never parses a mesh, builds an
export or parses a result. A result larger than ``inline_max`` bytes does not travel back at
all (not through the pipe, not through Dask): the executor records its size and the API
serves ``result.json`` from the job's folder.

Each file is replaced whole (:func:`service.store.write_atomic`), never half-written. Solves
are seeded, so two attempts of one job (a Dask attempt that outlived its lease, say) write
the same fixture, regions and meshes; only the timings in ``stats`` may differ, so a
superseded attempt finishing last can leave a ``result.json`` a few bytes off the job's
``result_bytes`` (every download still carries its own file's ``Content-Length``).
"""

from __future__ import annotations

import copy
import errno
import math
import os

import numpy as np

import fixture_core as fc
from fixture_core import export

from ..core.disk import is_unwritable
from ..core.logs import log_worker_exception
from ..core.problems import problem_body, problem_from_fixture_error
from ..store import partcache
from ..store.artefacts import BASIS_FILE, write_atomic

__all__ = ["result_fields", "run_solve", "solver_kwargs", "to_json", "write_artefacts"]


def solver_kwargs(params: dict) -> dict:
    """``fixture_core.solve`` keyword arguments from a job's stored params."""
    kwargs = {k: v for k, v in params.items() if k != "time_limit_s"}
    if kwargs.get("forbidden") is not None:
        # Empty kinds are left out: "cones: []" must not mean "no approach allowed".
        # (A B-rep face index 0 is a value, not an empty kind.)
        kwargs["forbidden"] = {k: v for k, v in kwargs["forbidden"].items()
                               if v is not None and v != [] and v != {}}
    return kwargs


def to_json(value) -> str:
    """Strict JSON; a stray NaN or infinity (JSON has neither) becomes null."""
    import json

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


def _source_faces_chunks(source_face: np.ndarray, chunk: int = 65536):
    yield "candidate,face\n"
    for start in range(0, len(source_face), chunk):
        faces = source_face[start:start + chunk].tolist()
        yield "".join(f"{start + i},{f}\n" for i, f in enumerate(faces))


def write_artefacts(result: fc.FixtureResult, out_dir: str, inline_max: int) -> dict:
    """Write every download of a solved job into ``out_dir``; the outcome's payload.

    Parameters
    ----------
    result : fixture_core.FixtureResult
    out_dir : str
        The job's folder (created if missing).
    inline_max : int
        Results of at most this many bytes of JSON are also returned as text, to be stored
        with the job and embedded in ``GET /v1/jobs/{id}``.

    Returns
    -------
    dict
        ``result_bytes`` (size of ``result.json``), ``result_json`` (its text, or ``None``
        when larger than ``inline_max``) and ``artefact_bytes`` (all files together, for the
        tenant's storage quota).
    """
    doc = result.to_dict()
    text = to_json(doc)
    cs = result.contact_set
    mesh = cs.to_trimesh()
    tris = np.asarray(mesh.triangles, dtype=np.float64)
    source_face = np.asarray(cs.source_face, dtype=np.int64)
    out = os.fspath(out_dir)
    # Each file is built just before it is written, so that only one is in memory at a time.
    # result.json goes last: its presence says the set is complete.
    written = 0
    for name, content in (
        ("contact-mesh.stl", lambda: mesh.export(file_type="stl")),
        ("contact-mesh.ply", lambda: mesh.export(file_type="ply")),
        ("result.glb", lambda: export.to_glb(doc, tris)),
        ("result.ply", lambda: export.to_ply(doc, mesh)),
        ("regions.csv", lambda: export.regions_csv_chunks(doc, tris, source_face=source_face)),
        ("source-faces.csv", lambda: _source_faces_chunks(source_face)),
        # Not a download: what POST /v1/jobs/{id}/regions needs for a new alpha.
        (BASIS_FILE, lambda: result.basis.to_bytes()),
    ):
        written += write_atomic(os.path.join(out, name), content())
    size = write_atomic(os.path.join(out, "result.json"), text)
    return {"result_bytes": size, "result_json": text if size <= inline_max else None,
            "artefact_bytes": written + size}


def result_fields(payload) -> dict:
    """:meth:`JobQueue.finish` keywords from a ``("result", payload)`` outcome."""
    if isinstance(payload, str):  # a worker of the previous release: the JSON text itself
        return {"result_json": payload, "result_bytes": len(payload.encode())}
    return {"result_json": payload["result_json"], "result_bytes": int(payload["result_bytes"]),
            "artefact_bytes": payload.get("artefact_bytes")}


def out_of_memory(limit_bytes: int) -> dict:
    return problem_body(
        "out-of-memory",
        "the solver needed more memory than this worker may use"
        + (f" ({limit_bytes} bytes, the worker_memory_bytes setting)" if limit_bytes else ""),
        limit_bytes=limit_bytes or None)


def run_solve(job_id: str, blob_path: str, params: dict, out_dir: str, *, max_triangles: int,
              inline_max: int, progress, memory_limit: int = 0,
              limits: dict | None = None) -> tuple[str, object]:
    """Load the mesh, solve, write the artefacts; the attempt's outcome (module docstring).

    Parameters
    ----------
    job_id : str
    blob_path : str
        The mesh's STL file.
    params : dict
        The job's stored params.
    out_dir : str
        The job's folder, where the artefacts go.
    max_triangles : int
    inline_max : int
        See :func:`write_artefacts`.
    progress : callable
        ``progress(phase, iteration, best_quality)``, the solver's callback; returning
        True stops the solve (``("cancelled", None)``).
    memory_limit : int
        The worker's address-space limit, named in an ``out-of-memory`` problem (0: none).
    limits : dict, optional
        ``fixture_core.JobLimits`` fields, the ones the API checked the job against
        (default: the core's defaults with ``memory_limit``).
    """
    try:
        part = fc.load_part(blob_path, max_triangles=max_triangles)
        kwargs = solver_kwargs(params)
        # The API's check again, on the loaded part: a job queued under other limits, or
        # submitted past the API, is refused here before it allocates anything job-sized.
        fc.check_job(kwargs, fc.PartMeasure.of(part),
                     fc.JobLimits(**limits) if limits else fc.JobLimits(max_memory_bytes=memory_limit))
        # The torque scale and the upper limit of this mesh and contact set, if an earlier
        # job computed them (service.store.partcache); filled by this solve otherwise.
        entry_path = partcache.cache_path(partcache.cache_dir_of(out_dir), blob_path, kwargs)
        before = partcache.load_entry(entry_path)
        cache = copy.deepcopy(before)
        try:
            result = fc.solve(part, progress=progress, cache=cache, **kwargs)
        except fc.InvalidParameterError as exc:
            if exc.parameter != "cache":
                raise
            # An entry of another contact set under this name (it cannot happen unless the
            # contact set is not reproducible): solve afresh and replace it.
            cache, before = {}, None
            result = fc.solve(part, progress=progress, cache=cache, **kwargs)
        partcache.save_entry(entry_path, cache, before)
        progress("artefacts", 0, float(result.quality))
        return "result", write_artefacts(result, out_dir, inline_max)
    except fc.SolveCancelled:
        return "cancelled", None
    except fc.FixtureError as exc:
        return "error", problem_from_fixture_error(exc)
    except MemoryError:
        return "error", out_of_memory(memory_limit)
    except OSError as exc:
        if is_unwritable(exc):
            reason = errno.errorcode.get(exc.errno, str(exc.errno))
            return "infrastructure", problem_body(
                "storage-unavailable", f"the files of job {job_id} could not be written "
                f"({reason}): the data folder is full or read-only", errno=reason)
        return "error", _unexpected(job_id, exc)
    except Exception as exc:
        return "error", _unexpected(job_id, exc)


def _unexpected(job_id: str, exc: BaseException) -> dict:
    # The traceback goes to the server log (one JSON line on the inherited stderr), never
    # to the client.
    log_worker_exception(f"unexpected {type(exc).__name__} in the solver", job_id=job_id)
    return problem_body(
        "solver-error", f"unexpected {type(exc).__name__} in the solver for job {job_id}")
