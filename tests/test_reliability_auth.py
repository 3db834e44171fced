"""Access control end to end: API keys, tenant isolation, rate limits, request ids, logs.

A live server with two keys (``alpha`` and ``beta``): every ``/v1`` route needs one, each
tenant sees only its own meshes and jobs (another tenant's are ``404``, also in lists), the
same bytes uploaded by both are each tenant's own, and neither key ever reaches the log.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys

import pytest

from service.__main__ import access_policy, is_loopback
from service.core.config import Settings
from service.core.security import KeyRing, TokenBucketLimiter
from tests.service_support.api import FAST, wait_job
from tests.service_support.hostile import BOX_STL, PROBLEM_JSON
from tests.service_support.server import REPO, ServiceProcess
from tests.service_support.stl import binary_stl, box_triangles

pytestmark = pytest.mark.server

ALPHA, BETA = "alpha-4c1f0e9d-key", "beta-77a2b6c1-key"
A = {"Authorization": f"Bearer {ALPHA}"}
B = {"X-API-Key": BETA}


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    proc = ServiceProcess(tmp_path_factory.mktemp("auth") / "data", workers=1,
                          api_keys=f"{ALPHA},{BETA}", metrics_require_key="true",
                          auth_failure_burst=1000).start()
    yield proc
    proc.stop()


@pytest.fixture
def client(service):
    with service.client() as c:
        yield c


@pytest.fixture(scope="module")
def alpha_job(service):
    """A mesh and a finished job of tenant alpha."""
    with service.client() as c:
        mesh = c.post("/v1/meshes?units=mm", content=BOX_STL,
                      headers={**A, "Content-Type": "model/stl"})
        assert mesh.status_code == 201, mesh.text
        job = c.post("/v1/jobs", json={"mesh_id": mesh.json()["id"], **FAST}, headers=A)
        assert job.status_code == 202, job.text
        done = wait_job(_Authed(c, A), job.json()["id"])
        assert done["status"] == "succeeded", done
    return {"mesh_id": mesh.json()["id"], "job_id": done["id"]}


class _Authed:
    """An httpx client that adds headers to every request (for the polling helpers)."""

    def __init__(self, client, headers):
        self.client, self.headers = client, headers

    def get(self, url, **kw):
        return self.client.get(url, headers={**self.headers, **kw.pop("headers", {})}, **kw)


V1_ROUTES = [
    ("POST", "/v1/meshes"), ("GET", "/v1/meshes/" + "0" * 64), ("GET", "/v1/meshes/x/stl"),
    ("DELETE", "/v1/meshes/" + "0" * 64), ("POST", "/v1/jobs"), ("GET", "/v1/jobs"),
    ("GET", "/v1/jobs/x"), ("POST", "/v1/jobs/x:cancel"), ("GET", "/v1/jobs/x/contact-mesh.stl"),
    ("POST", "/v1/solve"), ("GET", "/v1/nothing-here"),
]


@pytest.mark.parametrize(("method", "path"), V1_ROUTES)
@pytest.mark.parametrize("headers", [{}, {"Authorization": "Bearer wrong"},
                                     {"X-API-Key": ALPHA + "x"}, {"Authorization": ALPHA}],
                         ids=["none", "wrong-bearer", "wrong-x-api-key", "no-scheme"])
def test_v1_needs_a_valid_key(client, method, path, headers):
    response = client.request(method, path, headers=headers)
    assert response.status_code == 401, response.text
    assert response.headers["content-type"].startswith(PROBLEM_JSON)
    assert response.headers["www-authenticate"].startswith("Bearer")
    body = response.json()
    assert body["type"] == "/problems/unauthorized" and body["status"] == 401
    assert body["request_id"] == response.headers["x-request-id"]


def test_health_and_readiness_stay_open_and_metrics_need_a_key(client):
    assert client.get("/healthz").status_code == 200
    assert client.get("/readyz").status_code == 200
    assert client.get("/metrics").status_code == 401
    assert client.get("/metrics", headers=B).status_code == 200


def test_both_header_forms_work(client):
    assert client.get("/v1/jobs", headers=A).status_code == 200
    assert client.get("/v1/jobs", headers={"X-API-Key": ALPHA}).status_code == 200
    assert client.get("/v1/jobs", headers={"Authorization": f"bearer {BETA}"}).status_code == 200


def test_another_tenant_sees_nothing(client, alpha_job):
    mesh_id, job_id = alpha_job["mesh_id"], alpha_job["job_id"]
    assert client.get(f"/v1/meshes/{mesh_id}", headers=A).status_code == 200
    for method, path in [("GET", f"/v1/meshes/{mesh_id}"), ("GET", f"/v1/meshes/{mesh_id}/stl"),
                         ("DELETE", f"/v1/meshes/{mesh_id}"), ("GET", f"/v1/jobs/{job_id}"),
                         ("POST", f"/v1/jobs/{job_id}:cancel"),
                         ("GET", f"/v1/jobs/{job_id}/contact-mesh.stl"),
                         ("GET", f"/v1/jobs/{job_id}/contact-mesh.ply")]:
        response = client.request(method, path, headers=B)
        assert response.status_code == 404, (method, path, response.text)
        assert response.json()["type"] in ("/problems/mesh-not-found", "/problems/job-not-found")
    # The 404 for alpha's job reads exactly like the 404 for a job that never existed.
    theirs = client.get(f"/v1/jobs/{job_id}", headers=B).json()
    nobody = client.get("/v1/jobs/00000000-0000-0000-0000-000000000000", headers=B).json()
    assert {k for k in theirs if k not in ("detail", "instance", "job_id", "request_id")} == \
        {k for k in nobody if k not in ("detail", "instance", "job_id", "request_id")}
    # Lists: empty for beta, also when filtering by alpha's mesh.
    assert client.get("/v1/jobs", headers=B).json()["items"] == []
    assert client.get("/v1/jobs", params={"mesh_id": mesh_id}, headers=B).json()["items"] == []
    assert [j["id"] for j in client.get("/v1/jobs", headers=A).json()["items"]] == [job_id]
    # A job on someone else's mesh: the mesh does not exist for beta.
    response = client.post("/v1/jobs", json={"mesh_id": mesh_id, **FAST}, headers=B)
    assert response.status_code == 422
    assert response.json()["errors"][0]["field"] == "mesh_id"
    # Alpha's data is untouched by beta's attempts.
    assert client.get(f"/v1/meshes/{mesh_id}", headers=A).status_code == 200
    assert client.get(f"/v1/jobs/{job_id}", headers=A).json()["status"] == "succeeded"


def test_same_bytes_are_each_tenants_own(client, alpha_job):
    mesh_id = alpha_job["mesh_id"]
    # Beta's first upload of bytes alpha has: a fresh 201 with beta's own declared units.
    response = client.post("/v1/meshes?units=in", content=BOX_STL,
                           headers={**B, "Content-Type": "model/stl"})
    assert response.status_code == 201, response.text
    assert response.json()["id"] == mesh_id and response.json()["units"] == "in"
    assert response.headers["location"].endswith(mesh_id)
    # A fresh mesh reads the same (status code and members) as the shared one.
    other = client.post("/v1/meshes", content=binary_stl(box_triangles((5.0, 1.0, 1.0), 1)),
                        headers={**B, "Content-Type": "model/stl"})
    assert other.status_code == 201 and set(other.json()) == set(response.json())
    # Alpha still has its units; beta's second upload is the usual 200.
    assert client.get(f"/v1/meshes/{mesh_id}", headers=A).json()["units"] == "mm"
    again = client.post("/v1/meshes", content=BOX_STL, headers={**B, "Content-Type": "model/stl"})
    assert again.status_code == 200
    # Beta's job on it works and is beta's; beta deleting it leaves alpha's copy alone.
    job = client.post("/v1/jobs", json={"mesh_id": mesh_id, **FAST}, headers=B)
    assert job.status_code == 202, job.text
    wait_job(_Authed(client, B), job.json()["id"])
    assert client.delete(f"/v1/meshes/{mesh_id}", headers=B).status_code == 204
    assert client.get(f"/v1/meshes/{mesh_id}", headers=B).status_code == 404
    download = client.get(f"/v1/meshes/{mesh_id}/stl", headers=A)
    assert download.status_code == 200 and download.content == BOX_STL
    assert client.get(f"/v1/jobs/{job.json()['id']}", headers=A).status_code == 404


def test_solve_in_one_call_belongs_to_the_caller(client):
    data = binary_stl(box_triangles((2.5, 1.5, 1.0), 1))
    response = client.post("/v1/solve", files={"file": ("s.stl", data, "model/stl")},
                           data={"params": json.dumps(FAST)}, headers=B)
    assert response.status_code in (200, 202), response.text
    job = response.json()
    assert client.get(f"/v1/jobs/{job['id']}", headers=B).status_code == 200
    assert client.get(f"/v1/jobs/{job['id']}", headers=A).status_code == 404
    assert client.get(f"/v1/meshes/{job['mesh_id']}", headers=A).status_code == 404
    assert client.get(f"/v1/meshes/{job['mesh_id']}", headers=B).status_code == 200
    wait_job(_Authed(client, B), job["id"])


def test_idempotency_keys_are_per_tenant(client, alpha_job):
    mesh = client.post("/v1/meshes", content=BOX_STL, headers={**B, "Content-Type": "model/stl"})
    assert mesh.status_code in (200, 201)
    body = {"mesh_id": alpha_job["mesh_id"], **FAST, "seed": 7}
    first = client.post("/v1/jobs", json=body, headers={**A, "Idempotency-Key": "order-1"})
    second = client.post("/v1/jobs", json=body, headers={**B, "Idempotency-Key": "order-1"})
    assert first.status_code == second.status_code == 202
    assert first.json()["id"] != second.json()["id"]
    replay = client.post("/v1/jobs", json=body, headers={**A, "Idempotency-Key": "order-1"})
    assert replay.json()["id"] == first.json()["id"]


def test_logs_are_json_lines_with_request_ids_and_no_keys(client, service, alpha_job):
    response = client.get("/v1/jobs/nope", headers={**A, "X-Request-ID": "trace-me-1"})
    assert response.headers["x-request-id"] == "trace-me-1"
    client.get("/v1/jobs", headers={"Authorization": "Bearer not-a-key-s3cret"})
    text = service.log_text()
    assert ALPHA not in text and BETA not in text and "not-a-key-s3cret" not in text
    records = [json.loads(line) for line in text.splitlines() if line.startswith("{")]
    assert records and all({"time", "level", "logger", "message"} <= set(r) for r in records)
    mine = [r for r in records if r.get("request_id") == "trace-me-1"]
    assert mine and mine[-1]["logger"] == "service.access" and mine[-1]["status"] == 404
    alpha_owner = hashlib.sha256(ALPHA.encode()).hexdigest()[:16]
    assert mine[-1]["owner"] == alpha_owner
    assert any("API keys required" in r["message"] for r in records)


def test_key_file_of_sha256_digests(tmp_path):
    key = "gamma-from-a-file"
    key_file = tmp_path / "keys.sha256"
    key_file.write_text(f"# fixture-service keys\n{hashlib.sha256(key.encode()).hexdigest()}\n")
    proc = ServiceProcess(tmp_path / "data", workers=1, api_key_file=key_file,
                          rate_limit_per_s=1, rate_limit_burst=3).start()
    try:
        with proc.client() as c:
            assert c.get("/v1/jobs").status_code == 401
            ok = {"Authorization": f"Bearer {key}"}
            statuses = [c.get("/v1/jobs", headers=ok).status_code for _ in range(12)]
            # Burst of 3, one more a second: some of a dozen back-to-back requests are 429.
            assert statuses[:3] == [200, 200, 200] and 429 in statuses, statuses
            limited = c.get("/v1/jobs", headers=ok)
            if limited.status_code == 429:
                assert int(limited.headers["retry-after"]) >= 1
                assert limited.json()["type"] == "/problems/rate-limited"
            assert c.get("/healthz").status_code == 200  # never limited
    finally:
        proc.stop()
    assert key not in proc.log_text()


def test_rate_limit_is_per_key():
    limiter = TokenBucketLimiter(rate=1.0, burst=2)
    assert [limiter.take("a") for _ in range(2)] == [0.0, 0.0]
    assert limiter.take("a") > 0 and limiter.take("b") == 0.0
    assert TokenBucketLimiter.retry_after(0.01) == "1"


def test_key_ring_compares_digests():
    ring = KeyRing({hashlib.sha256(b"k1").hexdigest()})
    assert ring.owner_of("k1") == hashlib.sha256(b"k1").hexdigest()[:16]
    assert ring.owner_of("k2") is None and ring.owner_of("") is None
    assert not KeyRing(()).enabled


def test_without_keys_only_loopback_unless_explicitly_allowed(tmp_path):
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("10.1.2.3")
    assert "loopback" in access_policy(Settings(host="127.0.0.1", _env_file=None))
    with pytest.raises(SystemExit):
        access_policy(Settings(host="0.0.0.0", _env_file=None))
    assert "ALLOW_REMOTE" in access_policy(
        Settings(host="0.0.0.0", allow_remote_without_keys=True, _env_file=None))
    assert "API keys required" in access_policy(
        Settings(host="0.0.0.0", api_keys=["k"], _env_file=None))
    # The real command refuses to start (it never binds the address).
    env = {k: v for k, v in os.environ.items() if not k.startswith("FIXTURE_")}
    env.update(FIXTURE_HOST="0.0.0.0", FIXTURE_PORT="0", FIXTURE_DATA_DIR=str(tmp_path / "d"))
    done = subprocess.run([sys.executable, "-m", "service"], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode != 0
    assert "refusing to listen on 0.0.0.0 without API keys" in done.stderr
    assert not (tmp_path / "d").exists()  # nothing was started


def test_loopback_without_keys_says_so_at_start_up(tmp_path):
    proc = ServiceProcess(tmp_path / "data", workers=1).start()
    try:
        with proc.client() as c:
            assert c.get("/v1/jobs").status_code == 200
    finally:
        proc.stop()
    assert "no API keys configured" in proc.log_text()
    assert "loopback 127.0.0.1 only" in proc.log_text()
