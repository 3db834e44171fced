"""The outbox: every statement on ``webhook_deliveries``, the one row per ended job.

The job store (:mod:`service.jobs`) calls :func:`insert` inside the transaction that ends a
job, so a job's end and its delivery are stored together or not at all; the sender
(:mod:`.sender`) takes due rows (:func:`due`, :func:`claim`) and writes each outcome
(:func:`record`). A row is claimed by raising its ``attempts`` with a conditional update: the
count doubles as the row's version, so a claim or an outcome written against a row that
moved on (another replica claimed it after this claim's time ran out) matches nothing.
"""

from __future__ import annotations

import json
import time
import uuid
from dataclasses import replace

from ..job_types import JOB_COLUMNS, JobRecord
from ..summaries import webhook_event, webhook_view

__all__ = ["DELIVERY_COLUMNS", "claim", "delivery_of", "due", "forget", "insert", "next_due",
           "purge_orphans", "queue_ended", "record", "restart_failed", "to_send", "with_webhook"]

#: What a job's ``webhook`` member shows of its delivery.
DELIVERY_COLUMNS = ("id, url, event, status, attempts, next_attempt_at, last_status_code, "
                    "last_error, delivered_at")


def _as_dict(row) -> dict | None:
    return None if row is None else dict(zip(row.keys(), tuple(row), strict=True))


# -- the job store's side (inside its transactions) -------------------------------------------
def insert(tx, job_id: str, owner: str, url: str, event: str, payload: dict) -> None:
    """Queue the delivery of a job that just ended (once: a second end inserts nothing).

    The payload is fixed here, so every retry sends the same body, and a job deleted before
    its delivery succeeds still gets delivered.
    """
    now = time.time()
    tx.execute(
        "INSERT INTO webhook_deliveries (id, job_id, owner, url, event, status, attempts, "
        "next_attempt_at, payload, created_at) VALUES (?, ?, ?, ?, ?, 'pending', 0, ?, ?, ?) "
        "ON CONFLICT (job_id) DO NOTHING",
        (f"msg_{uuid.uuid4().hex}", job_id, owner, url, event, now,
         json.dumps(payload, separators=(",", ":")), now))


def queue_ended(tx, job_ids: list[str], public_base_url: str | None) -> bool:
    """Queue the delivery of each just-ended job of ``job_ids`` that has a callback_url,
    inside the transaction that ended it; whether any was queued."""
    if not job_ids:
        return False
    rows = tx.execute(
        f"SELECT {JOB_COLUMNS}, owner FROM jobs WHERE id IN ({','.join('?' * len(job_ids))}) "
        "AND callback_url IS NOT NULL", tuple(job_ids)).fetchall()
    for row in rows:
        job = JobRecord.from_row(row)
        event = webhook_event(job, public_base_url)
        insert(tx, job.id, row["owner"], job.callback_url, event["type"], event)
    return bool(rows)


def delivery_of(conn, job_id: str) -> dict | None:
    """The job's delivery (:data:`DELIVERY_COLUMNS`), ``None`` while it has not ended."""
    return _as_dict(conn.execute(f"SELECT {DELIVERY_COLUMNS} FROM webhook_deliveries "
                                 "WHERE job_id = ?", (job_id,)).fetchone())


def restart_failed(tx, job_id: str) -> None:
    """A failed delivery becomes pending now, with a new round of attempts."""
    tx.execute("UPDATE webhook_deliveries SET status = 'pending', attempts = 0, "
               "next_attempt_at = ? WHERE job_id = ? AND status = 'failed'",
               (time.time(), job_id))


def forget(tx, job_id: str) -> None:
    """Delete a deleted job's finished delivery (a pending one goes on: it has its body)."""
    tx.execute("DELETE FROM webhook_deliveries WHERE job_id = ? AND status <> 'pending'",
               (job_id,))


def purge_orphans(tx) -> None:
    """Delete finished deliveries whose job is gone (purged, or deleted while pending)."""
    tx.execute("DELETE FROM webhook_deliveries WHERE status <> 'pending' AND NOT EXISTS "
               "(SELECT 1 FROM jobs j WHERE j.id = webhook_deliveries.job_id)")


# -- the sender's side --------------------------------------------------------------------------
def due(conn, now: float, limit: int) -> list:
    """Up to ``limit`` pending deliveries due by ``now``, the most overdue first: rows of
    ``id`` and ``attempts``."""
    return conn.execute(
        "SELECT id, attempts FROM webhook_deliveries WHERE status = 'pending' "
        f"AND next_attempt_at <= ? ORDER BY next_attempt_at LIMIT {int(limit)}",
        (now,)).fetchall()


def next_due(conn) -> float | None:
    """When the next pending delivery is due (epoch seconds), ``None`` when none is."""
    return conn.execute("SELECT MIN(next_attempt_at) FROM webhook_deliveries "
                        "WHERE status = 'pending'").fetchone()[0]


def claim(db, delivery_id: str, attempts: int, until: float) -> bool:
    """Take a due delivery for one send (one more attempt, not due again before ``until``);
    ``False`` when another sender took it first."""
    with db.transaction() as tx:
        return tx.execute(
            "UPDATE webhook_deliveries SET attempts = attempts + 1, next_attempt_at = ? "
            "WHERE id = ? AND status = 'pending' AND attempts = ?",
            (until, delivery_id, attempts)).rowcount == 1


def to_send(conn, delivery_id: str) -> dict | None:
    """What a send needs: ``id, job_id, owner, url, event, attempts, payload``."""
    return _as_dict(conn.execute(
        "SELECT id, job_id, owner, url, event, attempts, payload FROM webhook_deliveries "
        "WHERE id = ?", (delivery_id,)).fetchone())


def record(db, delivery_id: str, attempt: int, status: str, next_at: float | None,
           code: int | None, error: str | None, delivered_at: float | None) -> bool:
    """Write the outcome of send ``attempt``; ``False`` when the row moved on meanwhile."""
    with db.transaction() as tx:
        return tx.execute(
            "UPDATE webhook_deliveries SET status = ?, next_attempt_at = ?, "
            "last_status_code = ?, last_error = ?, delivered_at = ? "
            "WHERE id = ? AND attempts = ? AND status = 'pending'",
            (status, next_at, code, error, delivered_at, delivery_id, attempt)).rowcount == 1


def with_webhook(conn, job: JobRecord) -> JobRecord:
    """``job`` with its ``webhook`` member (``conn`` ``None``: it has no delivery yet)."""
    if job.callback_url is None:
        return job
    delivery = None if conn is None else delivery_of(conn, job.id)
    return replace(job, webhook=webhook_view(job.callback_url, delivery))
