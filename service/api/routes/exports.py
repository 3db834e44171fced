"""A succeeded job's downloads: ``result``, ``result.glb``, ``result.ply``, ``regions.csv``, ...

Every one is a file the worker wrote into the job's folder when the attempt ended
(:mod:`service.store.artefacts`, built by :mod:`service.executors.attempt`); the handlers
here only check the job and hand the file to :class:`FileResponse`, which streams it with
``Content-Length``, ``ETag``, ``Last-Modified`` and ``Range`` support. Nothing here parses a
mesh, builds an export or parses a result, so a download costs the API process a file read
whatever the job's size, and a client that hangs up costs nothing more. The files do not
depend on the uploaded mesh: deleting it leaves them in place.

Jobs that finished before workers wrote these files have only their contact meshes and the
result in the job store: ``/result`` then serves the stored text, and the other downloads
answer ``404 artefact-missing`` (submit the job again to get them).
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, Response

from ...core.problems import ProblemError
from ...job_types import JobRecord, JobStatus
from ...store.artefacts import ARTEFACTS, artefact_path
from ..deps import Services, ServicesDep, owner_of
from ..errors import problem_responses
from ..files import HeldFileResponse, binary_media_type

router = APIRouter(prefix="/v1/jobs", tags=["exports"])


def succeeded_job(services: Services, job_id: str, owner: str) -> JobRecord:
    """The job; 404 unknown job, 409 not succeeded."""
    job = services.queue.require(job_id, owner=owner)
    if job.status is not JobStatus.succeeded:
        raise ProblemError("result-not-available",
                           f"job {job_id} is {job.status.value}, not succeeded",
                           job_id=job_id, job_status=job.status.value)
    return job


def _missing(job_id: str, name: str) -> ProblemError:
    return ProblemError("artefact-missing",
                        f"job {job_id} has no {name}: it finished before the service's "
                        f"workers wrote every download, or its folder was removed; submit "
                        f"the job again to get it", job_id=job_id, artefact=name)


def _file(request: Request, path: Path, missing: ProblemError, media_type: str,
          filename: str | None) -> Response:
    """``path`` held open as a file response, or ``304`` when ``If-None-Match`` names its ETag.

    Held open (:class:`HeldFileResponse`) from here on: retention removing the job's folder
    during a download neither cuts it nor makes it a 500.
    """
    response = HeldFileResponse(path, missing, media_type=media_type, filename=filename)
    etag = response.headers["etag"]
    if_none_match = request.headers.get("if-none-match")
    if if_none_match and (if_none_match.strip() == "*"
                          or etag in (t.strip().removeprefix("W/")
                                      for t in if_none_match.split(","))):
        response.close()
        return Response(status_code=304, headers={
            "ETag": etag, "Last-Modified": response.headers["last-modified"]})
    return response


def serve_artefact(request: Request, services: Services, job_id: str, name: str) -> Response:
    """The artefact ``name`` of a succeeded job as a file response (404 when missing)."""
    succeeded_job(services, job_id, owner_of(request))
    path = artefact_path(services.settings.jobs_dir, job_id, name)
    media_type = ARTEFACTS[name].media_type
    if not media_type.startswith(("text/", "application/json")):
        # Offered as application/octet-stream too (the spec says so for code generators).
        media_type = binary_media_type(request.headers.get("accept"), media_type)
    return _file(request, path, _missing(job_id, name), media_type, f"{job_id}-{name}")


def download_doc(name: str) -> dict:
    """The OpenAPI ``responses`` of a download of artefact ``name``."""
    artefact = ARTEFACTS[name]
    media_type = artefact.media_type.split(";")[0]
    # Text (CSV) is a string, so that generated clients return text; the rest is bytes.
    schema = ({"type": "string"} if media_type.startswith("text/") else
              {"type": "string", "format": "binary"})
    binary = {media_type: {"schema": schema}}
    return {200: {"content": binary, "description": artefact.description},
            206: {"content": binary,
                  "description": "The requested byte range (Range: bytes=...)"},
            304: {"description": "Not modified (If-None-Match names the current ETag)"},
            **problem_responses("job-not-found", "result-not-available", "artefact-missing",
                                "bad-range", "range-not-satisfiable")}


@router.get(
    "/{job_id}/result",
    operation_id="getJobResult",
    name="getJobResult",
    response_class=FileResponse,
    responses={**download_doc("result.json"),
               200: {"content": {"application/json": {
                   "schema": {"$ref": "#/components/schemas/FixtureResult"}}},
                   "description": ARTEFACTS["result.json"].description}},
)
def job_result(job_id: str, request: Request, services: ServicesDep) -> Response:
    """The result of a succeeded job as a file, whatever its size (``result_url`` of a job).

    ``GET /v1/jobs/{id}`` embeds only results up to ``result_inline_max_bytes``; this one
    always answers, with ``ETag`` and ``Range`` support.
    """
    job = succeeded_job(services, job_id, owner_of(request))
    path = artefact_path(services.settings.jobs_dir, job_id, "result.json")
    try:
        return _file(request, path, _missing(job_id, "result.json"), "application/json", None)
    except ProblemError:
        pass
    # A job finished before the worker wrote result.json: its result is in the job store.
    text = services.queue.stored_result(job.id, owner=owner_of(request))
    if text is None:
        raise _missing(job_id, "result.json")
    return Response(text, media_type="application/json")


@router.get(
    "/{job_id}/result.glb",
    operation_id="downloadResultGlb",
    name="downloadResultGlb",
    response_class=FileResponse,
    responses=download_doc("result.glb"),
)
def result_glb(job_id: str, request: Request, services: ServicesDep) -> Response:
    """The fixture as glTF 2.0 (GLB) for CAD and PLM viewers: regions coloured, contacts marked."""
    return serve_artefact(request, services, job_id, "result.glb")


@router.get(
    "/{job_id}/result.ply",
    operation_id="downloadResultPly",
    name="downloadResultPly",
    response_class=FileResponse,
    responses=download_doc("result.ply"),
)
def result_ply(job_id: str, request: Request, services: ServicesDep) -> Response:
    """The contact mesh coloured by region (each contact's colour; grey outside the regions)."""
    return serve_artefact(request, services, job_id, "result.ply")


@router.get(
    "/{job_id}/regions.csv",
    operation_id="downloadRegionsCsv",
    name="downloadRegionsCsv",
    response_class=FileResponse,
    responses=download_doc("regions.csv"),
)
def regions_csv(job_id: str, request: Request, services: ServicesDep) -> Response:
    """Every candidate of every independent contact region, one CSV row each."""
    return serve_artefact(request, services, job_id, "regions.csv")


@router.get(
    "/{job_id}/source-faces.csv",
    operation_id="downloadSourceFacesCsv",
    name="downloadSourceFacesCsv",
    response_class=FileResponse,
    responses=download_doc("source-faces.csv"),
)
def source_faces_csv(job_id: str, request: Request, services: ServicesDep) -> Response:
    """The uploaded file's face of every candidate (contact-mesh triangle), in order."""
    return serve_artefact(request, services, job_id, "source-faces.csv")
