"""A succeeded job's regions at another alpha: Algorithm 3 on the arrays its worker stored.

The one computation the API process does itself, on purpose. A new alpha changes only
Algorithm 3's zones; the worker that finished the job stored what Algorithm 3 needs
(:data:`service.store.artefacts.BASIS_FILE`, a :class:`fixture_core.RegionBasis`: trusted
arrays this service wrote, never a client's bytes), so a new alpha is one read of them and
one pass of :func:`fixture_core.regions_for`: no mesh parsing, no refinement, no search,
tens of milliseconds of numpy on a 20,000-candidate job (``bench/bench_alpha.py``). A
worker process, or a one-shot process like an upload inspection, would cost more than that
to start. The routes run it in the thread pool under ``Services.analysis_limiter`` (the
``analysis_concurrency`` setting), so a burst of slider moves waits for a slot instead of
taking every thread.

Each set is kept beside the job in ``regions/<id>/`` (``regions.csv``, then
``regions.json``, whose presence says the set is complete), named by the alpha's shortest
round-trip decimal (``0.5``, ``1e-05``); the files are served as they are, like every other
artefact, and go when the job does.
"""

from __future__ import annotations

import json
import math
import os
import time
from functools import lru_cache
from pathlib import Path

import fixture_core as fc
from fixture_core import export

from .store.artefacts import BASIS_FILE, job_dir, regions_dir, write_atomic

__all__ = ["BasisMissing", "compute_regions", "parse_regions_id", "regions_id"]

#: Bases kept in memory (a 20,000-candidate job's is about 3 MB): a slider moved back and
#: forth reads its job's arrays once.
CACHED_BASES = 8
#: Sets kept per job. Each POST of a new alpha writes one, so without a bound a client (or a
#: view link) could fill the disk one alpha at a time; the oldest go first, and any of them
#: is recomputed by posting its alpha again.
MAX_STORED_SETS = 32


class BasisMissing(LookupError):
    """The job finished before its worker stored a regions basis."""


def regions_id(alpha: float) -> str:
    """The canonical name of the regions at ``alpha``: its shortest round-trip decimal."""
    return repr(float(alpha))


def parse_regions_id(value: str) -> str | None:
    """``regions_id`` of any spelling of an alpha in (0, 1) (``0.5``, ``5e-1``), else None."""
    try:
        alpha = float(value)
    except ValueError:
        return None
    return regions_id(alpha) if 0 < alpha < 1 and math.isfinite(alpha) else None


@lru_cache(maxsize=CACHED_BASES)
def _load_basis(path: str, mtime_ns: int, size: int) -> fc.RegionBasis:
    del mtime_ns, size  # part of the cache key: a rewritten file is read again
    return fc.RegionBasis.load(path)


def _basis(jobs_dir: Path, job_id: str) -> fc.RegionBasis:
    path = job_dir(jobs_dir, job_id) / BASIS_FILE
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise BasisMissing(job_id) from None
    return _load_basis(os.fspath(path), st.st_mtime_ns, st.st_size)


def compute_regions(jobs_dir: Path, job_id: str, alpha: float,
                    links: dict) -> tuple[float, float]:
    """Algorithm 3 at ``alpha`` on the job's stored basis, written beside the job.

    Parameters
    ----------
    jobs_dir : Path
    job_id : str
    alpha : float
        In (0, 1) (checked by the request model).
    links : dict
        ``url`` and ``regions_csv_url`` of the set, stored in ``regions.json``.

    Returns
    -------
    wall_ms, cpu_ms : float
        Milliseconds spent, reading the arrays and writing the files included: wall-clock,
        and this thread's CPU time (what a busy machine does not inflate).

    Raises
    ------
    BasisMissing
    """
    t0, c0 = time.perf_counter(), time.thread_time()
    basis = _basis(jobs_dir, job_id)
    icr = fc.regions_for(basis, alpha).to_dict()
    rid = regions_id(alpha)
    _evict_oldest(jobs_dir, job_id, MAX_STORED_SETS - 1)
    folder = regions_dir(jobs_dir, job_id, rid)
    write_atomic(folder / "regions.csv",
                 export.regions_csv_chunks({"icr": icr}, basis.triangles,
                                           source_face=basis.source_face))
    ms = 1e3 * (time.perf_counter() - t0)
    doc = {"id": rid, "job_id": job_id, "alpha": float(alpha), "icr": icr,
           "seconds": ms / 1e3, **links}
    # Finite by construction (an unbounded max_move is already null): strict JSON.
    write_atomic(folder / "regions.json", json.dumps(doc, allow_nan=False,
                                                     separators=(",", ":")))
    return 1e3 * (time.perf_counter() - t0), 1e3 * (time.thread_time() - c0)


def stored_sets(jobs_dir: Path, job_id: str) -> list[str]:
    """Ids of the complete sets kept for a job, by alpha."""
    base = regions_dir(jobs_dir, job_id)
    if not base.is_dir():
        return []
    ids = [e.name for e in base.iterdir() if (e / "regions.json").is_file()]
    return sorted(ids, key=float)


def _evict_oldest(jobs_dir: Path, job_id: str, keep: int) -> None:
    """Remove the oldest sets of a job until at most ``keep`` remain."""
    import shutil

    base = regions_dir(jobs_dir, job_id)
    if not base.is_dir():
        return
    sets = sorted((e for e in base.iterdir() if e.is_dir()),
                  key=lambda e: (e / "regions.json").stat().st_mtime_ns
                  if (e / "regions.json").is_file() else 0)
    for old in sets[:max(0, len(sets) - keep)]:
        shutil.rmtree(old, ignore_errors=True)
