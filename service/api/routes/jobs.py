"""``/v1/jobs``: submit, poll, list and cancel solver jobs, and fetch their contact meshes."""

from __future__ import annotations

import shutil
from typing import Annotated

from fastapi import APIRouter, Header, Query, Request
from fastapi.responses import FileResponse, JSONResponse, Response

from ...core.problems import ProblemError, field_error, validation_problem
from ...job_types import JobRecord, JobStatus
from ...models import Job, JobCreate, JobList, JobSettings
from ...validation import request_hash, resolve_job
from ..deps import QueueDep, Services, ServicesDep, owner_of
from ..errors import problem_responses
from ..views import decode_cursor, encode_cursor, job_response, job_summary
from .exports import download_doc, serve_artefact

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

IdempotencyKey = Annotated[
    str | None,
    Header(alias="Idempotency-Key", max_length=255,
           description="Retries with the same key and body return the same job "
                       "(1 to 255 characters)"),
]

_ACCEPTED = {"description": "Accepted; Location is the job's URL, poll it after Retry-After",
             "headers": {"Location": {"schema": {"type": "string"}},
                         "Retry-After": {"schema": {"type": "integer"}}}}


def submit_job(services: Services, mesh_id: str, job_settings: JobSettings,
               idempotency_key: str | None, owner: str) -> tuple[JobRecord, bool]:
    """Validate against the mesh and enqueue; shared by ``/v1/jobs`` and ``/v1/solve``."""
    if idempotency_key is not None and not idempotency_key.strip():
        # An empty key is almost always a client bug (an unset variable); taking it as a key
        # would make unrelated submissions replay each other.
        raise ProblemError("bad-request", "the Idempotency-Key header is empty: send 1 to 255 "
                           "characters, or leave the header out", header="Idempotency-Key")
    failure = services.unwritable(database=False)
    if failure is not None:
        # Refused whole now rather than accepted and failed half-way (or lost) later.
        raise ProblemError("storage-unavailable", f"jobs cannot be accepted now: {failure}",
                           headers={"Retry-After": "30"})
    mesh = services.store.get(mesh_id, owner=owner)
    if mesh is None:
        raise validation_problem([field_error(["mesh_id"], f"no mesh with id {mesh_id}")])
    params = resolve_job(job_settings, mesh, services.settings,
                         services.store.geometry_path(mesh_id))
    callback = job_settings.callback_url
    job, created = services.queue.submit(
        mesh_id, params, params["time_limit_s"], idempotency_key,
        request_hash(mesh_id, params, callback) if idempotency_key is not None else None,
        owner=owner, callback_url=callback,
    )
    if created:
        services.metrics.jobs_submitted.inc()
        services.dispatcher.wake()
    return job, created


@router.post(
    "",
    operation_id="createJob",
    name="createJob",
    status_code=202,
    response_model=Job,
    responses={202: _ACCEPTED,
               **problem_responses("validation-error", "invalid-parameter", "snap-too-far",
                                   "limit-exceeded", "multiple-bodies",
                                   "idempotency-key-reused", "queue-full")},
)
def create_job(body: JobCreate, request: Request, services: ServicesDep,
               idempotency_key: IdempotencyKey = None) -> JSONResponse:
    """Queue a solver job on an uploaded mesh; every field is checked before acceptance.

    That includes the job's predicted size: a job whose contact mesh, result or worker
    memory is predicted past the service's limits is refused with ``422 limit-exceeded``,
    naming the limit (``limit``, ``limit_value``) and the prediction (``predicted``); a
    fixed point too far from the surface is ``422 snap-too-far``.

    A retry with the same ``Idempotency-Key`` and body returns the first job (with
    ``Idempotent-Replayed: true``); the same key with another body is a 422.
    """
    job, created = submit_job(services, body.mesh_id, body, idempotency_key, owner_of(request))
    return job_response(request, job, 202,
                        None if created else {"Idempotent-Replayed": "true"})


@router.get(
    "",
    operation_id="listJobs",
    name="listJobs",
    response_model=JobList,
    responses=problem_responses("validation-error"),
)
def list_jobs(
    request: Request,
    queue: QueueDep,
    status: Annotated[list[JobStatus] | None, Query(description="Repeat for several")] = None,
    mesh_id: Annotated[str | None, Query()] = None,
    limit: Annotated[int, Query(ge=1, le=200)] = 50,
    cursor: Annotated[str | None, Query(description="next_cursor of the previous page")] = None,
) -> JSONResponse:
    """Jobs, newest first, without their results; follow ``next_cursor`` (or ``Link``)."""
    before = decode_cursor(cursor) if cursor else None
    jobs = queue.list_jobs(status, mesh_id, limit + 1, before, owner=owner_of(request))
    page, more = jobs[:limit], len(jobs) > limit
    next_cursor = encode_cursor(page[-1].seq) if more else None
    headers = {}
    if next_cursor is not None:
        url = request.url.include_query_params(cursor=next_cursor)
        headers["Link"] = f'<{url}>; rel="next"'
    return JSONResponse({"items": [job_summary(j) for j in page], "next_cursor": next_cursor},
                        headers=headers)


@router.get(
    "/{job_id}",
    operation_id="getJob",
    name="getJob",
    response_model=Job,
    responses={200: {"headers": {"Retry-After": {"schema": {"type": "integer"},
                                                 "description": "While not finished"}}},
               **problem_responses("job-not-found")},
)
async def get_job(job_id: str, request: Request):
    """Status, progress, timestamps, and ``result`` (succeeded) or ``error`` (failed).

    A result larger than the ``result_inline_max_bytes`` setting (1 MiB by default) is not
    embedded (``result: null``): fetch ``result_url``. ``result_bytes`` gives its size.
    """
    # The polling hot path runs on the event loop, not in the thread pool: a WAL read never
    # waits for a writer and a primary-key lookup takes microseconds, while the thread hop
    # was about half the cost of a request under 50 concurrent pollers (bench_service.py).
    # The queue is taken from the app state rather than through QueueDep, because resolving
    # a dependency was a fifth of the remaining cost of a poll.
    return job_response(request, request.app.state.services.queue.require(
        job_id, owner=owner_of(request)))


@router.delete(
    "/{job_id}",
    operation_id="deleteJob",
    name="deleteJob",
    status_code=204,
    response_class=Response,
    responses=problem_responses("job-not-found", "job-active"),
)
def delete_job(job_id: str, request: Request, services: ServicesDep) -> Response:
    """Delete a finished job with its result and files (its mesh stays); 409 while active.

    Works on a full disk: the service gives up its reserve file for it.
    """
    services.reserve.freeing(services.queue.delete, job_id, owner=owner_of(request))
    shutil.rmtree(services.settings.jobs_dir / job_id, ignore_errors=True)
    return Response(status_code=204)


@router.post(
    "/{job_id}:cancel",
    operation_id="cancelJob",
    name="cancelJob",
    response_model=Job,
    responses=problem_responses("job-not-found", "job-finished"),
)
def cancel_job(job_id: str, request: Request, services: ServicesDep):
    """Cancel a queued job, or stop a running one (its worker process is killed).

    Works on a full disk: the service gives up its reserve file for it.
    """
    job, was_running = services.reserve.freeing(services.queue.cancel, job_id,
                                                owner=owner_of(request))
    if was_running:
        services.dispatcher.cancel(job_id)
    return job_response(request, job)


@router.post(
    "/{job_id}/webhook:retry",
    operation_id="retryJobWebhook",
    name="retryJobWebhook",
    status_code=202,
    response_model=Job,
    responses={202: {"description": "The delivery is pending again; poll the job's webhook"},
               **problem_responses("job-not-found", "webhook-not-failed")},
)
def retry_webhook(job_id: str, request: Request, services: ServicesDep):
    """Send a failed webhook delivery again (after the receiver's outage outlasted it).

    The delivery keeps its ``webhook-id`` and body and gets a new round of
    ``webhook_max_attempts`` sends, starting now; ``409 webhook-not-failed`` unless the job's
    ``webhook.status`` is ``failed``.
    """
    job = services.queue.retry_webhook(job_id, owner=owner_of(request))
    return job_response(request, job, 202)


@router.get(
    "/{job_id}/contact-mesh.stl",
    operation_id="downloadContactMeshStl",
    name="downloadContactMeshStl",
    response_class=FileResponse,
    responses=download_doc("contact-mesh.stl"),
)
def contact_mesh_stl(job_id: str, request: Request, services: ServicesDep) -> Response:
    """The refined contact mesh as binary STL, for colouring regions by candidate."""
    return serve_artefact(request, services, job_id, "contact-mesh.stl")


@router.get(
    "/{job_id}/contact-mesh.ply",
    operation_id="downloadContactMeshPly",
    name="downloadContactMeshPly",
    response_class=FileResponse,
    responses=download_doc("contact-mesh.ply"),
)
def contact_mesh_ply(job_id: str, request: Request, services: ServicesDep) -> Response:
    """The refined contact mesh as binary PLY (same triangles and order as the STL)."""
    return serve_artefact(request, services, job_id, "contact-mesh.ply")
