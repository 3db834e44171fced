"""``/v1/jobs/{id}/regions``: a succeeded job's regions at another alpha, without a new search.

A new alpha changes only Algorithm 3's zones: the fixture, the contact set and every
wrench stay. The worker that finished the job stored what Algorithm 3 needs
(:data:`service.store.artefacts.BASIS_FILE`, :class:`fixture_core.RegionBasis`), so a new
alpha here is one read of trusted arrays and one pass of :func:`fixture_core.regions_for`:
no mesh parsing, no refinement, no search, tens of milliseconds of numpy. It runs in the
thread pool under :attr:`Services.analysis_limiter` (the ``analysis_concurrency`` setting),
so a burst of slider moves waits for a slot instead of taking every thread.

Each set is kept beside the job, in ``regions/<id>/`` of its folder (``regions.json``,
``regions.csv``), named by the alpha's shortest decimal form (``0.5``, ``1e-05``): posting
the same alpha again returns the stored set, and the set goes when the job does.
``Server-Timing: regions;dur=<ms>`` says how long the computation took.
"""

from __future__ import annotations

import json
import math
import os
import time
from functools import lru_cache
from pathlib import Path

from anyio import to_thread
from fastapi import APIRouter, Request
from fastapi.responses import Response

import fixture_core as fc
from fixture_core import export

from ...core.problems import ProblemError
from ...executors.attempt import to_json
from ...models import JobRegions, JobRegionsList, RegionsCreate
from ...store.artefacts import BASIS_FILE, REGION_ARTEFACTS, job_dir, regions_dir, write_atomic
from ..deps import Services, ServicesDep, owner_of
from ..errors import problem_responses
from ..views import JSONBytes, job_url
from .exports import _file, succeeded_job

router = APIRouter(prefix="/v1/jobs", tags=["regions"])

#: Bases kept in memory (a 20,000-candidate job's is about 3 MB): a slider moved back and
#: forth reads its job's arrays once.
_CACHED_BASES = 8


def regions_id(alpha: float) -> str:
    """The canonical name of the regions at ``alpha``: its shortest round-trip decimal."""
    return repr(float(alpha))


def _parse_id(job_id: str, value: str) -> str:
    try:
        alpha = float(value)
    except ValueError:
        alpha = math.nan
    if not 0 < alpha < 1:
        raise ProblemError("not-found", f"job {job_id} has no regions {value!r}: name them by "
                           f"their alpha, in (0, 1)", job_id=job_id)
    return regions_id(alpha)


@lru_cache(maxsize=_CACHED_BASES)
def _load_basis(path: str, mtime_ns: int, size: int) -> fc.RegionBasis:
    del mtime_ns, size  # part of the cache key: a rewritten file is read again
    return fc.RegionBasis.load(path)


def _basis(services: Services, job_id: str) -> fc.RegionBasis:
    path = job_dir(services.settings.jobs_dir, job_id) / BASIS_FILE
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise ProblemError(
            "artefact-missing", f"job {job_id} has no stored regions basis: it finished "
            f"before the service's workers wrote one; submit the job again",
            job_id=job_id, artefact=BASIS_FILE) from None
    return _load_basis(os.fspath(path), st.st_mtime_ns, st.st_size)


def _links(request: Request, job_id: str, rid: str) -> dict:
    url = f"{job_url(request, job_id)}/regions/{rid}"
    return {"url": url, "regions_csv_url": f"{url}/regions.csv"}


def _compute(services: Services, job_id: str, alpha: float) -> tuple[dict, float]:
    """Algorithm 3 at ``alpha`` on the job's stored basis; the document and its milliseconds."""
    t0 = time.perf_counter()
    basis = _basis(services, job_id)
    icr = fc.regions_for(basis, alpha).to_dict()
    ms = 1e3 * (time.perf_counter() - t0)
    rid = regions_id(alpha)
    doc = {"id": rid, "job_id": job_id, "alpha": float(alpha), "icr": icr,
           "seconds": ms / 1e3}
    folder = regions_dir(services.settings.jobs_dir, job_id, rid)
    # The CSV first: regions.json's presence says the set is complete.
    write_atomic(folder / "regions.csv",
                 export.regions_csv_chunks({"icr": icr}, basis.triangles,
                                           source_face=basis.source_face))
    write_atomic(folder / "regions.json", to_json(doc))
    return doc, ms


def _stored(services: Services, job_id: str, rid: str) -> dict | None:
    path = regions_dir(services.settings.jobs_dir, job_id, rid) / "regions.json"
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None


def _answer(request: Request, doc: dict, status: int, ms: float | None) -> Response:
    body = {**doc, **_links(request, doc["job_id"], doc["id"])}
    headers = {"Location": body["url"]}
    if ms is not None:
        headers["Server-Timing"] = f"regions;dur={ms:.3f}"
    return JSONBytes(to_json(body).encode(), status_code=status, headers=headers)


@router.post(
    "/{job_id}/regions",
    operation_id="createJobRegions",
    name="createJobRegions",
    status_code=201,
    response_model=JobRegions,
    responses={200: {"model": JobRegions,
                     "description": "These regions were computed before: the stored set"},
               201: {"description": "Computed now; Location is their URL",
                     "headers": {"Location": {"schema": {"type": "string"}},
                                 "Server-Timing": {"schema": {"type": "string"}}}},
               **problem_responses("validation-error", "job-not-found",
                                   "result-not-available", "artefact-missing")},
)
async def create_regions(job_id: str, body: RegionsCreate, request: Request,
                         services: ServicesDep) -> Response:
    """Regions of a succeeded job's fixture at another alpha: Algorithm 3 only, milliseconds.

    The fixture, the contact mesh and the candidate indices are the job's; only the zones
    change. A higher alpha may leave a contact's own triangle larger than its zone (the job
    refined the mesh for its own alpha only): that region then says ``seed_whole: false``
    and promises the contact point alone on that triangle (``max_move`` 0).
    ``alpha`` outside (0, 1) is ``422``; a job that has not succeeded is ``409``.
    """
    owner = owner_of(request)
    succeeded_job(services, job_id, owner)
    rid = regions_id(body.alpha)
    doc = _stored(services, job_id, rid)
    if doc is not None:
        return _answer(request, doc, 200, None)
    async with services.analysis_limiter:
        doc, ms = await to_thread.run_sync(_compute, services, job_id, body.alpha)
    return _answer(request, doc, 201, ms)


@router.get(
    "/{job_id}/regions",
    operation_id="listJobRegions",
    name="listJobRegions",
    response_model=JobRegionsList,
    responses=problem_responses("job-not-found", "result-not-available"),
)
def list_regions(job_id: str, request: Request, services: ServicesDep) -> Response:
    """The sets of regions computed for this job at other alphas, by alpha."""
    succeeded_job(services, job_id, owner_of(request))
    base = regions_dir(services.settings.jobs_dir, job_id)
    items = []
    for entry in sorted(Path(base).iterdir()) if base.is_dir() else ():
        if (entry / "regions.json").is_file():
            rid = entry.name
            items.append({"id": rid, "alpha": float(rid), "url": _links(request, job_id, rid)["url"]})
    items.sort(key=lambda x: x["alpha"])
    return JSONBytes(to_json({"items": items}).encode())


@router.get(
    "/{job_id}/regions/{regions_id}",
    operation_id="getJobRegions",
    name="getJobRegions",
    response_model=JobRegions,
    responses=problem_responses("job-not-found", "result-not-available", "not-found"),
)
def get_regions(job_id: str, regions_id: str, request: Request,
                services: ServicesDep) -> Response:
    """One set of regions, by its id or any spelling of its alpha (``0.5``, ``5e-1``)."""
    succeeded_job(services, job_id, owner_of(request))
    rid = _parse_id(job_id, regions_id)
    doc = _stored(services, job_id, rid)
    if doc is None:
        raise ProblemError("not-found", f"job {job_id} has no regions at alpha {rid}: POST "
                           f"{{\"alpha\": {rid}}} to /v1/jobs/{job_id}/regions first",
                           job_id=job_id, alpha=float(rid))
    return _answer(request, doc, 200, None)


@router.get(
    "/{job_id}/regions/{regions_id}/regions.csv",
    operation_id="downloadJobRegionsCsv",
    name="downloadJobRegionsCsv",
    response_class=Response,
    responses={200: {"content": {"text/csv": {"schema": {"type": "string"}}},
                     "description": REGION_ARTEFACTS["regions.csv"].description},
               304: {"description": "Not modified (If-None-Match names the current ETag)"},
               **problem_responses("job-not-found", "result-not-available", "not-found")},
)
def regions_csv(job_id: str, regions_id: str, request: Request,
                services: ServicesDep) -> Response:
    """Every candidate of every region of this set, one CSV row each (as the job's CSV)."""
    succeeded_job(services, job_id, owner_of(request))
    rid = _parse_id(job_id, regions_id)
    path = regions_dir(services.settings.jobs_dir, job_id, rid) / "regions.csv"
    missing = ProblemError("not-found", f"job {job_id} has no regions at alpha {rid}",
                           job_id=job_id, alpha=float(rid))
    return _file(request, path, missing, REGION_ARTEFACTS["regions.csv"].media_type,
                 f"{job_id}-regions-{rid}.csv")
