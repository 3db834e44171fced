"""Operations endpoints: liveness, readiness, Prometheus metrics and problem-type pages."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse, PlainTextResponse

from ...core.problems import PROBLEM_TYPES, ProblemError, problem_body, problem_uri
from ...job_types import JobStatus
from ...models import Health, ProblemType, Readiness
from ..deps import ServicesDep
from ..errors import PROBLEM_JSON, problem_responses

router = APIRouter(tags=["operations"])

PROMETHEUS_TEXT = "text/plain; version=0.0.4; charset=utf-8"


@router.get("/healthz", operation_id="healthz", name="healthz", response_model=Health)
def healthz() -> dict:
    """The process is alive and serving HTTP."""
    return {"status": "ok"}


@router.get(
    "/readyz",
    operation_id="readyz",
    name="readyz",
    response_model=Readiness,
    responses=problem_responses("not-ready"),
)
def readyz(services: ServicesDep) -> JSONResponse:
    """Ready for work: the dispatcher is alive, and the data folder and database take writes."""
    checks: dict[str, str] = {}
    ok = True
    if services.dispatcher.alive:
        checks["pool"] = ("ok" if services.keys_configured else
                          f"ok ({services.dispatcher.busy}/{services.settings.workers} busy)")
    else:
        ok, checks["pool"] = False, "the dispatcher thread is not running"
    if services.webhooks is None or services.webhooks.alive:
        checks["webhooks"] = "ok"
    else:
        ok, checks["webhooks"] = False, "the webhook sender thread is not running"
    failure = services.unwritable(cached=False)
    if failure is None:
        checks["storage"] = "ok"
    else:
        ok, checks["storage"] = False, failure
    # The queue is reported, not judged: a full queue (one tenant's backlog, say) is not
    # this instance being unhealthy, and a load balancer must not take it out for it.
    # /readyz needs no key: with keys configured the counts (what other tenants are doing)
    # stay out of it; /metrics, behind a key, has them.
    queued = services.queue.counts()[JobStatus.queued]
    limit = services.settings.queue_limit
    shown = "" if services.keys_configured else f" ({queued}/{limit} queued)"
    checks["queue"] = f"{'ok' if queued < limit else 'full'}{shown}"
    if not ok:
        failing = ", ".join(k for k, v in checks.items() if not v.startswith("ok"))
        body = problem_body("not-ready", f"failing checks: {failing}", checks=checks)
        return JSONResponse(body, status_code=503, media_type=PROBLEM_JSON,
                            headers={"Retry-After": "5"})
    return JSONResponse({"status": "ready", "checks": checks})


@router.get(
    "/metrics",
    operation_id="metrics",
    name="metrics",
    response_class=PlainTextResponse,
    responses={200: {"content": {PROMETHEUS_TEXT: {"schema": {"type": "string"}}},
                     "description": "Prometheus text exposition format 0.0.4"}},
)
def metrics(services: ServicesDep) -> PlainTextResponse:
    """Jobs by status, queue depth, solve-seconds histogram, upload bytes, worker crashes."""
    return PlainTextResponse(services.metrics.render(), media_type=PROMETHEUS_TEXT)


@router.get(
    "/problems/{code}",
    operation_id="getProblemType",
    name="getProblemType",
    response_model=ProblemType,
    responses=problem_responses("not-found"),
)
def problem_type(code: str) -> dict:
    """Documentation of one problem ``type`` (the URIs in problem bodies point here)."""
    kind = PROBLEM_TYPES.get(code)
    if kind is None:
        raise ProblemError("not-found", f"no problem type {code!r}")
    return {"type": problem_uri(code), "title": kind.title, "status": kind.status,
            "description": kind.description}
