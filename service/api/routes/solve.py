"""``/v1/solve``: upload and job in one multipart call, optionally waiting for the end."""

from __future__ import annotations

import asyncio
import time
from typing import Annotated

from anyio import to_thread
from fastapi import APIRouter, Query, Request
from fastapi.responses import Response

from ...job_events import FALLBACK_S
from ...job_types import JobRecord
from ...models import Job, Units
from ...validation import parse_settings_json
from ..deps import ServicesDep, owner_of
from ..errors import problem_responses
from ..views import job_response
from .jobs import IdempotencyKey, submit_job
from .meshes import TOLERANCE_DOC, UPLOAD_BODY, receive_stl, store_stl

router = APIRouter(tags=["solve"])

#: Longest ``?wait=``; longer holds would outlast common proxy timeouts.
MAX_WAIT_S = 60.0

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
    tolerance: Annotated[float | None, Query(gt=0, allow_inf_nan=False,
                                             description=TOLERANCE_DOC)] = None,
    idempotency_key: IdempotencyKey = None,
) -> Response:
    """Upload a part (field ``file``: STL, STEP, OBJ, PLY, 3MF or GLB, as for
    ``POST /v1/meshes``) with job ``params`` (a JSON field) and queue the job.

    With ``?wait=S`` the answer comes when the job ends (200) or after S seconds (202).
    """
    upload, units = await receive_stl(request, services, units,
                                      frozenset({"units", "params"}), tolerance)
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
    if wait > 0 and not job.finished:
        job = await wait_for_end(request, services.queue, job, owner, wait)
    return job_response(request, job, 200 if job.finished else 202,
                        None if created else {"Idempotent-Replayed": "true"})


async def wait_for_end(request: Request, queue, job: JobRecord, owner: str,
                       wait: float) -> JobRecord:
    """``job`` as it is when it ends, or after ``wait`` seconds, or when the client leaves.

    Sleeps on the job's end event (:mod:`service.job_events`: the executor's outcome write
    sets it from its thread), waking every :data:`~service.job_events.FALLBACK_S` seconds
    to see whether the client is still there and whether another replica ended the job.
    """
    deadline = time.monotonic() + wait
    with queue.ends.watch(job.id) as ended:
        job = queue.require(job.id, owner=owner)  # after registering: no end is missed
        while not job.finished:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            try:
                await asyncio.wait_for(ended.wait(), timeout=min(left, FALLBACK_S))
            except TimeoutError:
                if await request.is_disconnected():
                    break  # the job stays queued; only the wait is abandoned
            ended.clear()
            job = queue.require(job.id, owner=owner)  # a WAL read
    return job
