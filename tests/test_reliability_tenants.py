"""Tenants share fairly (issue 11, item 4), against a real server with two keys.

Tenant A queues a backlog; tenant B's first job still starts as soon as one worker is free,
ahead of A's older jobs. Quotas on queued jobs and stored bytes answer 429 naming the quota,
the limit and the usage, with Retry-After; ``/readyz`` is not turned 503 by A's backlog.
"""

from __future__ import annotations

import pytest

from tests.service_support.api import FAST, LONG, TERMINAL, wait_until
from tests.service_support.fixtures import server_factory_fixture
from tests.service_support.stl import binary_stl, box_triangles

pytestmark = pytest.mark.server

server = server_factory_fixture()
A = {"X-API-Key": "tenant-a-key-01"}
B = {"X-API-Key": "tenant-b-key-02"}
KEYS = f"{A['X-API-Key']},{B['X-API-Key']}"
STL = binary_stl(box_triangles())


def _upload(c, headers, data=STL):
    response = c.post("/v1/meshes", content=data, headers={**headers, "Content-Type": "model/stl"})
    assert response.status_code in (200, 201), response.text
    return response.json()["id"]


def _submit(c, headers, mesh_id, **params):
    return c.post("/v1/jobs", json={"mesh_id": mesh_id, **params}, headers=headers)


def _job(c, headers, job_id):
    return c.get(f"/v1/jobs/{job_id}", headers=headers).json()


def test_another_tenants_first_job_runs_before_a_backlog(server):
    svc = server(workers=1, api_keys=KEYS)
    with svc.client() as c:
        a_mesh, b_mesh = _upload(c, A), _upload(c, B)
        # A: one long job running, then a backlog of 30 queued behind it.
        first = _submit(c, A, a_mesh, **LONG).json()["id"]
        wait_until(lambda: _job(c, A, first), lambda j: j["status"] == "running", timeout=120)
        backlog = [_submit(c, A, a_mesh, **FAST).json()["id"] for _ in range(30)]
        b_job = _submit(c, B, b_mesh, **FAST).json()["id"]
        assert c.get("/readyz").status_code == 200
        # Free the worker: the next job must be B's, although A's 30 are older.
        assert c.post(f"/v1/jobs/{first}:cancel", headers=A).status_code == 200
        done = wait_until(lambda: _job(c, B, b_job), lambda j: j["status"] in TERMINAL,
                          timeout=300)
        assert done["status"] == "succeeded", done
        started_a = [j for j in (_job(c, A, i) for i in backlog) if j["started_at"] is not None]
        assert all(j["started_at"] >= done["started_at"] for j in started_a), (
            "one of A's backlog started before B's first job")
        for job_id in backlog:
            c.post(f"/v1/jobs/{job_id}:cancel", headers=A)


def test_queued_jobs_quota_is_429_naming_it(server):
    svc = server(workers=1, api_keys=KEYS, tenant_queued_jobs=3)
    with svc.client() as c:
        a_mesh, b_mesh = _upload(c, A), _upload(c, B)
        running = _submit(c, A, a_mesh, **LONG).json()["id"]
        wait_until(lambda: _job(c, A, running), lambda j: j["status"] == "running", timeout=120)
        codes = [_submit(c, A, a_mesh, **FAST).status_code for _ in range(3)]
        assert codes == [202, 202, 202]
        refused = _submit(c, A, a_mesh, **FAST)
        assert refused.status_code == 429, refused.text
        body = refused.json()
        assert body["type"] == "/problems/quota-exceeded" and body["quota"] == "queued_jobs"
        assert body["limit"] == 3 and body["usage"] == 3 and int(refused.headers["retry-after"]) > 0
        # B's own quota is untouched by A's.
        assert _submit(c, B, b_mesh, **FAST).status_code == 202
        c.post(f"/v1/jobs/{running}:cancel", headers=A)


def test_stored_bytes_quota_is_429_naming_it(server):
    svc = server(workers=1, api_keys=KEYS, tenant_stored_bytes=3 * len(STL))
    with svc.client() as c:
        meshes = [binary_stl(box_triangles((3.0 + i, 2.0, 1.0))) for i in range(4)]
        for data in meshes[:3]:
            _upload(c, A, data)
        refused = c.post("/v1/meshes", content=meshes[3],
                         headers={**A, "Content-Type": "model/stl"})
        assert refused.status_code == 429, refused.text
        body = refused.json()
        assert body["quota"] == "stored_bytes" and body["usage"] == 3 * len(STL)
        assert body["limit"] == 3 * len(STL) and refused.headers["retry-after"]
        # The same bytes are B's own to store; and A can make room by deleting.
        _upload(c, B, meshes[0])
        mesh_id = _upload(c, A, meshes[0])  # already A's: no new bytes, still fine
        assert c.delete(f"/v1/meshes/{mesh_id}", headers=A).status_code == 204
        _upload(c, A, meshes[3])
