"""``GET /v1/jobs/{id}/events``: a job's progress and end as server-sent events.

The stream watches the job's row (the dispatcher writes each worker's progress there) with a
short sleep loop, so it costs one primary-key read per tick and needs no in-process broker:
it sees exactly what ``GET /v1/jobs/{id}`` would. The sleep also ends on the job's end event
(:mod:`service.job_events`), so ``end`` follows the job's end at once.
"""

from __future__ import annotations

import asyncio
import json
import time

from fastapi import APIRouter, Request
from fastapi.responses import StreamingResponse

from ..deps import QueueDep, owner_of
from ..errors import problem_responses
from ..views import iso, job_summary

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

#: Seconds between two reads of the job row.
POLL_S = 0.25
#: Seconds of silence after which a keep-alive comment is sent (proxies close idle streams).
KEEPALIVE_S = 15.0
#: Reconnection delay suggested to EventSource clients, in milliseconds.
RETRY_MS = 2000

EVENTS_DOC = """\
Server-sent events (`text/event-stream`) for one job, until it ends:

- `status`: `{"id", "status"}` at the start and whenever the status changes (`queued`,
  `running`, ...).
- `progress`: `{"phase", "iteration", "best_quality", "updated_at", "worker_pid"}` at the
  start when the job has progress and whenever it changes (phases: load, contact_set,
  feasibility, search, optimize, regions, upper_bound, artefacts).
- `end`: `{"id", "status", "error", "finished_at"}` once the job is `succeeded`, `failed`
  or `cancelled` (or `status: null` if it was deleted); the server then closes the stream.
  A client should not reconnect after `end`.

Lines starting with `:` are keep-alive comments (every 15 s of silence). A stream opened on
a finished job sends the last `status`, `progress` and `end` at once.
"""


def _event(name: str, data: dict, seq: int) -> str:
    return f"id: {seq}\nevent: {name}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n"


@router.get(
    "/{job_id}/events",
    operation_id="streamJobEvents",
    name="streamJobEvents",
    summary="Live progress of a job (instead of polling); ends with an end event",
    description=EVENTS_DOC,
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {"schema": {"type": "string"}}},
                     "description": "Event stream: status, progress and end events"},
               **problem_responses("job-not-found")},
)
async def job_events(job_id: str, request: Request, queue: QueueDep) -> StreamingResponse:
    """Live progress of a job (instead of polling); ends with an ``end`` event."""
    owner = owner_of(request)
    first = queue.require(job_id, owner=owner)  # 404 before the stream starts

    async def stream():
        with queue.ends.watch(job_id) as ended:
            async for chunk in _events(ended):
                yield chunk

    async def _events(ended):
        seq = 0
        last_status = last_progress = None
        last_sent = time.monotonic()
        yield f"retry: {RETRY_MS}\n\n"
        job = first
        while True:
            if job is None:
                seq += 1
                yield _event("end", {"id": job_id, "status": None, "error": None,
                                     "finished_at": None}, seq)
                return
            out = []
            if job.status is not last_status:
                last_status = job.status
                out.append(("status", {"id": job.id, "status": job.status.value}))
            progress = job_summary(job)["progress"]
            key = None if progress is None else (
                progress["phase"], progress["iteration"], progress["best_quality"])
            if key is not None and key != last_progress:
                last_progress = key
                out.append(("progress", progress))
            if job.finished:
                out.append(("end", {"id": job.id, "status": job.status.value,
                                    "error": job.error, "finished_at": iso(job.finished_at)}))
            for name, data in out:
                seq += 1
                yield _event(name, data, seq)
            if job.finished:
                return
            now = time.monotonic()
            if out:
                last_sent = now
            elif now - last_sent >= KEEPALIVE_S:
                last_sent = now
                yield ": keep-alive\n\n"
            if await request.is_disconnected():
                return
            try:
                await asyncio.wait_for(ended.wait(), timeout=POLL_S)
            except TimeoutError:
                pass
            ended.clear()
            job = queue.get(job_id, owner=owner)

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
