"""Headers a hostile client controls (issue 11, item 10), against real servers.

Forwarded addresses are believed only from configured proxies; failed key checks are
rate-limited per client; ``Location`` never echoes the ``Host`` header; an empty
``Idempotency-Key`` is refused; ``/v1/solve`` replays say so; with keys configured,
``/metrics`` needs one and ``/readyz`` shows no queue counts.
"""

from __future__ import annotations

import json
import uuid

import pytest

from tests.service_support.api import FAST, upload_id
from tests.service_support.fixtures import client_fixture, server_factory_fixture, service_fixture
from tests.service_support.stl import binary_stl, box_triangles

pytestmark = pytest.mark.server

service = service_fixture(workers=1)
client = client_fixture()
server = server_factory_fixture()

STL = binary_stl(box_triangles())
KEY = "tenant-key-3f0c9a"


def test_forwarded_for_is_ignored_without_trusted_proxies(server):
    svc = server(workers=1, rate_limit_per_s=0.01, rate_limit_burst=2)
    with svc.client() as c:
        codes = [c.get("/v1/jobs", headers={"X-Forwarded-For": f"203.0.113.{i}"}).status_code
                 for i in range(4)]
    # One bucket for the one real client, whatever address it claims.
    assert codes[:2] == [200, 200] and codes[2:] == [429, 429], codes


def test_forwarded_for_is_believed_from_a_configured_proxy(server):
    svc = server(workers=1, rate_limit_per_s=0.01, rate_limit_burst=2,
                 trusted_proxies="127.0.0.1")
    with svc.client() as c:
        codes = [c.get("/v1/jobs", headers={"X-Forwarded-For": f"203.0.113.{i}"}).status_code
                 for i in range(4)]
    assert codes == [200] * 4, codes  # four clients behind the proxy, a bucket each


def test_failed_key_checks_are_rate_limited_per_client(server):
    svc = server(workers=1, api_keys=KEY, auth_failure_rate_per_s=0.01, auth_failure_burst=3)
    with svc.client() as c:
        codes = [c.get("/v1/jobs", headers={"X-API-Key": f"guess-{i}"}).status_code
                 for i in range(5)]
        assert codes == [401, 401, 401, 429, 429], codes
        refused = c.get("/v1/jobs", headers={"X-API-Key": "guess-again"})
        body = refused.json()
        assert body["type"] == "/problems/rate-limited" and "failed API-key" in body["detail"]
        assert int(refused.headers["retry-after"]) >= 1
        # The real tenant is not locked out by someone guessing from the same address.
        assert c.get("/v1/jobs", headers={"X-API-Key": KEY}).status_code == 200


def test_location_is_relative_and_ignores_the_host_header(client):
    response = client.post("/v1/meshes", content=STL,
                           headers={"Content-Type": "model/stl", "Host": "evil.example"})
    assert response.status_code in (200, 201)
    assert response.headers["location"] == f"/v1/meshes/{response.json()['id']}"
    job = client.post("/v1/jobs", json={"mesh_id": response.json()["id"], **FAST},
                      headers={"Host": "evil.example"})
    assert job.status_code == 202
    assert job.headers["location"] == f"/v1/jobs/{job.json()['id']}"
    assert client.get(job.headers["location"]).status_code == 200


def test_location_uses_the_public_base_url(server):
    svc = server(workers=1, public_base_url="https://fixtures.example/api/")
    with svc.client() as c:
        mesh_id = upload_id(c, STL)
        job = c.post("/v1/jobs", json={"mesh_id": mesh_id, **FAST},
                     headers={"Host": "evil.example"})
        assert job.headers["location"] == f"https://fixtures.example/api/v1/jobs/{job.json()['id']}"


def test_an_empty_idempotency_key_is_400(client):
    key = ""  # (a blank one cannot even be sent: HTTP strips header whitespace)
    mesh_id = upload_id(client, STL)
    response = client.post("/v1/jobs", json={"mesh_id": mesh_id, **FAST},
                           headers={"Idempotency-Key": key})
    assert response.status_code == 400, response.text
    assert "Idempotency-Key" in response.json()["detail"]
    solved = client.post("/v1/solve", files={"file": ("p.stl", STL, "model/stl")},
                         data={"params": json.dumps(FAST)}, headers={"Idempotency-Key": key})
    assert solved.status_code == 400, solved.text


def test_solve_replays_say_so(client):
    key = str(uuid.uuid4())
    form = {"files": {"file": ("p.stl", STL, "model/stl")}, "data": {"params": json.dumps(FAST)}}
    first = client.post("/v1/solve", headers={"Idempotency-Key": key}, **form)
    again = client.post("/v1/solve", headers={"Idempotency-Key": key}, **form)
    assert first.status_code in (200, 202) and again.status_code in (200, 202)
    assert "idempotent-replayed" not in first.headers
    assert again.headers["idempotent-replayed"] == "true"
    assert again.json()["id"] == first.json()["id"]


def test_with_keys_metrics_need_one_and_readiness_shows_no_counts(server):
    svc = server(workers=1, api_keys=KEY)  # metrics_require_key left at its default
    with svc.client() as c:
        assert c.get("/metrics").status_code == 401
        assert c.get("/metrics", headers={"X-API-Key": KEY}).status_code == 200
        ready = c.get("/readyz")
        assert ready.status_code == 200
        checks = ready.json()["checks"]
        assert checks["queue"] == "ok" and checks["pool"] == "ok", checks


def test_without_keys_readiness_keeps_its_counts(client):
    checks = client.get("/readyz").json()["checks"]
    assert "queued" in checks["queue"] and "busy" in checks["pool"], checks
