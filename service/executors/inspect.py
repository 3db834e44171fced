"""Upload inspection (and fixture evaluation) in a process of its own: the API process never
holds a parsed mesh.

Parsing and checking an STL (:func:`service.storage.inspect_stl`) costs about 1 kB a
triangle. Done in an API thread, four concurrent uploads of a million triangles each took the
API process 2 GB above idle, and most of it stayed allocated afterwards (the allocator does
not give it back). Here each inspection runs in a fresh process from the forkserver (one task
per process, so its memory goes back to the system when it exits), at most ``workers`` at
once, with an address-space limit derived from ``upload_memory_bytes``.

``POST /v1/evaluations`` (:meth:`Inspector.evaluate`) runs the same way: it parses the stored
mesh and builds a contact set, as a small solve does, and its size was checked against the
job limits before it got here.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import threading
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from ..core.problems import ProblemError, problem_body

__all__ = ["Inspector"]

#: Address space an inspection may use beyond ``upload_memory_bytes``: the interpreter,
#: numpy's and trimesh's code and BLAS's reservations.
_BASE_ADDRESS_SPACE = 2 * 1024**3


def _limit(address_space: int) -> None:
    if address_space > 0:
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (address_space, address_space))


def _inspect(path: str, max_triangles: int, filename: str | None = None,
             media_type: str | None = None, tolerance: float | None = None):
    """In the child: ``("ok", summary, format)`` or ``("problem", body)``.

    Every format is read here (STEP tessellated, the others parsed), so the conversion's
    memory and any crash of Open CASCADE stay in this one-shot process.
    """
    import fixture_core as fc

    from ..core.problems import problem_from_fixture_error
    from ..storage import inspect_upload

    try:
        summary, fmt = inspect_upload(Path(path), max_triangles, filename, media_type,
                                      tolerance)
        return "ok", summary, fmt
    except fc.FixtureError as exc:
        # As a problem body, not the exception: errors with keyword fields do not unpickle.
        return "problem", problem_from_fixture_error(exc)
    except MemoryError:
        return "problem", problem_body(
            "payload-too-large", "the mesh needs more memory to inspect than an upload may "
                                 "use (the upload_memory_bytes setting)")


def _evaluate(path: str, kwargs: dict, max_triangles: int):
    """In the child: ``("ok", json_text, milliseconds)`` or ``("problem", body)``."""
    import time

    import fixture_core as fc

    from ..core.problems import problem_from_fixture_error
    from .attempt import to_json

    t0 = time.perf_counter()
    try:
        part = fc.load_part(path, max_triangles=max_triangles)
        text = to_json(fc.evaluate(part, **kwargs).to_dict())
        return "ok", text, 1e3 * (time.perf_counter() - t0)
    except fc.FixtureError as exc:
        return "problem", problem_from_fixture_error(exc)
    except MemoryError:
        return "problem", problem_body(
            "limit-exceeded", "the evaluation needs more memory than this service gives one "
                              "(the upload_memory_bytes setting); submit a job instead")


def _problem(body: dict) -> ProblemError:
    code = body["type"].rsplit("/", 1)[-1]
    extensions = {k: v for k, v in body.items()
                  if k not in ("type", "title", "status", "detail", "instance")}
    return ProblemError(code, body["detail"], **extensions)


class Inspector:
    """A small pool of one-shot inspection processes.

    Parameters
    ----------
    settings : Settings
        ``workers`` (processes at once), ``start_method``, ``upload_memory_bytes``.
    """

    def __init__(self, settings):
        self._processes = max(1, settings.workers)
        self._context = multiprocessing.get_context(settings.start_method)
        self._address_space = (settings.upload_memory_bytes + _BASE_ADDRESS_SPACE
                               if settings.upload_memory_bytes else 0)
        self._lock = threading.Lock()
        self._pool = self._new_pool()

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=self._processes, mp_context=self._context,
                                   max_tasks_per_child=1, initializer=_limit,
                                   initargs=(self._address_space,))

    async def inspect(self, path, max_triangles: int, filename: str | None = None,
                      media_type: str | None = None, tolerance: float | None = None
                      ) -> tuple[dict, str]:
        """``(summary, format)`` of the file at ``path``; a problem for a bad or huge file.

        A non-STL file's tessellation is left at ``<path>.tess.npz``.
        """
        # The child died (killed, or past its memory limit in native code): a clear answer.
        return await self._run(ProblemError(
            "payload-too-large", "the mesh could not be inspected within the memory an upload "
            "may use (the upload_memory_bytes setting), or its reader crashed on it"),
            _inspect, os.fspath(path), max_triangles, filename, media_type, tolerance)

    async def evaluate(self, path, kwargs: dict, max_triangles: int) -> tuple[str, float]:
        """``fixture_core.evaluate`` of the STL at ``path`` in a one-shot process.

        Returns the evaluation's JSON text and the milliseconds it took in the child; a
        problem for an evaluation the core refuses.
        """
        return await self._run(ProblemError(
            "limit-exceeded", "the evaluation could not finish within the memory an upload "
            "may use (the upload_memory_bytes setting); submit a job instead"),
            _evaluate, os.fspath(path), kwargs, max_triangles)

    async def _run(self, broken: ProblemError, fn, *args):
        """``fn(*args)`` in a one-shot child: its result, or its problem raised; ``broken``
        raised when the child died, and a fresh pool made for the next call."""
        with self._lock:
            pool = self._pool
        try:
            outcome = await asyncio.wrap_future(pool.submit(fn, *args))
        except BrokenProcessPool:
            with self._lock:
                if self._pool is pool:
                    self._pool = self._new_pool()
            raise broken from None
        if outcome[0] == "problem":
            raise _problem(outcome[1])
        return outcome[1], outcome[2]

    def close(self) -> None:
        with self._lock:
            self._pool.shutdown(wait=False, cancel_futures=True)
