"""Leases of running attempts, in-process on a real SQLite file (the SQL is PostgreSQL's too).

What a replica needs to notice that an attempt it runs was taken over: its lease ran out (the
replica stalled), another replica's housekeeping re-queued the job, perhaps claimed it again.
End to end on PostgreSQL: tests/test_scale_replicas.py.
"""

from __future__ import annotations

import time

import pytest

from service.core.db import Database
from service.jobs import JobQueue, JobStatus


@pytest.fixture
def queue(tmp_path):
    db = Database(tmp_path / "t.sqlite3")
    db.migrate()
    db.connect().execute(
        "INSERT INTO meshes (id, bytes, triangles, format, summary, created_at) "
        "VALUES ('m', 1, 12, 'binary', '{}', 0)")
    db.connect().execute(
        "INSERT INTO mesh_owners (mesh_id, owner, created_at) VALUES ('m', '', 0)")
    yield JobQueue(db, queue_limit=10)
    db.close()


def lease_until(queue: JobQueue, job_id: str) -> float:
    return queue.db.connect().execute(
        "SELECT lease_until FROM jobs WHERE id = ?", (job_id,)).fetchone()[0]


def test_an_attempt_is_held_until_its_job_is_requeued_and_claimed_again(queue):
    job, _ = queue.submit("m", {}, 10.0, owner="")
    # A lease that ran out already (as if replica-a had stalled since): no sleep needed.
    first = queue.claim_next("replica-a", lease_s=-1)
    assert first.attempt == 1
    assert queue.held([(job.id, 1)]) == {job.id: JobStatus.running}
    assert queue.recover(3, {"type": "x"}, expired_only=True) == (1, 0)
    # Re-queued: the attempt's own row says queued, so its runner knows to let it go.
    assert queue.held([(job.id, 1)]) == {job.id: JobStatus.queued}
    second = queue.claim_next("replica-b", lease_s=30)
    assert second.attempt == 2
    assert queue.held([(job.id, 1), (job.id, 2)]) == {job.id: JobStatus.running}
    assert queue.held([(job.id, 1)]) == {job.id: None}  # taken over
    # The taken-over attempt can no longer renew or finish; the new one can.
    queue.renew([(job.id, 1)], 1000)
    assert lease_until(queue, job.id) < time.time() + 100
    assert not queue.finish(job.id, 1, JobStatus.succeeded, result_json="{}")
    assert queue.finish(job.id, 2, JobStatus.succeeded, result_json="{}")
    assert queue.held([(job.id, 2)]) == {job.id: JobStatus.succeeded}


def test_a_renewed_lease_is_not_recovered(queue):
    job, _ = queue.submit("m", {}, 10.0, owner="")
    queue.claim_next("replica-a", lease_s=-1)
    queue.renew([(job.id, 1)], 30)
    assert queue.recover(3, {"type": "x"}, expired_only=True) == (0, 0)
    assert queue.held([(job.id, 1)]) == {job.id: JobStatus.running}


def test_held_ignores_unknown_jobs_and_empty_lists(queue):
    assert queue.held([]) == {}
    assert queue.held([("no-such-job", 1)]) == {}
