"""End to end: cancellation, limits, crashes and restarts, each against its own server.

Every test here starts a service process with the settings it needs (one worker to make a
queue, tiny limits, ...) on a fresh data directory, and kills things for real: worker
processes and the server itself get SIGKILL.
"""

from __future__ import annotations

import os
import signal
import socket
from concurrent.futures import ThreadPoolExecutor

import pytest

from tests.service_support.api import (
    FAST,
    LONG,
    MEDIUM,
    get_job,
    submit,
    upload,
    upload_id,
    wait_job,
    wait_until,
    wait_working,
)
from tests.service_support.fixtures import server_factory_fixture
from tests.service_support.server import pid_gone
from tests.service_support.stl import binary_stl, box_triangles, paper_box_stl

pytestmark = pytest.mark.server

BOX = binary_stl(box_triangles((3.0, 2.0, 1.0), 1))


server = server_factory_fixture()


def test_cancel_queued_and_running_jobs(server):
    svc = server(workers=1)
    with svc.client() as c:
        mesh_id = upload_id(c, BOX)
        running = submit(c, mesh_id, **LONG)
        queued = submit(c, mesh_id, **FAST)
        working = wait_working(c, running["id"])
        assert working["status"] == "running"
        assert get_job(c, queued["id"])["status"] == "queued"  # one worker, busy

        # Queued: a row update; the job never starts.
        response = c.post(f"/v1/jobs/{queued['id']}:cancel")
        assert response.status_code == 200 and response.json()["status"] == "cancelled"
        assert c.post(f"/v1/jobs/{queued['id']}:cancel").status_code == 200  # idempotent

        # Running: its worker process is killed.
        pid = working["progress"]["worker_pid"]
        response = c.post(f"/v1/jobs/{running['id']}:cancel")
        assert response.status_code == 200 and response.json()["status"] == "cancelled"
        wait_until(lambda: pid_gone(pid), bool, timeout=30)

        # The freed worker slot takes the next job; the cancelled ones stay as they are.
        after = wait_job(c, submit(c, mesh_id, **FAST)["id"])
        assert after["status"] == "succeeded"
        never = get_job(c, queued["id"])
        assert never["status"] == "cancelled" and never["started_at"] is None
        assert never["attempts"] == 0
        stopped = get_job(c, running["id"])
        assert stopped["status"] == "cancelled" and stopped["result"] is None


def test_full_queue_is_503_with_retry_after_and_busy_mesh_cannot_be_deleted(server):
    svc = server(workers=1, queue_limit=2)
    with svc.client() as c:
        mesh_id = upload_id(c, BOX)
        jobs = [submit(c, mesh_id, **LONG)]
        wait_working(c, jobs[0]["id"])
        jobs += [submit(c, mesh_id, **FAST), submit(c, mesh_id, **FAST)]
        full = c.post("/v1/jobs", json={"mesh_id": mesh_id, **FAST})
        assert full.status_code == 503 and int(full.headers["retry-after"]) > 0
        assert full.json()["type"] == "/problems/queue-full"
        # A full queue is reported, but it is not this instance being unhealthy.
        ready = c.get("/readyz")
        assert ready.status_code == 200 and ready.json()["checks"]["queue"].startswith("full")

        busy = c.delete(f"/v1/meshes/{mesh_id}")
        assert busy.status_code == 409 and busy.json()["type"] == "/problems/mesh-in-use"
        assert set(busy.json()["jobs"]) == {j["id"] for j in jobs}
        for job in jobs:
            assert c.post(f"/v1/jobs/{job['id']}:cancel").status_code == 200
        assert c.get("/readyz").status_code == 200
        assert c.delete(f"/v1/meshes/{mesh_id}").status_code == 204


def _raw_request(port: int, head: bytes, chunks=()) -> bytes:
    """Send a request head and some body chunks, then read whatever the server answers."""
    with socket.create_connection(("127.0.0.1", port), timeout=30) as sock:
        sock.sendall(head)
        for chunk in chunks:
            sock.sendall(chunk)
        data = b""
        while b"\r\n\r\n" not in data or not data.rstrip().endswith(b"}"):
            part = sock.recv(65536)
            if not part:
                break
            data += part
        return data


def test_upload_limit_is_enforced_while_reading(server):
    limit = 100_000
    svc = server(workers=1, max_upload_bytes=limit)
    # Announced too large: refused from the headers, no body sent at all.
    answer = _raw_request(svc.port, b"POST /v1/meshes HTTP/1.1\r\nHost: t\r\n"
                                    b"Content-Type: model/stl\r\nContent-Length: 1000000000\r\n\r\n")
    assert answer.startswith(b"HTTP/1.1 413"), answer[:200]
    assert b"/problems/payload-too-large" in answer
    # Streamed without a length: refused once the limit is passed, before the body ends
    # (the terminating chunk is never sent).
    chunk = b"%x\r\n%s\r\n" % (20_000, b"s" * 20_000)
    answer = _raw_request(svc.port, b"POST /v1/meshes HTTP/1.1\r\nHost: t\r\n"
                                    b"Content-Type: model/stl\r\nTransfer-Encoding: chunked\r\n\r\n",
                          [chunk] * 6)
    assert answer.startswith(b"HTTP/1.1 413"), answer[:200]
    with svc.client() as c:
        big = binary_stl(box_triangles((1.0, 1.0, 1.0), 5))  # 12 * 4**5 triangles, ~614 kB
        assert len(big) > limit
        for how in ("raw", "multipart"):
            response = upload(c, big, how)
            assert response.status_code == 413, response.text
            assert response.json()["limit"] == limit
        assert upload(c, BOX).status_code == 201  # the service is fine afterwards


def test_time_limit_stops_the_worker(server):
    svc = server(workers=1, job_time_max_s=30, job_time_default_s=10)
    with svc.client() as c:
        mesh_id = upload_id(c, BOX)
        job = wait_job(c, submit(c, mesh_id, **LONG, time_limit_s=1.5)["id"])
        assert job["status"] == "failed"
        assert job["error"]["type"] == "/problems/time-limit-exceeded"
        assert job["error"]["time_limit_s"] == 1.5
        wait_until(lambda: pid_gone(job["progress"]["worker_pid"]), bool, timeout=30)
        too_long = c.post("/v1/jobs", json={"mesh_id": mesh_id, "time_limit_s": 31})
        assert too_long.status_code == 422


def test_killed_worker_fails_only_its_own_job(server):
    svc = server(workers=2)
    with svc.client() as c:
        mesh_id = upload_id(c, BOX)
        victim = submit(c, mesh_id, **LONG)
        bystander = submit(c, mesh_id, **MEDIUM)
        pid = wait_working(c, victim["id"])["progress"]["worker_pid"]
        assert get_job(c, victim["id"])["status"] == "running"
        os.kill(pid, signal.SIGKILL)
        failed = wait_job(c, victim["id"])
        assert failed["status"] == "failed"
        assert failed["error"]["type"] == "/problems/worker-crashed"
        assert failed["error"]["exit_code"] == -signal.SIGKILL
        assert "SIGKILL" in failed["error"]["detail"]
        assert wait_job(c, bystander["id"])["status"] == "succeeded"
        # The next jobs get fresh workers.
        more = [submit(c, mesh_id, **FAST, seed=s) for s in range(3)]
        assert all(wait_job(c, j["id"])["status"] == "succeeded" for j in more)
        assert "fixture_worker_crashes_total 1" in c.get("/metrics").text


def test_jobs_survive_a_killed_and_a_stopped_server(server, tmp_path):
    data_dir = tmp_path / "persistent"
    svc = server(data_dir, workers=1)
    with svc.client() as c:
        mesh_id = upload_id(c, paper_box_stl())
        done = wait_job(c, submit(c, mesh_id, **FAST)["id"])
        assert done["status"] == "succeeded"
        interrupted = submit(c, mesh_id, **MEDIUM)
        waiting = submit(c, mesh_id, **FAST)
        assert wait_working(c, interrupted["id"])["status"] == "running"
    svc.kill9()

    svc = server(data_dir, workers=1)
    with svc.client() as c:
        finished = wait_job(c, interrupted["id"])
        assert finished["status"] == "succeeded" and finished["attempts"] == 2
        assert wait_job(c, waiting["id"])["status"] == "succeeded"
        # Finished results are served as before (each answer signs a fresh view link).
        assert _no_link(get_job(c, done["id"])) == _no_link(done)
        assert c.get(f"/v1/meshes/{mesh_id}").status_code == 200
        assert c.get(f"/v1/meshes/{mesh_id}/stl").content == paper_box_stl()
        # A graceful stop re-queues the running job too.
        again = submit(c, mesh_id, **MEDIUM, seed=1)
        assert wait_working(c, again["id"])["status"] == "running"
    svc.stop()

    svc = server(data_dir, workers=1)
    with svc.client() as c:
        rerun = wait_job(c, again["id"])
        assert rerun["status"] == "succeeded" and rerun["attempts"] == 2


def test_twenty_jobs_submitted_at_once_all_finish(server):
    svc = server(workers=2)
    with svc.client() as c:
        mesh_id = upload_id(c, BOX)

        def one(seed: int) -> str:
            with svc.client() as own:
                return submit(own, mesh_id, **FAST, seed=seed)["id"]

        with ThreadPoolExecutor(20) as pool:
            ids = list(pool.map(one, range(20)))
        assert len(set(ids)) == 20
        jobs = [wait_job(c, job_id) for job_id in ids]
        assert [j["status"] for j in jobs] == ["succeeded"] * 20
        assert all(j["attempts"] == 1 for j in jobs)
        listed = c.get("/v1/jobs", params={"mesh_id": mesh_id, "limit": 50}).json()["items"]
        assert {j["id"] for j in listed} == set(ids)


def test_cors_exposes_location_and_retry_after(server):
    svc = server(workers=1, cors_origins="http://ui.example")
    with svc.client() as c:
        origin = {"Origin": "http://ui.example"}
        preflight = c.options("/v1/jobs", headers={**origin,
                                                   "Access-Control-Request-Method": "POST"})
        assert preflight.status_code == 200
        assert preflight.headers["access-control-allow-origin"] == "http://ui.example"
        mesh_id = upload_id(c, BOX)
        response = c.post("/v1/jobs", json={"mesh_id": mesh_id, **FAST}, headers=origin)
        assert response.status_code == 202
        exposed = {h.strip().lower()
                   for h in response.headers["access-control-expose-headers"].split(",")}
        assert {"location", "retry-after"} <= exposed
        other = c.get("/healthz", headers={"Origin": "http://evil.example"})
        assert "access-control-allow-origin" not in other.headers


def _no_link(job: dict) -> dict:
    return {k: v for k, v in job.items() if k != "view_url"}
