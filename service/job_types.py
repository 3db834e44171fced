"""Job states and records (modelled on arq's ``jobs.py``: a status enum and dataclasses).

:mod:`service.jobs` is the queue that reads and writes them; everything that only needs to
know what a job is (the API's views, the executors, the webhook outbox) reads this module.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from enum import StrEnum

__all__ = ["ACTIVE", "JOB_COLUMNS", "LEASE_S", "ClaimedJob", "JobRecord", "JobStatus", "TERMINAL",
           "require_owner"]

#: How long a claimed attempt stays its executor's without a renewal (see JobQueue.renew);
#: the default of the ``lease_s`` setting, which the executors pass in.
LEASE_S = 30.0


class JobStatus(StrEnum):
    """Life cycle: queued -> running -> succeeded | failed, and cancelled from either."""

    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    cancelled = "cancelled"


ACTIVE = frozenset({JobStatus.queued, JobStatus.running})
TERMINAL = frozenset({JobStatus.succeeded, JobStatus.failed, JobStatus.cancelled})


@dataclass(frozen=True)
class JobRecord:
    """A row of ``jobs``. ``result`` stays JSON text: it is large and rarely needed decoded.

    ``result_json`` is the stored text only when it is at most the queue's ``inline_max``
    bytes (and only for the single-job reads): a larger result is served from the job's
    ``result.json`` file. ``result_bytes`` is its size either way.
    """

    seq: int
    id: str
    mesh_id: str
    params: dict
    time_limit_s: float
    status: JobStatus
    progress: dict | None
    created_at: float
    started_at: float | None
    finished_at: float | None
    attempts: int
    error: dict | None
    result_json: str | None
    idempotency_key: str | None
    request_hash: str | None
    result_bytes: int | None = None
    #: Where the job's end is posted (``None``: nowhere), and the delivery's record
    #: (:func:`service.summaries.webhook_view`; only the single-job reads fill it in).
    callback_url: str | None = None
    webhook: dict | None = None

    @classmethod
    def from_row(cls, row) -> JobRecord:
        return cls(
            seq=row["seq"],
            id=row["id"],
            mesh_id=row["mesh_id"],
            params=json.loads(row["params"]),
            time_limit_s=row["time_limit_s"],
            status=JobStatus(row["status"]),
            progress=json.loads(row["progress"]) if row["progress"] else None,
            created_at=row["created_at"],
            started_at=row["started_at"],
            finished_at=row["finished_at"],
            attempts=row["attempts"],
            error=json.loads(row["error"]) if row["error"] else None,
            # Read only where a body embeds it (JobQueue._one); lists never select it.
            result_json=row["result"] if "result" in row.keys() else None,
            idempotency_key=row["idempotency_key"],
            request_hash=row["request_hash"],
            result_bytes=row["result_bytes"],
            callback_url=row["callback_url"] if "callback_url" in row.keys() else None,
        )

    @property
    def finished(self) -> bool:
        return self.status in TERMINAL


@dataclass(frozen=True)
class ClaimedJob:
    """What the dispatcher needs to run one attempt of a job."""

    id: str
    mesh_id: str
    params: dict
    time_limit_s: float
    attempt: int


#: Every column of ``jobs`` but ``result`` (a result may be megabytes: only the single-job
#: reads select it, and only when it is small enough to embed).
JOB_COLUMNS = ("seq, id, mesh_id, params, time_limit_s, status, progress, created_at, "
            "started_at, finished_at, attempts, error, idempotency_key, request_hash, "
            "result_bytes, callback_url")


def require_owner(owner, store: str = "job") -> str:
    """The tenant a store call acts for; there is no "everyone" (``''``: no keys)."""
    if not isinstance(owner, str):
        raise TypeError(f"a tenant's {store}-store call needs owner= (a str, '' without keys), "
                        f"got {owner!r}")
    return owner
