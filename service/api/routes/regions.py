"""``/v1/jobs/{id}/regions``: a succeeded job's regions at another alpha, without a new search.

The computation is :func:`service.analysis.compute_regions` (Algorithm 3 on the arrays the
job's worker stored; tens of milliseconds), run in the thread pool under
``Services.analysis_limiter``. Each set is kept beside the job, named by its alpha, and its
files are served as they are. ``Server-Timing: regions;dur=<ms>, regions-cpu;dur=<ms>``
says how long the computation took (wall clock, and its thread's CPU time).
"""

from __future__ import annotations

import json

from anyio import to_thread
from fastapi import APIRouter, Request
from fastapi.responses import Response

from ...analysis import BasisMissing, compute_regions, parse_regions_id, regions_id, stored_sets
from ...core.problems import ProblemError
from ...models import JobRegions, JobRegionsList, RegionsCreate
from ...store.artefacts import BASIS_FILE, REGION_ARTEFACTS, regions_dir
from ..deps import Services, ServicesDep, owner_of
from ..errors import problem_responses
from ..views import JSONBytes, job_url
from .exports import _file, succeeded_job

router = APIRouter(prefix="/v1/jobs", tags=["regions"])


def json_bytes(value) -> bytes:
    return json.dumps(value, separators=(",", ":")).encode()


def _links(request: Request, job_id: str, rid: str) -> dict:
    url = f"{job_url(request, job_id)}/regions/{rid}"
    return {"url": url, "regions_csv_url": f"{url}/regions.csv"}


def _not_found(job_id: str, rid: str | None, value: str) -> ProblemError:
    if rid is None:
        return ProblemError("not-found", f"job {job_id} has no regions {value!r}: they are "
                            f"named by their alpha, in (0, 1)", job_id=job_id)
    return ProblemError("not-found", f"job {job_id} has no regions at alpha {rid}: POST "
                        f'{{"alpha": {rid}}} to /v1/jobs/{job_id}/regions first',
                        job_id=job_id, alpha=float(rid))


def _set_file(request: Request, services: Services, job_id: str, rid: str, status: int = 200,
              headers: dict | None = None) -> Response:
    path = regions_dir(services.settings.jobs_dir, job_id, rid) / "regions.json"
    response = _file(request, path, _not_found(job_id, rid, rid), "application/json", None)
    if status != 200:
        response.status_code = status
    response.headers.update(headers or {})
    return response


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
    succeeded_job(services, job_id, owner_of(request))
    rid = regions_id(body.alpha)
    path = regions_dir(services.settings.jobs_dir, job_id, rid) / "regions.json"
    links = _links(request, job_id, rid)
    if path.is_file():
        return _set_file(request, services, job_id, rid, headers={"Location": links["url"]})
    try:
        async with services.analysis_limiter:
            ms, cpu = await to_thread.run_sync(compute_regions, services.settings.jobs_dir, job_id,
                                          body.alpha, links)
    except BasisMissing:
        raise ProblemError(
            "artefact-missing", f"job {job_id} has no stored regions basis: it finished "
            f"before the service's workers wrote one; submit the job again",
            job_id=job_id, artefact=BASIS_FILE) from None
    return _set_file(request, services, job_id, rid, 201,
                     {"Location": links["url"],
                      "Server-Timing": f"regions;dur={ms:.3f}, regions-cpu;dur={cpu:.3f}"})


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
    items = [{"id": rid, "alpha": float(rid), "url": _links(request, job_id, rid)["url"]}
             for rid in stored_sets(services.settings.jobs_dir, job_id)]
    return JSONBytes(json_bytes({"items": items}))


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
    rid = parse_regions_id(regions_id)
    if rid is None:
        raise _not_found(job_id, None, regions_id)
    return _set_file(request, services, job_id, rid)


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
    rid = parse_regions_id(regions_id)
    if rid is None:
        raise _not_found(job_id, None, regions_id)
    path = regions_dir(services.settings.jobs_dir, job_id, rid) / "regions.csv"
    return _file(request, path, _not_found(job_id, rid, regions_id), REGION_ARTEFACTS["regions.csv"].media_type,
                 f"{job_id}-regions-{rid}.csv")
