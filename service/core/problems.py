"""RFC 9457 problem types: the registry, the service's own exception, and core-error mapping.

Every error body the service writes, in an HTTP response or in a failed job's ``error``, is a
problem object built here, so each kind of failure has exactly one ``type``. Types are
relative URIs (``/problems/<code>``) that the service itself serves as documentation.

This module imports neither starlette nor fixture_core at import time: the worker processes
use :func:`problem_from_fixture_error` too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "PROBLEM_TYPES",
    "ProblemError",
    "ProblemType",
    "problem_body",
    "problem_from_fixture_error",
    "problem_uri",
    "field_error",
    "validation_problem",
]

PROBLEM_BASE = "/problems/"
_STANDARD_MEMBERS = frozenset({"type", "title", "status", "detail", "instance"})


@dataclass(frozen=True)
class ProblemType:
    """One documented kind of problem.

    ``status`` is ``None`` for kinds that only ever appear inside a failed job's ``error``,
    where no HTTP response carries them.
    """

    code: str
    status: int | None
    title: str
    description: str


PROBLEM_TYPES: dict[str, ProblemType] = {
    p.code: p
    for p in [
        ProblemType("bad-request", 400, "Bad request",
                    "The request could not be read (for example malformed multipart data)."),
        ProblemType("bad-range", 400, "Bad Range header",
                    "The Range header could not be read: use 'bytes=start-end' (RFC 9110)."),
        ProblemType("unauthorized", 401, "Unauthorized",
                    "This service needs an API key: 'Authorization: Bearer <key>' or "
                    "'X-API-Key: <key>'."),
        ProblemType("invalid-token", 401, "Invalid view token",
                    "The view link's token was altered, or signed with a secret the service "
                    "no longer accepts (links are revoked by rotating the view secret)."),
        ProblemType("token-expired", 401, "View token expired",
                    "The view link is past its expiry (the view_link_ttl_s setting): get a "
                    "new view_url from GET /v1/jobs/{id} with an API key."),
        ProblemType("token-wrong-job", 403, "View token of another job",
                    "A view token opens only the job it was issued for."),
        ProblemType("not-found", 404, "Not found", "No resource at this URL."),
        ProblemType("mesh-not-found", 404, "Mesh not found", "No mesh has this id."),
        ProblemType("job-not-found", 404, "Job not found",
                    "No job has this id (finished jobs are deleted after the retention time)."),
        ProblemType("method-not-allowed", 405, "Method not allowed",
                    "The resource exists but does not support this HTTP method."),
        ProblemType("range-not-satisfiable", 416, "Range not satisfiable",
                    "The Range header asks for bytes beyond the end of the file; "
                    "'size' gives its length."),
        ProblemType("mesh-in-use", 409, "Mesh in use",
                    "The mesh cannot be deleted while a job on it is queued or running."),
        ProblemType("mesh-units-conflict", 409, "Units conflict",
                    "The same file was uploaded before with other declared units."),
        ProblemType("job-active", 409, "Job still active",
                    "A queued or running job cannot be deleted: cancel it first."),
        ProblemType("job-finished", 409, "Job already finished",
                    "Only queued or running jobs can be cancelled."),
        ProblemType("webhook-not-failed", 409, "Webhook delivery not failed",
                    "Only a webhook delivery that failed (given up after the service's "
                    "webhook_max_attempts sends) can be retried: a pending one is still being "
                    "tried, a delivered one was answered 2xx, and a job that has not ended or "
                    "has no callback_url has none. 'webhook_status' says which."),
        ProblemType("artefact-missing", 404, "Artefact missing",
                    "The job succeeded, but this download is not in its folder: the job "
                    "finished before the service's workers wrote every download, or its "
                    "folder was removed. Submit the job again to get it; 'artefact' names it."),
        ProblemType("result-not-available", 409, "Result not available",
                    "The job has not succeeded, so it has no result files."),
        ProblemType("payload-too-large", 413, "Payload too large",
                    "The upload exceeds the service's max_upload_bytes setting."),
        ProblemType("unsupported-media-type", 415, "Unsupported media type",
                    "Send an STL as multipart field 'file' or as a raw body with Content-Type "
                    "model/stl or application/octet-stream."),
        ProblemType("validation-error", 422, "Validation error",
                    "Some fields are invalid; 'errors' names each one with a JSON pointer."),
        ProblemType("idempotency-key-reused", 422, "Idempotency key reused",
                    "The Idempotency-Key was already used with a different request body."),
        ProblemType("invalid-mesh", 422, "Invalid mesh",
                    "The file is not a usable STL; 'reason' says which of empty, truncated, "
                    "not_stl, count_mismatch, non_finite, degenerate or too_many_triangles."),
        ProblemType("invalid-parameter", 422, "Invalid parameter",
                    "A solver parameter is out of range or inconsistent with the mesh; "
                    "'parameter' names it."),
        ProblemType("multiple-bodies", 422, "Several bodies",
                    "The file holds several bodies (connected components); 'bodies' lists "
                    "each (index, triangles, faces range, volume, area, bounding box). Pass "
                    "the job parameter body=<index> to solve one, or bodies='rigid' for a "
                    "rigid assembly."),
        ProblemType("snap-too-far", 422, "Fixed point too far from the surface",
                    "A fixed contact given as a point lies too far from the part's surface."),
        ProblemType("limit-exceeded", 422, "Job over a limit",
                    "The job is predicted (before it runs) to exceed one of the service's "
                    "job limits; 'limit' names it, 'limit_value' is its value and "
                    "'predicted' the job's predicted value; 'parameter' is the one to "
                    "change."),
        ProblemType("no-form-closure", 422, "No form closure",
                    "No form-closure fixture exists with the allowed contacts; 'certificate' "
                    "is a twist that every allowed contact fails to resist."),
        ProblemType("json-too-deep", 422, "JSON nested too deeply",
                    "The JSON body nests arrays and objects deeper than the service's "
                    "max_json_depth setting."),
        ProblemType("quota-exceeded", 429, "Quota exceeded",
                    "A per-key quota is used up: 'quota' names it (queued_jobs or "
                    "stored_bytes), 'limit' and 'usage' give the numbers. Retry after "
                    "Retry-After, or free some (finish or cancel jobs, delete meshes)."),
        ProblemType("rate-limited", 429, "Too many requests",
                    "This API key sent more requests than its rate limit allows; retry after "
                    "the Retry-After delay."),
        ProblemType("insufficient-storage", 507, "Insufficient storage",
                    "The service's disk is full; nothing of this request was stored."),
        ProblemType("storage-unavailable", 503, "Storage unavailable",
                    "The service's data directory cannot be written (read-only or failing); "
                    "nothing of this request was stored. Retry later."),
        ProblemType("database-busy", 503, "Database busy",
                    "The database stayed locked by other writers for longer than the "
                    "service waits; nothing was changed. Retry after the Retry-After delay."),
        ProblemType("queue-full", 503, "Queue full",
                    "Too many jobs are waiting; retry after the Retry-After delay."),
        ProblemType("not-ready", 503, "Not ready", "A readiness check failed; see 'checks'."),
        ProblemType("internal-error", 500, "Internal server error",
                    "An unexpected error; the server log has the details."),
        ProblemType("time-limit-exceeded", None, "Time limit exceeded",
                    "The job ran longer than its time_limit_s and its worker was stopped."),
        ProblemType("worker-crashed", None, "Worker crashed",
                    "The worker process running the job died (killed, or out of memory)."),
        ProblemType("out-of-memory", None, "Out of memory",
                    "The job needed more memory than its worker may use (the "
                    "worker_memory_bytes address-space limit); the worker was freed."),
        ProblemType("attempts-exhausted", None, "Attempts exhausted",
                    "The service stopped while the job ran, more often than max_attempts."),
        ProblemType("solver-error", None, "Solver error",
                    "The solver failed unexpectedly; the server log has the details."),
    ]
}


def problem_uri(code: str) -> str:
    """The ``type`` URI of a problem code."""
    return PROBLEM_BASE + code


def problem_body(code: str, detail: str, *, status: int | None = None, **extensions) -> dict:
    """A problem object for ``code``; ``status`` overrides the registry's (generic HTTP errors)."""
    kind = PROBLEM_TYPES[code]
    body = {"type": problem_uri(code), "title": kind.title}
    status = kind.status if status is None else status
    if status is not None:
        body["status"] = status
    body["detail"] = detail
    for key, value in extensions.items():
        # Extension members never replace the standard ones (a core error detail named
        # "status" must not change the HTTP status a client reads).
        if key not in _STANDARD_MEMBERS:
            body[key] = _plain(value)
    return body


class ProblemError(Exception):
    """An expected failure of a request, rendered as the problem ``code``.

    Parameters
    ----------
    code : str
        A key of :data:`PROBLEM_TYPES`.
    detail : str
        What happened in this occurrence, for a human.
    headers : dict, optional
        Extra response headers (``Retry-After`` for 503).
    **extensions
        Extra members of the problem object.
    """

    def __init__(self, code: str, detail: str, *, headers: dict | None = None, **extensions):
        super().__init__(detail)
        if code not in PROBLEM_TYPES:
            raise ValueError(f"unknown problem code {code!r}")
        self.code = code
        self.detail = detail
        self.headers = headers or {}
        self.extensions = extensions

    @property
    def status(self) -> int:
        return PROBLEM_TYPES[self.code].status or 500

    def body(self) -> dict:
        return problem_body(self.code, self.detail, **self.extensions)


def validation_problem(errors: list[dict], detail: str | None = None) -> ProblemError:
    """A 422 naming the offending fields; each error has ``field``, ``pointer``, ``detail``."""
    if detail is None:
        names = ", ".join(e["field"] for e in errors)
        detail = f"invalid field{'s' if len(errors) > 1 else ''}: {names}"
    return ProblemError("validation-error", detail, errors=errors)


def field_error(path: tuple | list, detail: str, location: str = "body") -> dict:
    """One entry of a validation problem's ``errors`` for the field at ``path``."""
    parts = [str(p) for p in path]
    return {
        "location": location,
        "field": ".".join(parts) if parts else location,
        "pointer": "#/" + "/".join(p.replace("~", "~0").replace("/", "~1") for p in parts),
        "detail": detail,
    }


def problem_from_fixture_error(exc) -> dict:
    """The problem object of a ``fixture_core.FixtureError`` (duck-typed on ``code``)."""
    code = getattr(exc, "code", "")
    if code not in PROBLEM_TYPES or PROBLEM_TYPES[code].status != 422:
        # SolveCancelled never reaches here in practice (the service stops workers by
        # killing them); anything unknown is reported without inventing a meaning.
        code = "solver-error"
    details = dict(getattr(exc, "details", {}) or {})
    message = getattr(exc, "message", None) or str(exc)
    return problem_body(code, message, **details)


def _plain(value):
    """JSON-safe copy: numpy scalars and arrays become Python numbers and lists."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):
        return _plain(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
