"""Every job is bounded before it is accepted (issue 11, items 3, 8 and 9), on a real server.

Each refused job must be a ``422`` problem naming the parameter (and, for a size limit, the
limit and the predicted value) *before* ``202``: no job is created. The limits the OpenAPI
document states are the ones written in ``fixture_core.params``.
"""

from __future__ import annotations

import base64
import json

import pytest
import trimesh

from fixture_core import params as P
from service.core.config import (
    INSPECT_BYTES_PER_TRIANGLE,
    WORKER_MEMORY_SHARE,
    Settings,
    machine_memory_bytes,
)
from service.openapi_export import openapi_text
from tests.service_support.api import upload, upload_id
from tests.service_support.fixtures import (
    client_fixture,
    server_factory_fixture,
    service_fixture,
)
from tests.service_support.hostile import PROBLEM_JSON
from tests.service_support.stl import binary_stl

BOX = (30.0, 20.0, 10.0)
BOX_STL = binary_stl(trimesh.creation.box(BOX).triangles)
#: 1 MiB for inspecting an upload: max_triangles becomes 1048 by default.
UPLOAD_MEMORY = 1024 * 1024

# The predicted-memory limit is pinned (8 GiB) so that the cases below do not depend on the
# test machine's memory; its machine-derived default is tested on its own.
service = service_fixture(workers=1, upload_memory_bytes=UPLOAD_MEMORY,
                          job_max_memory_bytes=8 * 2**30)
client = client_fixture()
server_factory = server_factory_fixture()


@pytest.fixture(scope="module")
def box_id(service):
    with service.client() as c:
        return upload_id(c, BOX_STL)


def _problem(response, status: int, type_: str) -> dict:
    assert response.status_code == status, (response.status_code, response.text[:800])
    assert response.headers["content-type"].startswith(PROBLEM_JSON)
    body = response.json()
    assert body["type"] == f"/problems/{type_}", body
    return body


def _job_count(client) -> int:
    response = client.get("/v1/jobs", params={"limit": 200})
    assert response.status_code == 200, response.text
    return len(response.json()["items"])


# -- item 9: accepted with 202 and then failed; now refused before --------------------------

@pytest.mark.parametrize("params, type_, parameter", [
    ({"min_distance": 1e300}, "invalid-parameter", "min_distance"),
    ({"torque_scale": 1e-300}, "invalid-parameter", "torque_scale"),
    ({"fixed": [{"point": [0.0, 0.0, 0.0]}]}, "snap-too-far", "fixed[0].point"),
    ({"fixed": [{"point": [15.0, 0.0, 0.0]}, {"point": [100.0, 0.0, 0.0]}]}, "snap-too-far",
     "fixed[1].point"),
])
def test_late_failures_are_refused_before_202(client, box_id, params, type_, parameter):
    before = _job_count(client)
    body = _problem(client.post("/v1/jobs", json={"mesh_id": box_id, **params}), 422, type_)
    assert body["parameter"] == parameter, body
    assert _job_count(client) == before


def test_a_cone_too_short_to_normalise_is_refused(client, box_id):
    cone = {"direction": [1e-320, 0, 0], "angle_deg": 30}
    body = _problem(client.post("/v1/jobs", json={"mesh_id": box_id,
                                                  "forbidden": {"cones": [cone]}}),
                    422, "validation-error")
    assert [e["field"] for e in body["errors"]] == ["forbidden.cones.0"], body


@pytest.mark.parametrize("value", ["yes", "true", 1, 0, None])
def test_upper_bound_is_a_strict_boolean(client, box_id, value):
    body = _problem(client.post("/v1/jobs", json={"mesh_id": box_id, "upper_bound": value}),
                    422, "validation-error")
    assert [e["field"] for e in body["errors"]] == ["upper_bound"], body


def test_the_solve_route_checks_the_same(client):
    files = {"file": ("box.stl", BOX_STL, "model/stl")}
    body = _problem(client.post("/v1/solve", files=files,
                                data={"params": json.dumps({"min_distance": 1e300})}),
                    422, "invalid-parameter")
    assert body["parameter"] == "min_distance"
    body = _problem(client.post("/v1/solve", files=files,
                                data={"params": json.dumps({"max_edge": 0.01})}),
                    422, "limit-exceeded")
    assert body["limit"] == "max_candidates" and body["setting"] == "job_max_candidates"


def test_a_point_within_the_snap_tolerance_is_accepted(client, box_id):
    # 0.1 mm off a face of a part whose snap tolerance is 2% of 37.4 mm.
    response = client.post("/v1/jobs", json={
        "mesh_id": box_id, "fixed": [{"point": [15.1, 0.0, 0.0]}],
        "target_candidates": 500, "restarts": 1, "kicks": 0, "upper_bound": False})
    assert response.status_code == 202, response.text


# -- item 3: max_edge without a lower bound, and a valid job that outgrew the worker ---------

@pytest.mark.parametrize("params, limit, parameter", [
    ({"max_edge": 0.01}, "max_candidates", "max_edge"),
    ({"target_candidates": 1_000_000, "contacts": 64, "alpha": 0.01}, "max_result_bytes",
     "contacts"),
])
def test_oversized_jobs_are_refused_naming_the_limit(client, box_id, params, limit, parameter):
    before = _job_count(client)
    body = _problem(client.post("/v1/jobs", json={"mesh_id": box_id, **params}), 422,
                    "limit-exceeded")
    assert body["limit"] == limit and body["parameter"] == parameter, body
    assert body["setting"] == f"job_{limit}"
    assert body["predicted"] > body["limit_value"], body
    assert str(body["predicted"]) in body["detail"]
    assert _job_count(client) == before


def test_a_job_predicted_past_the_worker_memory_is_refused(server_factory):
    svc = server_factory(workers=1, worker_memory_bytes=512 * 1024 * 1024)
    with svc.client() as c:
        mesh_id = upload_id(c, BOX_STL)
        body = _problem(c.post("/v1/jobs", json={
            "mesh_id": mesh_id, "target_candidates": 1_000_000, "restarts": 1,
            "upper_bound": False}), 422, "limit-exceeded")
    assert body["limit"] == "max_memory_bytes" and body["setting"] == "job_max_memory_bytes"
    assert body["limit_value"] == 512 * 1024 * 1024 < body["predicted"], body


def test_the_reliability_job_is_still_accepted(client, box_id):
    # Issue 11's measurements use a 100,000-candidate, 64-contact job: within every limit.
    response = client.post("/v1/jobs", json={
        "mesh_id": box_id, "target_candidates": 100_000, "contacts": 64, "alpha": 0.01,
        "restarts": 1, "kicks": 0, "upper_bound": False})
    assert response.status_code == 202, response.text
    job_id = response.json()["id"]
    assert client.post(f"/v1/jobs/{job_id}:cancel").status_code == 200


def test_upload_triangles_follow_the_memory_budget(client):
    limit = UPLOAD_MEMORY // INSPECT_BYTES_PER_TRIANGLE
    mesh = trimesh.creation.box(BOX)
    for _ in range(4):
        mesh = mesh.subdivide()  # 12 * 4^4 = 3072 triangles
    body = _problem(upload(client, binary_stl(mesh.triangles)), 422, "invalid-mesh")
    assert body["reason"] == "too_many_triangles" and body["limit"] == limit, body


# -- item 8: a cursor beyond a database integer ------------------------------------------------

@pytest.mark.parametrize("seq", [str(2**63), str(2**64 + 5), "9" * 40, "-1", "1e3"])
def test_out_of_range_cursors_are_422(client, seq):
    cursor = base64.urlsafe_b64encode(f"v1:{seq}".encode()).decode().rstrip("=")
    body = _problem(client.get("/v1/jobs", params={"cursor": cursor}), 422, "validation-error")
    assert body["errors"][0]["field"] == "cursor"


# -- the limits are written once ---------------------------------------------------------------

def test_openapi_limits_equal_fixture_core_params():
    schema = json.loads(openapi_text())["components"]["schemas"]["JobCreate"]["properties"]
    for name, (lo, hi) in {"contacts": P.CONTACTS, "restarts": P.RESTARTS, "kicks": P.KICKS,
                           "alternatives": P.ALTERNATIVES, "seed": P.SEED,
                           "target_candidates": P.TARGET_CANDIDATES}.items():
        # JSON Schema numbers are doubles: 2^63 - 1 is written as 2^63. ``contacts`` is an
        # integer or "auto": its integer branch carries the range.
        prop = next((b for b in schema[name].get("anyOf", []) if b.get("type") == "integer"),
                    schema[name])
        assert prop["minimum"] == lo, name
        assert prop["maximum"] == pytest.approx(hi, rel=1e-15, abs=0), name
    assert schema["fixed"]["maxItems"] == P.MAX_FIXED
    assert schema["method"]["enum"] == list(P.METHODS)
    assert schema["zones"]["enum"] == list(P.ZONES)
    assert schema["upper_bound"]["type"] == "boolean"
    assert (schema["alpha"]["exclusiveMinimum"], schema["alpha"]["exclusiveMaximum"]) == P.ALPHA
    cone = json.loads(openapi_text())["components"]["schemas"]["Cone"]["properties"]
    assert cone["angle_deg"]["exclusiveMinimum"] == P.CONE_ANGLE_DEG[0]
    assert cone["angle_deg"]["maximum"] == P.CONE_ANGLE_DEG[1]
    forbidden = json.loads(openapi_text())["components"]["schemas"]["Forbidden"]["properties"]
    assert forbidden["faces"]["maxItems"] == P.MAX_FORBIDDEN_FACES
    for kind in ("boxes", "spheres", "cones"):
        assert forbidden[kind]["maxItems"] == P.MAX_FORBIDDEN_SHAPES


def test_worker_memory_default_follows_the_machine_and_the_workers():
    total = machine_memory_bytes()
    assert total > 0
    for workers in (1, 2, 4):
        settings = Settings(workers=workers, _env_file=None)
        assert settings.worker_memory_bytes == int(WORKER_MEMORY_SHARE * total / workers)
        assert settings.job_limits().max_memory_bytes == settings.worker_memory_bytes
    assert Settings(worker_memory_bytes=0, _env_file=None).job_limits().max_memory_bytes == 0
    explicit = Settings(max_triangles=200, upload_memory_bytes=2**30, _env_file=None)
    assert explicit.max_triangles == 200
    assert Settings(_env_file=None).max_triangles == 2**30 // INSPECT_BYTES_PER_TRIANGLE


def test_mesh_geometry_reads_a_stored_file_in_chunks(tmp_path):
    # A mesh stored before its measure was kept: the measure and the snap distances come
    # from the file itself, memory-mapped (binary) or parsed (ASCII).
    from fixture_core import PartMeasure
    from service.storage import mesh_geometry
    from tests.service_support.stl import ascii_stl

    tri = trimesh.creation.box(BOX).subdivide().triangles
    want = PartMeasure.of_triangles(tri)
    for name, data in (("b.stl", binary_stl(tri)), ("a.stl", ascii_stl(tri))):
        path = tmp_path / name
        path.write_bytes(data)
        measure, dist = mesh_geometry(path, {}, [[0.0, 0.0, 0.0], [15.0, 1.0, 1.0],
                                                 [20.0, 0.0, 0.0]])
        assert measure.triangles == want.triangles
        assert measure.area == pytest.approx(want.area, rel=1e-6)
        assert measure.edge_sq == pytest.approx(want.edge_sq, rel=1e-6)
        # Box geometry: the centre is 5 from the nearest face, the others 0 and 5 outside.
        assert dist == pytest.approx([5.0, 0.0, 5.0], abs=1e-5)
        stored, none = mesh_geometry(path, {"measure": want.to_dict()}, [])
        assert stored == want and len(none) == 0
