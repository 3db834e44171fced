"""End to end: a job's time_budget_s, validated at submission and honoured by the worker."""

from __future__ import annotations

import numpy as np
import pytest

import fixture_core as fc
from tests import independent as ind
from tests.service_support.api import submit, upload_id, wait_job
from tests.service_support.checks import check_result
from tests.service_support.fixtures import client_fixture, service_fixture
from tests.service_support.stl import binary_stl, box_triangles

pytestmark = pytest.mark.server

service = service_fixture()
client = client_fixture()


@pytest.fixture(scope="module")
def box_data():
    return binary_stl(box_triangles((3.0, 2.0, 1.0), 1))


@pytest.fixture(scope="module")
def box_id(service, box_data):
    with service.client() as c:
        return upload_id(c, box_data)


@pytest.mark.parametrize("bad", [0, -1, 1e9, "soon"])
def test_bad_budget_is_422_naming_the_field(client, box_id, bad):
    response = client.post("/v1/jobs", json={"mesh_id": box_id, "time_budget_s": bad})
    assert response.status_code == 422, response.text
    assert "time_budget_s" in [e["field"] for e in response.json()["errors"]]


def test_nan_budget_is_refused(client, box_id):
    # JSON has no NaN; a client that writes one anyway gets a 4xx, never a job.
    body = '{"mesh_id": "' + box_id + '", "time_budget_s": NaN}'
    response = client.post("/v1/jobs", content=body,
                           headers={"content-type": "application/json"})
    assert 400 <= response.status_code < 500, response.text


def test_budget_must_be_below_the_time_limit(client, box_id):
    response = client.post("/v1/jobs", json={"mesh_id": box_id, "time_budget_s": 30,
                                             "time_limit_s": 20})
    assert response.status_code == 422, response.text
    assert [e["field"] for e in response.json()["errors"]] == ["time_budget_s"]


def test_job_with_a_budget_end_to_end(client, box_id, box_data):
    job = wait_job(client, submit(client, box_id, time_budget_s=0.5, target_candidates=2000,
                                  restarts=1000)["id"])
    assert job["status"] == "succeeded", job["error"]
    result = job["result"]
    budget = result["stats"]["budget"]
    assert budget["seconds"] == 0.5 and budget["reached"] is True
    assert 1 <= budget["starts"] < 1000
    assert job["params"]["time_budget_s"] == 0.5
    # The reported quality is the real one (Qhull on the reported contacts).
    assert ind.hull_quality(ind.fixture_wrenches(result)) == pytest.approx(
        result["fixture"]["quality"], abs=ind.QUALITY_TOL)
    mesh = client.get(f"/v1/jobs/{job['id']}/contact-mesh.stl").content
    check_result(result, fc.parse_stl(box_data), fc.parse_stl(mesh), 7)


def test_job_without_a_budget_keeps_its_params(client, box_id):
    job = submit(client, box_id, target_candidates=2000, restarts=1, upper_bound=False)
    assert "time_budget_s" not in job["params"] or job["params"]["time_budget_s"] is None
    done = wait_job(client, job["id"])
    assert done["status"] == "succeeded", done["error"]
    assert done["result"]["stats"]["budget"]["seconds"] is None
    assert np.isfinite(done["result"]["fixture"]["quality"])
