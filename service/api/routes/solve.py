"""``/v1/solve``: upload and job in one multipart call, optionally waiting for the end."""

from __future__ import annotations

import time
from typing import Annotated

import anyio
from anyio import to_thread
from fastapi import APIRouter, Query, Request
from fastapi.responses import Response

from ...models import Job, Units
from ...validation import parse_settings_json
from ..deps import ServicesDep, owner_of
from ..errors import problem_responses
from ..views import job_response
from .jobs import IdempotencyKey, submit_job
from .meshes import UPLOAD_BODY, receive_stl, store_stl

router = APIRouter(tags=["solve"])

#: Longest ``?wait=``; longer holds would outlast common proxy timeouts.
MAX_WAIT_S = 60.0
_POLL_S = 0.1

_SOLVE_BODY = {
    "required": True,
    "content": {
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "required": ["file"],
                "properties": {
                    **UPLOAD_BODY["content"]["multipart/form-data"]["schema"]["properties"],
                    "params": {
                        "type": "string",
                        "description": "JSON object of job parameters (the fields of "
                                       "POST /v1/jobs without mesh_id); default all defaults",
                        "contentMediaType": "application/json",
                    },
                },
            }
        },
    },
}


@router.post(
    "/v1/solve",
    operation_id="solve",
    name="solve",
    status_code=202,
    response_model=Job,
    openapi_extra={"requestBody": _SOLVE_BODY},
    responses={
        200: {"model": Job, "description": "The job finished within ?wait"},
        202: {"description": "The job is queued or running; Location is its URL"},
        **problem_responses("bad-request", "mesh-units-conflict", "payload-too-large",
                            "unsupported-media-type", "invalid-mesh", "validation-error",
                            "multiple-bodies",
                            "invalid-parameter", "snap-too-far", "limit-exceeded",
                            "idempotency-key-reused", "queue-full"),
    },
)
async def solve(
    request: Request,
    services: ServicesDep,
    wait: Annotated[float, Query(ge=0, le=MAX_WAIT_S,
                                 description="Hold the response up to this many seconds "
                                             "until the job ends")] = 0,
    units: Annotated[Units | None, Query(description="Units of the coordinates")] = None,
    idempotency_key: IdempotencyKey = None,
) -> Response:
    """Upload an STL (field ``file``) with job ``params`` (a JSON field) and queue the job.

    With ``?wait=S`` the answer comes when the job ends (200) or after S seconds (202).
    """
    upload, units = await receive_stl(request, services, units,
                                      frozenset({"units", "params"}))
    try:
        # Parameters are checked before the mesh is parsed and stored: a typo costs nothing.
        job_settings = parse_settings_json(upload.fields.get("params"))
    except BaseException:
        upload.discard()
        raise
    owner = owner_of(request)
    mesh, _ = await store_stl(services, upload, units, owner)
    job, created = await to_thread.run_sync(submit_job, services, mesh.id, job_settings,
                                            idempotency_key, owner)
    deadline = time.monotonic() + wait
    while not job.finished and time.monotonic() < deadline:
        await anyio.sleep(min(_POLL_S, max(0.0, deadline - time.monotonic())))
        if await request.is_disconnected():
            break  # the job stays queued; only the wait is abandoned
        job = services.queue.require(job.id, owner=owner)  # a WAL read, as a poll
    return job_response(request, job, 200 if job.finished else 202,
                        None if created else {"Idempotent-Replayed": "true"})
