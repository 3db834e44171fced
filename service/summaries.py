"""A job as JSON without its result: the list entry, the base of every job body, and the
``data`` of a webhook event.

Kept out of :mod:`service.api.views` (which needs FastAPI) because the job store builds a
webhook's payload in the transaction that ends the job (:mod:`service.jobs`), and the payload
must be the same JSON as ``GET /v1/jobs/{id}`` shows.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .job_types import JobRecord

__all__ = ["iso", "job_summary", "webhook_event", "webhook_view"]


def iso(ts: float | None) -> str | None:
    """RFC 3339 UTC timestamp with milliseconds."""
    if ts is None:
        return None
    return datetime.fromtimestamp(ts, UTC).isoformat(timespec="milliseconds").replace(
        "+00:00", "Z")


def _progress(progress: dict | None) -> dict | None:
    if progress is None:
        return None
    return {
        "phase": progress.get("phase"),
        "iteration": progress.get("iteration"),
        "best_quality": progress.get("best_quality"),
        "updated_at": iso(progress.get("updated_at")),
        "worker_pid": progress.get("worker_pid"),
    }


def job_summary(job: JobRecord) -> dict:
    """The job body without ``result`` (list entries)."""
    return {
        "id": job.id,
        "mesh_id": job.mesh_id,
        "params": job.params,
        "status": job.status.value,
        "progress": _progress(job.progress),
        "created_at": iso(job.created_at),
        "started_at": iso(job.started_at),
        "finished_at": iso(job.finished_at),
        "attempts": job.attempts,
        "error": job.error,
        "callback_url": job.callback_url,
    }


def webhook_event(job: JobRecord, base_url: str = "") -> dict:
    """The body of a job's webhook: Standard Webhooks' ``type`` (``job.<status>``),
    ``timestamp`` and ``data``, the job as ``GET /v1/jobs/{id}`` shows it without
    ``result``, ``webhook`` and ``view_url`` (a link signed per request). ``base_url`` prefixes ``result_url`` (relative when empty).
    """
    succeeded = job.status.value == "succeeded"
    data = job_summary(job)
    data["result_bytes"] = job.result_bytes if succeeded else None
    data["result_url"] = f"{base_url}/v1/jobs/{job.id}/result" if succeeded else None
    return {"type": f"job.{job.status.value}", "timestamp": iso(job.finished_at), "data": data}


def webhook_view(url: str, delivery: dict | None) -> dict:
    """The ``webhook`` member of a job with a ``callback_url``.

    ``delivery`` is its ``webhook_deliveries`` row as a dict, ``None`` while the job has not
    ended (status ``waiting``: nothing to send yet).
    """
    if delivery is None:
        return {"url": url, "status": "waiting", "id": None, "event": None, "attempts": 0,
                "last_status_code": None, "last_error": None, "next_attempt_at": None,
                "delivered_at": None}
    pending = delivery["status"] == "pending"
    return {
        "url": delivery["url"],
        "status": delivery["status"],
        "id": delivery["id"],
        "event": delivery["event"],
        "attempts": delivery["attempts"],
        "last_status_code": delivery["last_status_code"],
        "last_error": delivery["last_error"],
        "next_attempt_at": iso(delivery["next_attempt_at"]) if pending else None,
        "delivered_at": iso(delivery["delivered_at"]),
    }
