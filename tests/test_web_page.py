"""The web page's HTTP side, no browser needed: the page, its static files and headers."""

from __future__ import annotations

import pytest

from tests.service_support.fixtures import client_fixture, service_fixture

pytestmark = pytest.mark.server

service = service_fixture(workers=1)
client = client_fixture()


def test_unknown_job_view_is_a_404_problem(client):
    response = client.get("/v1/jobs/no-such-job/view")
    assert response.status_code == 404
    assert response.headers["content-type"] == "application/problem+json"


def test_page_headers_forbid_inline_and_remote_scripts(client):
    response = client.get("/")
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/html")
    csp = response.headers["content-security-policy"]
    assert "script-src 'self'" in csp and "default-src 'self'" in csp
    for path in ("/static/app.js", "/static/vendor/three.module.min.js",
                 "/static/vendor/OrbitControls.js", "/static/vendor/STLLoader.js",
                 "/static/vendor/LICENSE", "/static/style.css"):
        assert client.get(path).status_code == 200, path
    assert client.get("/static/vendor/LICENSE").text.startswith("The MIT License")
    assert client.get("/static/../main.py").status_code == 404
    assert client.get("/static/%2e%2e/main.py").status_code == 404
    assert client.get("/static/%2e%2e/api/deps.py").status_code == 404
    assert client.get("/static/nothing.js").status_code == 404


def test_the_view_page_is_the_same_page(client):
    from tests.service_support.api import FAST, submit, upload_id, wait_job
    from tests.service_support.stl import binary_stl, box_triangles

    mesh_id = upload_id(client, binary_stl(box_triangles((3.0, 2.0, 1.0), 1)))
    job = wait_job(client, submit(client, mesh_id, **FAST)["id"])
    response = client.get(f"/v1/jobs/{job['id']}/view")
    assert response.status_code == 200
    assert response.text == client.get("/").text
    assert '<script type="module" src="/static/app.js">' in response.text
