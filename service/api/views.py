"""Response bodies built from records, and the headers that go with them.

Job bodies are written by hand rather than through the pydantic models: a succeeded job's
``result`` is stored as JSON text and is spliced into the body unchanged, so polling a job
costs a row read, not a decode and re-encode of a result. Only results up to the
``result_inline_max_bytes`` setting are spliced; a larger one is never read by a poll: the
body says ``result: null`` with ``result_bytes`` and ``result_url``, and
``GET /v1/jobs/{id}/result`` serves the worker's ``result.json`` as a file. The pydantic
models in :mod:`service.models` still document exactly these shapes in OpenAPI.
"""

from __future__ import annotations

import base64
import json

from fastapi import Request
from fastapi.responses import Response

from ..core.problems import field_error, validation_problem
from ..job_types import JobRecord, JobStatus
from ..storage import MeshRecord
from ..summaries import iso, job_summary

__all__ = [
    "JSONBytes", "decode_cursor", "encode_cursor", "iso", "job_body", "job_headers",
    "job_response", "job_url", "mesh_body", "resource_url", "view_url",
]


def _warning(w) -> dict:
    """A stored mesh warning as an object: summaries stored before warnings had codes hold
    plain strings (the API process does not import the core to guess their codes)."""
    return w if isinstance(w, dict) else {"code": "legacy", "message": str(w)}


class JSONBytes(Response):
    """A response whose body is already JSON text."""

    media_type = "application/json"


def mesh_body(mesh: MeshRecord) -> dict:
    s = mesh.summary
    return {
        "id": mesh.id,
        "bytes": mesh.bytes,
        "format": mesh.format,
        "filename": mesh.filename,
        "units": mesh.units,
        "created_at": iso(mesh.created_at),
        "triangles": s["triangles"],
        "triangles_dropped": s["triangles_dropped"],
        "dropped_degenerate": s["dropped_degenerate"],
        "dropped_duplicate": s["dropped_duplicate"],
        "watertight": s["watertight"],
        "winding_repaired": s["winding_repaired"],
        "bounding_box": s["bounding_box"],
        "volume": s["volume"],
        "center_of_mass": s["center_of_mass"],
        "bodies": s.get("bodies", 1),
        "body_details": s.get("body_details"),
        "warnings": [_warning(w) for w in s["warnings"]],
        "file_units": s.get("units"),
        "brep_faces": s.get("brep_faces"),
        "tessellation": s.get("tessellation"),
    }


def job_body(job: JobRecord, url: str | None = None, view_url: str | None = None) -> bytes:
    """The full job body as JSON bytes, the stored result text spliced in unchanged.

    ``url`` is the job's URL; a succeeded job's ``result_url`` is ``<url>/result``.
    ``view_url`` is the job's shareable view link (:func:`view_url`).
    """
    summary = job_summary(job)
    succeeded = job.status is JobStatus.succeeded
    summary["result_bytes"] = job.result_bytes if succeeded else None
    summary["result_url"] = f"{url}/result" if succeeded and url is not None else None
    summary["view_url"] = view_url
    summary["webhook"] = job.webhook
    head = json.dumps(summary, separators=(",", ":"))
    return (head[:-1] + ',"result":' + (job.result_json or "null") + "}").encode()


def resource_url(request: Request, path: str) -> str:
    """The URL of a resource at ``path`` (``/v1/...``), for ``Location`` headers.

    Under the ``public_base_url`` setting when it is set; otherwise relative (with the
    ``root_path``), which RFC 9110 allows. Never built from the ``Host`` header: a client (or
    anyone in between) could otherwise make the service hand out links to another host.
    """
    base = getattr(request.app.state, "public_base_url", "")
    return f"{base or request.scope.get('root_path', '')}{path}"


def job_url(request: Request, job_id: str) -> str:
    """The URL of ``getJob`` for this job (spelled out: ``url_for`` walks every route)."""
    return resource_url(request, f"/v1/jobs/{job_id}")


def view_url(request: Request, job: JobRecord) -> str | None:
    """The job's view page with a fresh signed token (:mod:`service.core.viewlinks`).

    The token carries the requesting owner (the job's: every job lookup is per owner), so
    it opens the job for nobody else's key space. A request that came in with a view token
    gets that same token back: a link cannot renew itself past its expiry.
    """
    services = getattr(request.app.state, "services", None)
    signer = getattr(services, "view_signer", None)
    if signer is None:
        return None
    state = request.scope["state"]
    token = state.get("view_token") or signer.token(job.id, state.get("owner", ""))
    return resource_url(request, f"/v1/jobs/{job.id}/view?token={token}")


def job_headers(request: Request, job: JobRecord) -> dict:
    """``Location`` always; ``Retry-After`` while the job is not finished."""
    headers = {"Location": job_url(request, job.id)}
    if not job.finished:
        # Queued jobs wait for a whole job to end; running ones report progress often.
        headers["Retry-After"] = "2" if job.status is JobStatus.queued else "1"
    return headers


def job_response(request: Request, job: JobRecord, status_code: int = 200,
                 extra_headers: dict | None = None) -> JSONBytes:
    headers = job_headers(request, job)
    headers.update(extra_headers or {})
    return JSONBytes(job_body(job, headers["Location"], view_url(request, job)),
                     status_code=status_code,
                     headers=headers)


def encode_cursor(seq: int) -> str:
    """Opaque pagination cursor: clients pass it back, never build it."""
    return base64.urlsafe_b64encode(f"v1:{seq}".encode()).decode().rstrip("=")


def decode_cursor(cursor: str) -> int:
    try:
        padded = cursor + "=" * (-len(cursor) % 4)
        version, seq = base64.urlsafe_b64decode(padded.encode()).decode().split(":")
        # ASCII digits only, and within a database integer (SQLite and PostgreSQL bigint
        # are 64-bit signed): a larger number overflowed the query into a 500.
        if version != "v1" or not (seq.isascii() and seq.isdigit()) or int(seq) >= 2**63:
            raise ValueError(version)
        return int(seq)
    except (ValueError, UnicodeDecodeError):
        raise validation_problem(
            [field_error(["cursor"], "not a cursor returned by this API", location="query")]
        ) from None
