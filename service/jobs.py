"""The queue that holds the jobs, in the job store (the records: :mod:`service.job_types`).

The queue is the ``jobs`` table: a job is *queued* until the dispatcher claims it for a free
worker, so cancelling a queued job is a row update. Every state change is one conditional
``UPDATE``: a worker's late result for a job that was cancelled, or that was claimed again
after a restart, matches no row and is dropped, so the database is always the truth.
"""

from __future__ import annotations

import json
import time
import uuid

from .core.db import Database
from .core.problems import ProblemError, field_error, validation_problem
from .job_events import JobEnds
from .job_types import (
    ACTIVE,
    JOB_COLUMNS,
    LEASE_S,
    TERMINAL,
    ClaimedJob,
    JobRecord,
    JobStatus,
    require_owner,
)
from .quotas import Quotas, quota_problem
from .webhooks import outbox

__all__ = ["ACTIVE", "LEASE_S", "ClaimedJob", "JobQueue", "JobRecord", "JobStatus", "TERMINAL"]

#: Jobs running for the owner of queued row ``q``: the dispatcher takes the oldest job of the
#: tenant with the fewest, so one tenant's backlog never holds another's first job for more
#: than the run time of one job.
_RUNNING_OF_OWNER = "(SELECT COUNT(*) FROM jobs r WHERE r.status = 'running' AND r.owner = q.owner)"
#: Among tenants with as many running jobs, the one whose last start is oldest goes first
#: (round robin): otherwise, with one worker, the tenant with the oldest backlog would always
#: win the tie at zero running. COALESCE: NULLs sort first in SQLite but last in PostgreSQL.
_LAST_START_OF_OWNER = ("(SELECT COALESCE(MAX(r.started_at), 0) FROM jobs r "
                        "WHERE r.owner = q.owner)")
_FAIR_ORDER = f"{_RUNNING_OF_OWNER}, {_LAST_START_OF_OWNER}, seq"


class JobQueue:
    """Queue operations on the ``jobs`` table.

    Parameters
    ----------
    db : Database
    queue_limit : int
        Queued jobs beyond which :meth:`submit` refuses with ``503``.
    inline_max : int
        Largest stored result (bytes) that a single-job read returns with the job; a larger
        one is never read from the database (jobs stored before the worker wrote
        ``result.json`` may hold one).
    """

    def __init__(self, db: Database, queue_limit: int, quotas: Quotas | None = None,
                 inline_max: int = 1 << 20, public_base_url: str = ""):
        self.db = db
        #: Prefix of the ``result_url`` in webhook payloads (relative when empty).
        self.public_base_url = public_base_url.rstrip("/")
        #: Called after a transaction that queued webhook deliveries (the sender's wake-up).
        self.on_webhook = None
        self.queue_limit = queue_limit
        #: Told of every job end this process writes (``/v1/solve?wait=`` sleeps on it).
        self.ends = JobEnds()
        self.quotas = quotas if quotas is not None else Quotas()
        self.inline_max = int(inline_max)
        self._one = (f"SELECT {JOB_COLUMNS}, CASE WHEN result_bytes <= {self.inline_max} "
                     f"THEN result END AS result FROM jobs")

    # -- API side ---------------------------------------------------------------------------
    def submit(
        self,
        mesh_id: str,
        params: dict,
        time_limit_s: float,
        idempotency_key: str | None = None,
        request_hash: str | None = None,
        *,
        owner: str,
        callback_url: str | None = None,
    ) -> tuple[JobRecord, bool]:
        """Enqueue a job; returns it and whether it was created (``False``: idempotent replay).

        ``callback_url`` (already checked against the allow-list) gets the job's end as a
        webhook: the transaction that ends the job queues its delivery.

        Raises
        ------
        ProblemError
            ``idempotency-key-reused`` (422), ``validation-error`` (422: the mesh is gone),
            ``queue-full`` (503).
        """
        owner = require_owner(owner)
        shown_key = idempotency_key
        if idempotency_key is not None and owner:
            # Keys are per tenant: another tenant's key of the same spelling is another key.
            idempotency_key = f"{owner}:{idempotency_key}"
        with self.db.transaction() as tx:
            if idempotency_key is not None:
                row = tx.execute(
                    self._one + " WHERE idempotency_key = ?", (idempotency_key,)
                ).fetchone()
                if row is not None:
                    if row["request_hash"] != request_hash:
                        raise ProblemError(
                            "idempotency-key-reused",
                            f"Idempotency-Key {shown_key!r} was used for job {row['id']} "
                            f"with a different request body",
                            job_id=row["id"],
                        )
                    return outbox.with_webhook(tx, JobRecord.from_row(row)), False
            held = tx.execute("SELECT 1 FROM mesh_owners WHERE mesh_id = ? AND owner = ?",
                              (mesh_id, owner))
            if held.fetchone() is None:
                # Checked again inside the transaction: the mesh may have just been deleted.
                raise validation_problem([field_error(["mesh_id"], f"no mesh with id {mesh_id}")])
            mine = tx.execute("SELECT COUNT(*) FROM jobs WHERE status = 'queued' AND owner = ?",
                              (owner,)).fetchone()[0]
            if self.quotas.queued_jobs and mine >= self.quotas.queued_jobs:
                raise quota_problem(
                    "queued_jobs", self.quotas.queued_jobs, mine,
                    f"this key has {mine} queued jobs, its quota is "
                    f"{self.quotas.queued_jobs}; retry when some have started", retry_after_s=10)
            queued = tx.execute("SELECT COUNT(*) FROM jobs WHERE status = 'queued'").fetchone()[0]
            if queued >= self.queue_limit:
                raise ProblemError(
                    "queue-full",
                    f"{queued} jobs are queued, the limit is {self.queue_limit}",
                    headers={"Retry-After": "5"},
                    queued=queued,
                )
            job_id = str(uuid.uuid4())
            tx.execute(
                "INSERT INTO jobs (id, mesh_id, params, time_limit_s, status, created_at,"
                " idempotency_key, request_hash, owner, callback_url)"
                " VALUES (?, ?, ?, ?, 'queued', ?, ?, ?, ?, ?)",
                (job_id, mesh_id, json.dumps(params), time_limit_s, time.time(),
                 idempotency_key, request_hash, owner, callback_url),
            )
            row = tx.execute(self._one + " WHERE id = ?", (job_id,)).fetchone()
        return outbox.with_webhook(None, JobRecord.from_row(row)), True

    def get(self, job_id: str, *, owner: str) -> JobRecord | None:
        """``owner``'s job (another tenant's job is ``None``, as a missing one)."""
        sql, args = _scoped(self._one + " WHERE id = ?", (job_id,), owner)
        conn = self.db.connect()
        row = conn.execute(sql, args).fetchone()
        return None if row is None else outbox.with_webhook(conn, JobRecord.from_row(row))

    def stored_result(self, job_id: str, *, owner: str) -> str | None:
        """The result text kept in the job store, whatever its size (``None``: none kept).

        Only for jobs finished before the worker wrote ``result.json``; blocking, so call it
        from a thread, never on the event loop.
        """
        sql, args = _scoped("SELECT result FROM jobs WHERE id = ?", (job_id,), owner)
        row = self.db.connect().execute(sql, args).fetchone()
        return None if row is None else row["result"]

    def require(self, job_id: str, *, owner: str) -> JobRecord:
        job = self.get(job_id, owner=owner)
        if job is None:
            raise ProblemError("job-not-found", f"no job with id {job_id!r}", job_id=job_id)
        return job

    def list_jobs(
        self,
        statuses: list[JobStatus] | None = None,
        mesh_id: str | None = None,
        limit: int = 50,
        before_seq: int | None = None,
        *,
        owner: str,
    ) -> list[JobRecord]:
        """``owner``'s jobs, newest first; ``before_seq`` continues a listing (keyset)."""
        where, args = ["owner = ?"], [require_owner(owner)]
        if statuses:
            where.append(f"status IN ({','.join('?' * len(statuses))})")
            args.extend(s.value for s in statuses)
        if mesh_id is not None:
            where.append("mesh_id = ?")
            args.append(mesh_id)
        if before_seq is not None:
            where.append("seq < ?")
            args.append(before_seq)
        sql = f"SELECT {JOB_COLUMNS} FROM jobs"  # never the result column
        if where:
            sql += " WHERE " + " AND ".join(where)
        sql += " ORDER BY seq DESC LIMIT ?"
        args.append(limit)
        return [JobRecord.from_row(r) for r in self.db.connect().execute(sql, args)]

    def cancel(self, job_id: str, *, owner: str) -> tuple[JobRecord, bool]:
        """Cancel a queued or running job; returns it and whether it was running.

        Cancelling a cancelled job returns it unchanged; a succeeded or failed one is a 409.
        """
        now = time.time()
        with self.db.transaction() as tx:
            row = tx.execute(*_scoped(f"SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?",
                                      (job_id,), owner)).fetchone()
            if row is None:
                raise ProblemError("job-not-found", f"no job with id {job_id!r}", job_id=job_id)
            status = JobStatus(row["status"])
            if status in (JobStatus.succeeded, JobStatus.failed):
                raise ProblemError(
                    "job-finished", f"job {job_id} already {status.value}",
                    job_id=job_id, status=status.value,
                )
            if status is JobStatus.cancelled:
                return outbox.with_webhook(tx, JobRecord.from_row(row)), False
            tx.execute(
                "UPDATE jobs SET status = 'cancelled', finished_at = ? WHERE id = ?",
                (now, job_id),
            )
            queued_webhook = self._queue_webhooks(tx, [job_id])
            row = tx.execute(f"SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?", (job_id,)).fetchone()
            job = outbox.with_webhook(tx, JobRecord.from_row(row))
        self._webhooks_queued(queued_webhook)
        self.ends.notify(job_id)
        return job, status is JobStatus.running

    def delete(self, job_id: str, *, owner: str) -> None:
        """Delete the caller's finished job (its row; the caller removes its folder).

        Raises
        ------
        ProblemError
            ``job-not-found`` (404); ``job-active`` (409) while it is queued or running.
        """
        with self.db.transaction() as tx:
            row = tx.execute(*_scoped("SELECT status FROM jobs WHERE id = ?",
                                      (job_id,), owner)).fetchone()
            if row is None:
                raise ProblemError("job-not-found", f"no job with id {job_id!r}", job_id=job_id)
            if row["status"] in (JobStatus.queued.value, JobStatus.running.value):
                raise ProblemError(
                    "job-active", f"job {job_id} is {row['status']}: cancel it first "
                    f"(POST /v1/jobs/{job_id}:cancel)", job_id=job_id, status=row["status"])
            tx.execute("DELETE FROM jobs WHERE id = ?", (job_id,))
            # A delivery still being tried goes on (its payload is in its row).
            outbox.forget(tx, job_id)

    def counts(self) -> dict[JobStatus, int]:
        rows = self.db.connect().execute("SELECT status, COUNT(*) FROM jobs GROUP BY status")
        counts = dict.fromkeys(JobStatus, 0)
        for status, n in rows:
            counts[JobStatus(status)] = n
        return counts

    # -- dispatcher side --------------------------------------------------------------------
    def claim_next(self, runner: str = "", lease_s: float = LEASE_S) -> ClaimedJob | None:
        """Mark the next queued job running (one more attempt) and return it.

        The next job is the oldest of the tenant with the fewest running jobs (and below its
        ``running_jobs`` quota; ties go to the tenant whose last start is oldest), so a
        tenant's long backlog does not hold back the others.

        ``runner`` names the executor that takes it, and the attempt is leased to it for
        ``lease_s`` (see :meth:`renew`). On PostgreSQL several replicas claim at once: each
        locks only the row it takes and skips rows another replica is taking.
        """
        now = time.time()
        if self.db.dialect.name == "postgresql":
            with self.db.transaction(immediate=False) as tx:
                row = tx.execute(
                    "UPDATE jobs SET status = 'running', attempts = attempts + 1, "
                    "started_at = ?, progress = NULL, runner = ?, lease_until = ? "
                    f"WHERE id = (SELECT id FROM jobs q WHERE {self._fair_where()} "
                    f"ORDER BY {_FAIR_ORDER} LIMIT 1 FOR UPDATE SKIP LOCKED) "
                    "RETURNING id, mesh_id, params, time_limit_s, attempts",
                    (now, runner, now + lease_s, *self._fair_args()),
                ).fetchone()
            if row is None:
                return None
            return ClaimedJob(row["id"], row["mesh_id"], json.loads(row["params"]),
                              row["time_limit_s"], row["attempts"])
        with self.db.transaction() as tx:
            row = tx.execute(
                f"SELECT id, mesh_id, params, time_limit_s, attempts FROM jobs q "
                f"WHERE {self._fair_where()} ORDER BY {_FAIR_ORDER} LIMIT 1", self._fair_args()
            ).fetchone()
            if row is None:
                return None
            attempt = row["attempts"] + 1
            tx.execute(
                "UPDATE jobs SET status = 'running', attempts = ?, started_at = ?, "
                "progress = NULL, runner = ?, lease_until = ? WHERE id = ?",
                (attempt, now, runner, now + lease_s, row["id"]),
            )
        return ClaimedJob(row["id"], row["mesh_id"], json.loads(row["params"]),
                          row["time_limit_s"], attempt)

    def _fair_where(self) -> str:
        if self.quotas.running_jobs:
            return f"q.status = 'queued' AND {_RUNNING_OF_OWNER} < ?"
        return "q.status = 'queued'"

    def _fair_args(self) -> tuple:
        return (self.quotas.running_jobs,) if self.quotas.running_jobs else ()

    def renew(self, attempts: list[tuple[str, int]], lease_s: float = LEASE_S) -> None:
        """Extend the leases of running attempts ``(job_id, attempt)`` this executor holds."""
        if not attempts:
            return
        with self.db.transaction(immediate=False) as tx:
            tx.executemany(
                "UPDATE jobs SET lease_until = ? WHERE id = ? AND attempts = ? "
                "AND status = 'running'",
                [(time.time() + lease_s, job_id, attempt) for job_id, attempt in attempts],
            )

    def running_count(self) -> int:
        """Running jobs in the whole store (every replica's), from the status index."""
        return self.db.connect().execute(
            "SELECT COUNT(*) FROM jobs WHERE status = 'running'").fetchone()[0]

    def attempts_of(self, job_ids: list[str]) -> dict[str, int]:
        """The attempt number of each job (a cancelled job keeps the one that ran)."""
        return self._column_of(job_ids, "attempts")

    def statuses(self, job_ids: list[str]) -> dict[str, JobStatus]:
        """The status of each job (for an executor to notice cancels made elsewhere)."""
        return {k: JobStatus(v) for k, v in self._column_of(job_ids, "status").items()}

    def held(self, attempts: list[tuple[str, int]]) -> dict[str, JobStatus | None]:
        """For each ``(job_id, attempt)``: the job's status while that attempt is its latest.

        ``None`` when the job moved on to a later attempt (its lease ran out and the job
        was re-queued, perhaps claimed again elsewhere): the attempt was taken over.
        """
        if not attempts:
            return {}
        rows = self.db.connect().execute(
            f"SELECT id, status, attempts FROM jobs WHERE id IN ({','.join('?' * len(attempts))})",
            tuple(job_id for job_id, _ in attempts))
        latest = {r["id"]: (JobStatus(r["status"]), r["attempts"]) for r in rows}
        return {job_id: latest[job_id][0] if latest[job_id][1] == attempt else None
                for job_id, attempt in attempts if job_id in latest}

    def _column_of(self, job_ids: list[str], column: str) -> dict:
        """``{id: column}`` for those of ``job_ids`` that exist (any tenant's: executor use)."""
        if not job_ids:
            return {}
        rows = self.db.connect().execute(
            f"SELECT id, {column} FROM jobs WHERE id IN ({','.join('?' * len(job_ids))})",
            tuple(job_ids))
        return {r["id"]: r[column] for r in rows}

    def release(self, job_id: str, attempt: int) -> None:
        """Put a claimed job back in the queue (its worker never started, or is being stopped)."""
        with self.db.transaction() as tx:
            tx.execute(
                "UPDATE jobs SET status = 'queued', progress = NULL "
                "WHERE id = ? AND attempts = ? AND status = 'running'",
                (job_id, attempt),
            )

    def update_progress(self, job_id: str, attempt: int, progress: dict) -> None:
        with self.db.transaction() as tx:
            tx.execute(
                "UPDATE jobs SET progress = ? WHERE id = ? AND attempts = ? AND status = 'running'",
                (json.dumps(progress), job_id, attempt),
            )

    def finish(
        self,
        job_id: str,
        attempt: int,
        status: JobStatus,
        *,
        result_json: str | None = None,
        result_bytes: int | None = None,
        artefact_bytes: int | None = None,
        error: dict | None = None,
        progress: dict | None = None,
        finished_at: float | None = None,
    ) -> bool:
        """Record the end of an attempt; ``False`` when the job was cancelled meanwhile.

        ``finished_at`` defaults to now; an outcome written late passes when it ended.
        ``result_bytes`` is the size of the job's ``result.json``; ``result_json`` its text
        when small enough to embed, else ``None``; ``artefact_bytes`` the size of every file
        the worker wrote for it.
        """
        if result_json is not None and result_bytes is None:
            result_bytes = len(result_json.encode())
        with self.db.transaction() as tx:
            cur = tx.execute(
                "UPDATE jobs SET status = ?, finished_at = ?, result = ?, result_bytes = ?, "
                "artefact_bytes = ?, error = ?, progress = COALESCE(?, progress) "
                "WHERE id = ? AND attempts = ? AND status = 'running'",
                (status.value, time.time() if finished_at is None else finished_at,
                 result_json, result_bytes, artefact_bytes,
                 None if error is None else json.dumps(error),
                 None if progress is None else json.dumps(progress), job_id, attempt),
            )
            written = cur.rowcount == 1
            queued_webhook = written and self._queue_webhooks(tx, [job_id])
        self._webhooks_queued(queued_webhook)
        if written:
            self.ends.notify(job_id)
        return written

    def recover(self, max_attempts: int, error: dict,
                expired_only: bool = False) -> tuple[int, int]:
        """Re-queue the jobs that were running, fail those out of attempts.

        After a restart of the one service process (SQLite) every running job is
        interrupted. With several replicas (``expired_only``) only the attempts whose lease
        ran out are: the replica holding them stopped renewing.

        Returns
        -------
        requeued, failed : int
        """
        now = time.time()
        where = "status = 'running'"
        args: tuple = ()
        if expired_only:
            where += " AND (lease_until IS NULL OR lease_until < ?)"
            args = (now,)
        with self.db.transaction() as tx:
            ending = [r["id"] for r in tx.execute(
                f"SELECT id FROM jobs WHERE {where} AND attempts >= ? "
                "AND callback_url IS NOT NULL", (*args, max_attempts))]
            failed = tx.execute(
                "UPDATE jobs SET status = 'failed', finished_at = ?, error = ? "
                f"WHERE {where} AND attempts >= ?",
                (now, json.dumps(error), *args, max_attempts),
            ).rowcount
            queued_webhook = self._queue_webhooks(tx, ending)
            requeued = tx.execute(
                f"UPDATE jobs SET status = 'queued', progress = NULL WHERE {where}", args
            ).rowcount
        self._webhooks_queued(queued_webhook)
        if failed:
            self.ends.notify(None)
        return requeued, failed

    def purge_finished(self, older_than: float) -> list[str]:
        """Delete finished jobs that ended before ``older_than`` (epoch seconds)."""
        with self.db.transaction() as tx:
            rows = tx.execute(
                "SELECT id FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled') "
                "AND finished_at < ?",
                (older_than,),
            ).fetchall()
            ids = [r["id"] for r in rows]
            tx.executemany("DELETE FROM jobs WHERE id = ?", [(i,) for i in ids])
            # Finished deliveries go with their jobs (or after them, when still being tried
            # as their job went).
            outbox.purge_orphans(tx)
        return ids

    # -- webhooks: the outbox ---------------------------------------------------------------
    def _queue_webhooks(self, tx, job_ids: list[str]) -> bool:
        return outbox.queue_ended(tx, job_ids, self.public_base_url)

    def retry_webhook(self, job_id: str, *, owner: str) -> JobRecord:
        """Send a failed delivery again: pending at once, with a new round of attempts.

        Raises
        ------
        ProblemError
            ``job-not-found`` (404); ``webhook-not-failed`` (409) for any other state.
        """
        with self.db.transaction() as tx:
            row = tx.execute(*_scoped(self._one + " WHERE id = ?", (job_id,), owner)).fetchone()
            if row is None:
                raise ProblemError("job-not-found", f"no job with id {job_id!r}", job_id=job_id)
            job = outbox.with_webhook(tx, JobRecord.from_row(row))
            state = None if job.webhook is None else job.webhook["status"]
            if state != "failed":
                raise ProblemError(
                    "webhook-not-failed",
                    f"job {job_id} has no webhook delivery to retry" if state is None else
                    f"the webhook delivery of job {job_id} is {state}, not failed",
                    job_id=job_id, webhook_status=state)
            outbox.restart_failed(tx, job_id)
            job = outbox.with_webhook(tx, job)
        self._webhooks_queued(True)
        return job

    def _webhooks_queued(self, queued: bool) -> None:
        if queued and self.on_webhook is not None:
            self.on_webhook()


def _scoped(sql: str, args: tuple, owner: str) -> tuple[str, tuple]:
    """``sql`` (with a WHERE clause) restricted to ``owner``'s jobs."""
    return sql + " AND owner = ?", (*args, require_owner(owner))
