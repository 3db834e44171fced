"""End to end: ``GET /v1/jobs/{id}/events``, a job's progress as server-sent events."""

from __future__ import annotations

import json
import time

import pytest

from tests.service_support.api import FAST, LONG, submit, upload_id, wait_job
from tests.service_support.fixtures import client_fixture, service_fixture
from tests.service_support.stl import binary_stl, box_triangles, paper_box_stl
from tests.service_support.timing import scaled

pytestmark = pytest.mark.server

service = service_fixture()
client = client_fixture()

PROGRESS_KEYS = {"phase", "iteration", "best_quality", "updated_at", "worker_pid"}


def read_events(client, job_id: str, limit_s: float = 120.0) -> tuple[list[tuple[str, dict]], list[str]]:
    """Every ``(event, data)`` of the stream until the server closes it, and its comments."""
    events, comments = [], []
    deadline = time.monotonic() + scaled(limit_s)
    with client.stream("GET", f"/v1/jobs/{job_id}/events",
                       headers={"Accept": "text/event-stream"}) as response:
        assert response.status_code == 200, response.read()
        assert response.headers["content-type"].startswith("text/event-stream")
        assert response.headers["cache-control"] == "no-cache"
        name, data = None, []
        for line in response.iter_lines():
            assert time.monotonic() < deadline, "the stream did not end"
            if line.startswith(":"):
                comments.append(line)
            elif line.startswith("event: "):
                name = line[len("event: "):]
            elif line.startswith("data: "):
                data.append(line[len("data: "):])
            elif line == "" and name is not None:
                events.append((name, json.loads("".join(data))))
                name, data = None, []
    return events, comments


def test_stream_reports_progress_and_ends_with_the_final_status(client):
    mesh_id = upload_id(client, paper_box_stl())
    job = submit(client, mesh_id, target_candidates=20_000, restarts=3, upper_bound=False)
    events, _ = read_events(client, job["id"])
    names = [n for n, _ in events]
    assert names[0] == "status" and names[-1] == "end" and names.count("end") == 1
    progress = [d for n, d in events if n == "progress"]
    assert progress, names
    for p in progress:
        assert set(p) == PROGRESS_KEYS
        assert p["phase"] in {"load", "contact_set", "feasibility", "search", "optimize",
                              "regions", "upper_bound", "artefacts"}
    # The stream sends progress "whenever it changes": no event repeats the one before it.
    # (A state may come back later, e.g. a phase seen again in the next restart.)
    keys = [(p["phase"], p["iteration"], p["best_quality"]) for p in progress]
    assert all(a != b for a, b in zip(keys, keys[1:], strict=False)), keys
    statuses = [d["status"] for n, d in events if n == "status"]
    assert statuses[-1] == "succeeded" and set(statuses) <= {"queued", "running", "succeeded"}
    end = events[-1][1]
    assert end["id"] == job["id"] and end["status"] == "succeeded" and end["error"] is None
    final = wait_job(client, job["id"])
    assert final["status"] == "succeeded"
    assert any(p["best_quality"] is not None for p in progress)


def test_a_finished_job_streams_its_end_at_once(client):
    mesh_id = upload_id(client, binary_stl(box_triangles((3.0, 2.0, 1.0), 1)))
    job = wait_job(client, submit(client, mesh_id, **FAST)["id"])
    started = time.monotonic()
    events, _ = read_events(client, job["id"], limit_s=10)
    # At once: not after the stream's poll or keep-alive period (5 s on a quiet machine).
    assert time.monotonic() - started < scaled(5)
    assert [n for n, _ in events] == ["status", "progress", "end"]
    assert events[-1][1]["status"] == "succeeded"
    assert events[1][1] == job["progress"]


def test_a_cancelled_job_ends_the_stream(client):
    mesh_id = upload_id(client, binary_stl(box_triangles((3.0, 2.0, 1.0), 2)))
    job = submit(client, mesh_id, **LONG)
    with client.stream("GET", f"/v1/jobs/{job['id']}/events") as response:
        lines = response.iter_lines()
        assert next(lines).startswith("retry: ")
        client.post(f"/v1/jobs/{job['id']}:cancel")
        rest = list(lines)
    assert "event: end" in rest
    end = json.loads(rest[rest.index("event: end") + 1][len("data: "):])
    assert end["status"] == "cancelled"


def test_unknown_job_is_a_404_problem(client):
    response = client.get("/v1/jobs/no-such-job/events")
    assert response.status_code == 404
    assert response.headers["content-type"] == "application/problem+json"
    assert response.json()["type"] == "/problems/job-not-found"


def test_keep_alive_comments_on_a_quiet_stream(monkeypatch):
    """In-process: a job that never changes gets keep-alive comments (interval shortened)."""
    import anyio

    from service.api.routes import events as ev
    from service.jobs import JobRecord, JobStatus

    monkeypatch.setattr(ev, "KEEPALIVE_S", 0.05)
    monkeypatch.setattr(ev, "POLL_S", 0.02)
    record = JobRecord(1, "j", "m", {}, 1.0, JobStatus.queued, None, 0.0, None, None, 0, None,
                       None, None, None)

    from service.job_events import JobEnds

    class Queue:
        ends = JobEnds()

        def require(self, job_id, *, owner):
            return record

        def get(self, job_id, *, owner):
            return record

    class Request:
        scope = {"state": {"owner": ""}}

        async def is_disconnected(self):
            return False

    async def collect():
        response = await ev.job_events("j", Request(), Queue())
        chunks = []
        async for chunk in response.body_iterator:
            chunks.append(chunk)
            if sum(c.startswith(": keep-alive") for c in chunks) >= 2:
                break
        return chunks

    chunks = anyio.run(collect)
    assert chunks[0].startswith("retry: ")
    assert "event: status" in chunks[1] and '"status":"queued"' in chunks[1]
    assert sum(c.startswith(": keep-alive") for c in chunks) == 2
