"""No 500 from input (issue 11, item 8), and what an unexpected failure looks like.

Each hostile request below once got a 500 (or a cut response) from a real server. The last
test injects an exception into every route of a real server process
(``tests.service_support.faulty``) and checks that the client gets a problem+json carrying
the request id, and that the traceback is logged once, as one JSON line.
"""

from __future__ import annotations

import asyncio
import base64
import json

import httpx
import pytest

from tests.service_support.api import FAST, submit, upload, upload_id, wait_job
from tests.service_support.fixtures import client_fixture, server_factory_fixture, service_fixture
from tests.service_support.stl import binary_stl, box_triangles

service = service_fixture(workers=1)
client = client_fixture()
server = server_factory_fixture()

PROBLEM = "application/problem+json"


def _problem(response: httpx.Response, status: int) -> dict:
    assert response.status_code == status, (response.status_code, response.text[:300])
    assert response.headers["content-type"].startswith(PROBLEM), response.headers
    body = response.json()
    assert body["status"] == status and body["request_id"] == response.headers["x-request-id"]
    return body


@pytest.mark.parametrize("path", ["/static/index.html%00.js", "/static/" + "a/" * 3000,
                                  "/static/..%2f..%2fpyproject.toml", "/static/%ff%fe",
                                  "/static/vendor/../../main.py"])
def test_hostile_static_paths_are_404(client, path):
    assert _problem(client.get(path), 404)["type"] == "/problems/not-found"


def test_static_files_are_still_served(client):
    response = client.get("/static/app.js")
    assert response.status_code == 200 and response.headers["content-type"].startswith(
        "text/javascript")


@pytest.mark.parametrize("length", [257, 300, 5000])
def test_overlong_multipart_boundary_is_400_naming_it(client, length):
    boundary = "b" * length
    body = f"--{boundary}\r\nContent-Disposition: form-data; name=\"file\"\r\n\r\nx\r\n--{boundary}--\r\n"
    response = client.post("/v1/meshes", content=body.encode(),
                           headers={"Content-Type": f"multipart/form-data; boundary={boundary}"})
    assert "boundary" in _problem(response, 400)["detail"]


@pytest.mark.parametrize("value", [2**63, 2**64 + 5, 10**40, -(2**63) - 1])
def test_cursor_with_a_huge_integer_is_a_validation_problem(client, value):
    cursor = base64.urlsafe_b64encode(json.dumps([value, "x"]).encode()).decode().rstrip("=")
    for text in (cursor, str(value)):
        assert _problem(client.get("/v1/jobs", params={"cursor": text}), 422)["errors"]


def test_download_racing_its_delete_is_whole_or_404(service):
    """Download and DELETE of a fresh mesh, at once, many times: 200 with every byte or 404."""

    async def race() -> dict:
        seen: dict = {}
        async with httpx.AsyncClient(base_url=service.base_url, timeout=60) as c:
            for i in range(120):
                data = binary_stl(box_triangles((3.0 + i * 1e-3, 2.0, 1.0), subdivisions=3))
                mesh_id = (await c.post("/v1/meshes", content=data,
                                        headers={"Content-Type": "model/stl"})).json()["id"]
                got, deleted = await asyncio.gather(c.get(f"/v1/meshes/{mesh_id}/stl"),
                                                    c.delete(f"/v1/meshes/{mesh_id}"))
                assert deleted.status_code == 204, deleted.text
                if got.status_code == 200:
                    assert got.content == data  # never cut short
                else:
                    _problem(got, 404)
                seen[got.status_code] = seen.get(got.status_code, 0) + 1
        return seen

    seen = asyncio.run(race())
    assert set(seen) <= {200, 404}, seen


@pytest.mark.parametrize("header, status, code", [
    ("bytes=999999-", 416, "range-not-satisfiable"),
    ("lines=1-2", 400, "bad-range"),
    ("bytes=5-2", 400, "bad-range"),
])
def test_bad_ranges_are_problems(client, header, status, code):
    mesh_id = upload_id(client, binary_stl(box_triangles()))
    response = client.get(f"/v1/meshes/{mesh_id}/stl", headers={"Range": header})
    body = _problem(response, status)
    assert body["type"] == f"/problems/{code}"
    if status == 416:
        assert response.headers["content-range"] == f"bytes */{body['size']}"


def test_a_good_range_still_gets_206(client):
    data = binary_stl(box_triangles())
    mesh_id = upload_id(client, data)
    response = client.get(f"/v1/meshes/{mesh_id}/stl", headers={"Range": "bytes=10-19"})
    assert response.status_code == 206 and response.content == data[10:20]


def _route_requests(mesh_id: str, job_id: str) -> dict:
    """One well-formed request per route: (method, path template) -> (url, kwargs)."""
    stl = binary_stl(box_triangles())
    raw = {"content": stl, "headers": {"Content-Type": "model/stl"}}
    job = f"/v1/jobs/{job_id}"
    return {
        ("POST", "/v1/meshes"): ("/v1/meshes", raw),
        ("GET", "/v1/meshes/{mesh_id}"): (f"/v1/meshes/{mesh_id}", {}),
        ("GET", "/v1/meshes/{mesh_id}/stl"): (f"/v1/meshes/{mesh_id}/stl", {}),
        ("GET", "/v1/meshes/{mesh_id}/triangles.stl"): (f"/v1/meshes/{mesh_id}/triangles.stl",
                                                         {}),
        ("DELETE", "/v1/meshes/{mesh_id}"): (f"/v1/meshes/{mesh_id}", {}),
        ("POST", "/v1/jobs"): ("/v1/jobs", {"json": {"mesh_id": mesh_id, **FAST}}),
        ("GET", "/v1/jobs"): ("/v1/jobs", {}),
        ("GET", "/v1/jobs/{job_id}"): (job, {}),
        ("POST", "/v1/jobs/{job_id}:cancel"): (f"{job}:cancel", {}),
        ("DELETE", "/v1/jobs/{job_id}"): (job, {}),
        ("GET", "/v1/jobs/{job_id}/contact-mesh.stl"): (f"{job}/contact-mesh.stl", {}),
        ("GET", "/v1/jobs/{job_id}/contact-mesh.ply"): (f"{job}/contact-mesh.ply", {}),
        ("GET", "/v1/jobs/{job_id}/result.glb"): (f"{job}/result.glb", {}),
        ("GET", "/v1/jobs/{job_id}/result.ply"): (f"{job}/result.ply", {}),
        ("GET", "/v1/jobs/{job_id}/regions.csv"): (f"{job}/regions.csv", {}),
        ("GET", "/v1/jobs/{job_id}/source-faces.csv"): (f"{job}/source-faces.csv", {}),
        ("GET", "/v1/jobs/{job_id}/result"): (f"{job}/result", {}),
        ("GET", "/v1/jobs/{job_id}/events"): (f"{job}/events", {}),
        ("GET", "/v1/jobs/{job_id}/view"): (f"{job}/view", {}),
        ("POST", "/v1/jobs/{job_id}/webhook:retry"): (f"{job}/webhook:retry", {}),
        ("POST", "/v1/jobs/{job_id}/regions"): (f"{job}/regions", {"json": {"alpha": 0.5}}),
        ("GET", "/v1/jobs/{job_id}/regions"): (f"{job}/regions", {}),
        ("GET", "/v1/jobs/{job_id}/regions/{regions_id}"): (f"{job}/regions/0.5", {}),
        ("GET", "/v1/jobs/{job_id}/regions/{regions_id}/regions.csv"): (
            f"{job}/regions/0.5/regions.csv", {}),
        ("POST", "/v1/evaluations"): ("/v1/evaluations", {"json": {
            "mesh_id": mesh_id, "contacts": [0, 2, 4, 6, 8, 10, 11]}}),
        ("GET", "/v1/webhooks/secret"): ("/v1/webhooks/secret", {}),
        ("GET", "/docs"): ("/docs", {}),
        ("GET", "/redoc"): ("/redoc", {}),
        ("GET", "/docs/assets/{name}"): ("/docs/assets/swagger-ui.css", {}),
        ("POST", "/v1/solve"): ("/v1/solve", raw),
        ("GET", "/healthz"): ("/healthz", {}),
        ("GET", "/readyz"): ("/readyz", {}),
        ("GET", "/metrics"): ("/metrics", {}),
        ("GET", "/problems/{code}"): ("/problems/not-found", {}),
        ("GET", "/"): ("/", {}),
        ("GET", "/static/{path:path}"): ("/static/app.js", {}),
    }


def _service_routes() -> set:
    """Every route of every module in ``service.api.routes``: a new module cannot be missed."""
    import importlib
    import pkgutil

    from fastapi.routing import APIRoute

    import service.api.routes as package

    modules = [importlib.import_module(f"{package.__name__}.{m.name}")
               for m in pkgutil.iter_modules(package.__path__)]
    return {(method, route.path)
            for module in modules if hasattr(module, "router")
            for route in module.router.routes if isinstance(route, APIRoute)
            for method in route.methods}


def test_an_exception_in_any_route_is_a_problem_with_its_request_id_logged_once(server):
    proc = server(module="tests.service_support.faulty", workers=1)
    with proc.client() as c:
        mesh_id = upload_id(c, binary_stl(box_triangles()))
        job_id = submit(c, mesh_id, **FAST)["id"]
        assert wait_job(c, job_id)["status"] == "succeeded"
        requests = _route_requests(mesh_id, job_id)
        assert set(requests) == _service_routes(), "a route without a fault-injection request"
        ids = {}
        for (method, template), (url, kwargs) in requests.items():
            headers = {**kwargs.pop("headers", {}), "X-Inject-Fault": "1"}
            response = c.request(method, url, headers=headers, **kwargs)
            body = _problem(response, 500)
            assert body["type"] == "/problems/internal-error", (template, body)
            assert "Traceback" not in response.text and "InjectedFault" not in response.text
            ids[body["request_id"]] = template
        # Without the header the same server answers normally: the fault is the request's.
        assert c.get("/healthz").status_code == 200
        assert upload(c, binary_stl(box_triangles())).status_code in (200, 201)
    proc.stop()
    lines = [json.loads(line) for line in proc.log_text().splitlines() if line.startswith("{")]
    for request_id, template in ids.items():
        logged = [r for r in lines if r.get("request_id") == request_id and "exc" in r]
        assert len(logged) == 1, (template, logged)
        assert "InjectedFault" in logged[0]["exc"] and logged[0]["level"] == "error"
    text = proc.log_text()
    assert not [line for line in text.splitlines() if line.startswith("Traceback")], text[-2000:]
