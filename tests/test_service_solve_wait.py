"""``/v1/solve?wait=`` answers when the job ends, woken by the job's end event (no poll).

Against a live server: a wait returns the finished job (200) shortly after its
``finished_at``, a cancel ends a wait at once with ``cancelled``, and a wait shorter than
the job answers 202. In process, on a real SQLite job store: the waiter reads the job once
before sleeping and once after the end event, however long the job runs, so the answer
comes from the event, not from repeated reads.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
from datetime import datetime

import httpx
import pytest

from service.api.routes.solve import wait_for_end
from service.core.db import Database
from service.job_events import FALLBACK_S, JobEnds
from service.jobs import JobQueue, JobStatus
from tests.service_support.api import LONG, wait_job, wait_until
from tests.service_support.fixtures import client_fixture, service_fixture
from tests.service_support.stl import binary_stl, box_triangles
from tests.service_support.timing import scaled

service = service_fixture()
client = client_fixture()

#: Generous: the bound keeps a broken build from passing, it measures nothing.
PROMPT_S = 10.0


def _solve(c: httpx.Client, params: dict, wait: float, size=(3.0, 1.0, 2.0)):
    data = binary_stl(box_triangles(size, 1))
    return c.post("/v1/solve", params={"wait": wait, "units": "mm"},
                  files={"file": ("part.stl", data, "model/stl")},
                  data={"params": json.dumps(params)}, timeout=120)


def _ts(text: str) -> float:
    return datetime.fromisoformat(text.replace("Z", "+00:00")).timestamp()


@pytest.mark.server
def test_wait_returns_the_finished_job_when_it_ends(client):
    response = _solve(client, {"target_candidates": 2000, "restarts": 1,
                               "upper_bound": False}, wait=60)
    answered = time.time()
    assert response.status_code in (200, 202), response.text
    job = response.json()
    if response.status_code == 202:
        # A loaded machine may need more than the 60 s: then the answer says it runs on.
        assert job["status"] in ("queued", "running")
        job = wait_job(client, job["id"])
        assert job["status"] == "succeeded"
        return
    assert job["status"] == "succeeded" and job["result"]["fixture"]["contacts"]
    assert job == {**client.get(f"/v1/jobs/{job['id']}").json(),
                   "view_url": job["view_url"]}
    assert answered - _ts(job["finished_at"]) < scaled(PROMPT_S)


@pytest.mark.server
def test_a_cancel_ends_a_wait_and_a_short_wait_answers_202(service, client):
    result: dict = {}

    def waiting():
        with service.client() as c:
            result["response"] = _solve(c, {**LONG, "seed": 7}, wait=60, size=(4.0, 1.0, 2.0))
            result["at"] = time.time()

    thread = threading.Thread(target=waiting)
    thread.start()
    try:
        running = wait_until(
            lambda: client.get("/v1/jobs", params={"status": "running"}).json()["items"],
            lambda items: any(j["params"].get("seed") == 7 for j in items), timeout=120)
        job_id = next(j["id"] for j in running if j["params"].get("seed") == 7)
        short = client.post(f"/v1/jobs/{job_id}:cancel")
        assert short.status_code == 200, short.text
        cancelled_at = time.time()
    finally:
        thread.join(scaled(120))
    response = result["response"]
    assert response.status_code == 200, response.text
    assert response.json()["id"] == job_id and response.json()["status"] == "cancelled"
    assert result["at"] - cancelled_at < scaled(PROMPT_S)

    short = _solve(client, {**LONG, "seed": 8}, wait=0.5, size=(5.0, 1.0, 2.0))
    assert short.status_code == 202, short.text
    assert short.json()["status"] in ("queued", "running")
    client.post(f"/v1/jobs/{short.json()['id']}:cancel")
    wait_job(client, short.json()["id"])


class _Request:
    async def is_disconnected(self) -> bool:
        return False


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


def test_the_waiter_sleeps_on_the_end_event_not_on_reads(queue, monkeypatch):
    job, _ = queue.submit("m", {}, 10.0, owner="")
    claimed = queue.claim_next("r")
    reads = []
    original = queue.require

    def counted(job_id, *, owner):
        reads.append(time.monotonic())
        return original(job_id, owner=owner)

    monkeypatch.setattr(queue, "require", counted)

    def finish_later():
        # Until the waiter is registered, then a while longer: a poll would read meanwhile.
        wait_until(lambda: queue.ends.waiting, bool, timeout=30)
        time.sleep(0.6)  # the job "runs"; no reads may happen during it (FALLBACK_S is 1 s)
        assert queue.finish(claimed.id, claimed.attempt, JobStatus.succeeded,
                            result_json="{}")

    thread = threading.Thread(target=finish_later)
    start = original(job.id, owner="")
    thread.start()
    began = time.monotonic()
    ended = asyncio.run(wait_for_end(_Request(), queue, start, "", wait=30))
    elapsed = time.monotonic() - began
    thread.join()
    assert ended.status is JobStatus.succeeded
    # One read when the wait starts and one after the event, plus at most one per elapsed
    # FALLBACK_S (1 s) on a machine slow enough for the fallback to fire; a 100 ms poll
    # would have read about ten times a second.
    assert elapsed >= 0.6
    assert 2 <= len(reads) <= 2 + int(elapsed / FALLBACK_S), (reads, elapsed)
    assert queue.ends.waiting == 0


def test_notify_from_another_thread_wakes_only_that_jobs_waiters():
    ends = JobEnds()

    async def main():
        with ends.watch("a") as a, ends.watch("b") as b:
            threading.Thread(target=ends.notify, args=("a",)).start()
            await asyncio.wait_for(a.wait(), timeout=scaled(PROMPT_S))
            assert not b.is_set()
            threading.Thread(target=ends.notify, args=(None,)).start()
            await asyncio.wait_for(b.wait(), timeout=scaled(PROMPT_S))
        assert ends.waiting == 0

    asyncio.run(main())
