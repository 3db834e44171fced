"""The one exception handler: every error becomes an RFC 9457 problem response.

:func:`problem_response` is registered for the service's :class:`ProblemError`, the core's
``FixtureError`` tree, request validation errors, Starlette's HTTP errors (404 for unknown
paths, 405 with ``Allow``) and, last, any other exception (500 with a generic detail; the
traceback goes to the log only).
"""

from __future__ import annotations

import logging
from http import HTTPStatus

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

import fixture_core as fc

from ..core.disk import is_disk_full, is_unwritable
from ..core.problems import (
    PROBLEM_TYPES,
    ProblemError,
    field_error,
    problem_body,
    problem_from_fixture_error,
)
from ..core.security import current_request_id
from ..models import Problem, error_location

__all__ = [
    "PROBLEM_JSON", "install_problem_handler", "problem_openapi", "problem_response",
    "problem_responses",
]

log = logging.getLogger("service.errors")

PROBLEM_JSON = "application/problem+json"

#: Starlette HTTP errors that have a problem type of their own.
_HTTP_CODES = {400: "bad-request", 401: "unauthorized", 404: "not-found",
               405: "method-not-allowed", 413: "payload-too-large", 415: "unsupported-media-type",
               429: "rate-limited"}


def storage_problem(exc: BaseException) -> ProblemError | None:
    """The problem of a failed disk or database write, or ``None`` for other errors.

    A full disk is ``507``; a read-only or failing data directory and a database that stays
    locked are ``503`` with ``Retry-After``.
    """
    import errno
    import sqlite3

    if isinstance(exc, sqlite3.OperationalError):
        text = str(exc).lower()
        if "locked" in text or "busy" in text:
            return ProblemError("database-busy", "the database is locked by other writers",
                                headers={"Retry-After": "2"})
        if "full" in text:
            return ProblemError("insufficient-storage", "the database's disk is full")
        if "readonly" in text or "read-only" in text or "disk i/o" in text or "unable to open" in text:
            return ProblemError("storage-unavailable", f"the database cannot be written: {exc}",
                                headers={"Retry-After": "30"})
        return None
    if type(exc).__module__.startswith("psycopg"):
        # PostgreSQL (database_url): a lock wait past lock_timeout, or the server unreachable.
        name = type(exc).__name__
        if name in ("LockNotAvailable", "QueryCanceled", "DeadlockDetected",
                    "SerializationFailure"):
            return ProblemError("database-busy", "the database is locked by other writers",
                                headers={"Retry-After": "2"})
        if name in ("OperationalError", "InterfaceError", "AdminShutdown"):
            return ProblemError("storage-unavailable", f"the database cannot be reached: {name}",
                                headers={"Retry-After": "30"})
        return None
    if isinstance(exc, OSError) and not isinstance(exc, ConnectionError):
        # One classification of refused writes for the API and the executors (core.disk).
        if is_disk_full(exc):
            return ProblemError("insufficient-storage", "the data directory's disk is full")
        if is_unwritable(exc):
            return ProblemError("storage-unavailable",
                                f"the data directory cannot be written ({errno.errorcode.get(exc.errno, exc.errno)})",
                                headers={"Retry-After": "30"})
    return None


def _validation_errors(exc: RequestValidationError) -> list[dict]:
    errors = []
    for err in exc.errors():
        loc = error_location(err.get("loc", ()))
        location = str(loc.pop(0)) if loc else "body"
        errors.append(field_error(loc, err.get("msg", "invalid"), location=location))
    return errors


def _problem_of(exc: Exception) -> tuple[dict, int, dict]:
    """``(body, status, headers)`` for any exception."""
    if isinstance(exc, ProblemError):
        return exc.body(), exc.status, exc.headers
    if isinstance(exc, fc.FixtureError):
        body = problem_from_fixture_error(exc)
        return body, body.get("status", 500), {}
    if isinstance(exc, RequestValidationError):
        errors = _validation_errors(exc)
        names = ", ".join(e["field"] for e in errors)
        body = problem_body("validation-error", f"invalid field{'s' if len(errors) > 1 else ''}:"
                                                f" {names}", errors=errors)
        return body, 422, {}
    if isinstance(exc, ClientDisconnect):
        # Nobody reads this answer; a 400 keeps it out of the error log.
        return problem_body("bad-request", "the client disconnected before the request body "
                                           "ended"), 400, {}
    storage = storage_problem(exc)
    if storage is not None:
        return storage.body(), storage.status, storage.headers
    if isinstance(exc, StarletteHTTPException):
        status = exc.status_code
        code = _HTTP_CODES.get(status)
        detail = exc.detail if isinstance(exc.detail, str) else HTTPStatus(status).phrase
        if code is not None:
            body = problem_body(code, detail)
        else:
            # RFC 9457 section 4.2.1: no more specific type than the status code itself.
            body = {"type": "about:blank", "title": HTTPStatus(status).phrase,
                    "status": status, "detail": detail}
        return body, status, dict(exc.headers or {})
    log.error("unhandled %s", type(exc).__name__, exc_info=exc)
    return problem_body("internal-error", "an unexpected error occurred; the server log "
                                          "has the details"), 500, {}


async def problem_response(request: Request, exc: Exception) -> JSONResponse:
    """Render ``exc`` as ``application/problem+json``."""
    body, status, headers = _problem_of(exc)
    body.setdefault("instance", request.url.path)
    request_id = current_request_id()
    if request_id is not None:
        body["request_id"] = request_id
    return JSONResponse(body, status_code=status, headers=headers, media_type=PROBLEM_JSON)


def install_problem_handler(app: FastAPI) -> None:
    """Register :func:`problem_response` for every exception the service can meet."""
    for cls in (ProblemError, fc.FixtureError, RequestValidationError, StarletteHTTPException,
                Exception):
        app.add_exception_handler(cls, problem_response)


_PROBLEM_REF = "#/components/schemas/Problem"


def problem_responses(*codes: str) -> dict:
    """OpenAPI ``responses`` entries for routes that may answer with these problems.

    The descriptions list the problem titles; :func:`problem_openapi` moves the schema to
    ``application/problem+json``.
    """
    out: dict = {}
    for code in codes:
        kind = PROBLEM_TYPES[code]
        entry = out.setdefault(kind.status, {"model": Problem, "description": ""})
        entry["description"] = "; ".join(filter(None, [entry["description"], kind.title]))
    return out


def _may_fail_validation(operation: dict) -> bool:
    """Whether a request to ``operation`` (without a body) can fail FastAPI's validation."""
    for param in operation.get("parameters", []):
        schema = param.get("schema", {})
        if param.get("in") != "path" or schema.get("type") != "string" or len(schema) > 2:
            return True
    return False


#: Binary media types of downloads: each is offered as application/octet-stream too, the
#: one binary type that code generators know to return as bytes (the routes answer with it
#: when the client's Accept asks for it: service.api.files.binary_media_type).
OCTET_STREAM = "application/octet-stream"


def _offer_octet_stream(responses: dict) -> None:
    for status, response in responses.items():
        if not status.startswith("2"):
            continue
        content = response.get("content", {})
        if any(body.get("schema", {}).get("format") == "binary"
               and not media.startswith(("text/", "application/json"))
               for media, body in content.items()):
            content.setdefault(OCTET_STREAM, {"schema": {"type": "string", "format": "binary"}})


def problem_openapi(spec: dict) -> dict:
    """Make the OpenAPI document say what the handler does.

    FastAPI documents error models as ``application/json`` and adds its own 422 schema to
    every route with parameters; here every error response becomes a ``Problem`` served as
    ``application/problem+json``, and the unused FastAPI schemas are dropped.
    """
    for path_item in spec.get("paths", {}).values():
        for operation in path_item.values():
            for status, response in operation.get("responses", {}).items():
                if not status.isdigit() or int(status) < 400:
                    continue
                if status == "422" and response.get("description") == "Validation Error":
                    response["description"] = "Validation error"
                response["content"] = {PROBLEM_JSON: {"schema": {"$ref": _PROBLEM_REF}}}
    # What RequestContextMiddleware may answer on any /v1 route (and /metrics, which may
    # need a key too). Only POSTs that take a body can meet the body limits.
    for path, path_item in spec.get("paths", {}).items():
        keyed = path.startswith("/v1/") or path == "/metrics"
        for method, operation in path_item.items():
            responses = operation.setdefault("responses", {})
            if "requestBody" not in operation and not _may_fail_validation(operation):
                # FastAPI adds a 422 to every route with parameters; plain string path
                # parameters cannot fail.
                responses.pop("422", None)
            if not keyed:
                # Never behind a key: an empty requirement overrides the document's.
                operation["security"] = []
                continue
            added = {"401": "Unauthorized (keys are configured and none or a wrong one was "
                            "sent)"}
            if path != "/metrics":
                added["429"] = "Too many requests (the key's rate limit); see Retry-After"
                added["503"] = "Storage unavailable or database busy; see Retry-After"
            if method == "post":
                added["507"] = "Insufficient storage"
            if "requestBody" in operation:
                added["400"] = "Bad request (the body could not be read)"
                added["413"] = "Payload too large"
                added["422"] = "Validation error"
            for status, description in added.items():
                entry = responses.setdefault(status, {"description": description})
                entry["content"] = {PROBLEM_JSON: {"schema": {"$ref": _PROBLEM_REF}}}
            _offer_octet_stream(responses)
    # Keys are optional (a service without api_keys takes anonymous requests): the empty
    # requirement comes first, and only at the top level, so that generated clients accept
    # a plain, unauthenticated client as well as one with a token.
    spec["security"] = [{}, {"bearerAuth": []}, {"apiKeyHeader": []}]
    components = spec.setdefault("components", {})
    components["securitySchemes"] = {
        "bearerAuth": {"type": "http", "scheme": "bearer",
                       "description": "An API key from the service's api_keys settings"},
        "apiKeyHeader": {"type": "apiKey", "in": "header", "name": "X-API-Key"},
    }
    schemas = components.get("schemas", {})
    for name in ("HTTPValidationError", "ValidationError"):
        schemas.pop(name, None)
    return spec
