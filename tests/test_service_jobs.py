"""End to end: jobs from submission to result, their validation, listing and downloads."""

from __future__ import annotations

import io

import numpy as np
import pytest
import trimesh

import fixture_core as fc
from tests import independent as ind
from tests.service_support.api import FAST, submit, upload_id, wait_job
from tests.service_support.checks import check_result
from tests.service_support.fixtures import client_fixture, service_fixture
from tests.service_support.stl import binary_stl, box_triangles, paper_box_stl, shared_mesh_params

pytestmark = pytest.mark.server

service = service_fixture()
client = client_fixture()


def contact_mesh(client, job_id: str) -> np.ndarray:
    response = client.get(f"/v1/jobs/{job_id}/contact-mesh.stl")
    assert response.status_code == 200 and response.headers["content-type"] == "model/stl"
    return fc.parse_stl(response.content)


def run_and_check(client, data: bytes, **params) -> dict:
    """Upload, run to success, and check the result against the file and contact mesh."""
    mesh_id = upload_id(client, data)
    job = wait_job(client, submit(client, mesh_id, **params)["id"])
    assert job["status"] == "succeeded", job["error"]
    check_result(job["result"], fc.parse_stl(data), contact_mesh(client, job["id"]),
                 params.get("contacts", 7))
    return job


@pytest.fixture(scope="module")
def box_id(service):
    with service.client() as c:
        return upload_id(c, binary_stl(box_triangles((3.0, 2.0, 1.0), 1)))


def test_job_runs_to_a_consistent_result(client):
    job = run_and_check(client, paper_box_stl(), target_candidates=4000, restarts=2,
                        alternatives=1, upper_bound=True)
    result = job["result"]
    assert job["attempts"] == 1 and job["error"] is None
    assert job["created_at"] <= job["started_at"] <= job["finished_at"]
    assert result["fixture"]["form_closure"] and result["fixture"]["quality"] > 0
    assert result["upper_bound"] >= result["fixture"]["quality"]
    assert result["icr"]["regions"], "the box must have non-empty ICRs"
    # The promise over HTTP: fixtures drawn anywhere on the regions (the downloaded contact
    # mesh's triangles and the whole faces of the uploaded file) keep the minimum quality.
    download = client.get(f"/v1/jobs/{job['id']}/contact-mesh.stl").content
    regions = ind.region_triangles(result, ind.stl_triangles(paper_box_stl()),
                                   ind.stl_triangles(download), normals="face")
    W = ind.sample_fixtures(result, regions, 2000, np.random.default_rng(0))
    q = ind.qualities(W)
    assert q.min() >= result["icr"]["min_quality"] - ind.QUALITY_TOL_FLOAT32, q.min()
    assert job["params"]["restarts"] == 2 and job["params"]["time_limit_s"] > 0
    assert job["progress"]["phase"] and isinstance(job["progress"]["worker_pid"], int)


def test_result_is_the_core_result_unchanged(client):
    tri = box_triangles((3.0, 2.0, 1.0), 1)
    job = run_and_check(client, binary_stl(tri), **FAST, seed=7)
    expected = fc.solve(binary_stl(tri), **FAST, seed=7).to_dict()
    got = job["result"]
    for key in ("fixture", "icr", "frame", "mesh"):
        assert got[key] == expected[key], key
    assert set(got) == set(expected)


#: What each shared mesh must give with the FAST job (seen by solving each one once with the
#: library): every one succeeds; the sphere only through its facets, flagged nearly symmetric.
SHARED_OUTCOMES = {
    "adis16480.stl": "holds",
    "cast_manifold.stl": "holds",
    "cube_7_8.stl": "holds",
    "fanuc_link3.stl": "holds",
    "featuretype.stl": "holds",
    "idler_riser.stl": "holds",
    "nist_ctc03.stl": "holds",
    "nist_ctc05.stl": "holds",
    "sphere.stl": "nearly_symmetric",
}
MIN_QUALITY = 0.05  # the solver's default floor, below which it warns "nearly symmetric"


@pytest.mark.parametrize("path", shared_mesh_params())
def test_shared_mesh_job_gives_its_outcome(client, path):
    assert path.name in SHARED_OUTCOMES, f"no expected outcome recorded for {path.name}"
    data = path.read_bytes()
    mesh_id = upload_id(client, data)
    job = wait_job(client, submit(client, mesh_id, **FAST)["id"])
    assert job["status"] == "succeeded", job
    result = job["result"]
    check_result(result, fc.parse_stl(data), contact_mesh(client, job["id"]))
    symmetric = [w for w in result["warnings"] if "symmetric" in str(w)]
    if SHARED_OUTCOMES[path.name] == "nearly_symmetric":
        assert symmetric, result["warnings"]
        assert 0 < result["fixture"]["quality"] < MIN_QUALITY
        assert result["weakest_twist"]["kind"] == "rotation"
    else:
        assert not symmetric, result["warnings"]
        assert result["fixture"]["quality"] >= MIN_QUALITY


def test_fixed_and_forbidden_constraints_reach_the_solver(client):
    data = binary_stl(box_triangles((3.0, 2.0, 1.0), 1))
    mesh_id = upload_id(client, data)
    tri = fc.parse_stl(data)
    top = [i for i, t in enumerate(tri) if np.allclose(t[:, 2], 0.5)]
    job = wait_job(client, submit(client, mesh_id, **FAST, fixed=[top[0]],
                                  forbidden={"faces": top[1:]})["id"])
    assert job["status"] == "succeeded", job["error"]
    contacts = job["result"]["fixture"]["contacts"]
    assert [c["face"] for c in contacts if c["fixed"]] == [top[0]]
    assert not {c["face"] for c in contacts if not c["fixed"]} & set(top[1:])
    check_result(job["result"], tri, contact_mesh(client, job["id"]))


def test_contacts_auto_and_warning_objects_reach_the_client(client):
    # An open box: the mesh body and the result both carry the open_mesh warning object.
    tri = box_triangles((3.0, 2.0, 1.0), 1)[:-1]
    mesh_id = upload_id(client, binary_stl(tri))
    mesh = client.get(f"/v1/meshes/{mesh_id}").json()
    assert [w["code"] for w in mesh["warnings"]] == ["open_mesh"]
    job = wait_job(client, submit(client, mesh_id, **{**FAST, "contacts": "auto"})["id"])
    assert job["status"] == "succeeded", job["error"]
    assert job["params"]["contacts"] == "auto"
    result = job["result"]
    tried = result["contacts_tried"]
    assert tried[-1]["contacts"] == len(result["fixture"]["contacts"]) >= 7
    assert all(set(w) >= {"code", "message"} for w in result["warnings"])
    assert "open_mesh" in [w["code"] for w in result["warnings"]]
    assert result["stats"]["failed_restarts"] == []


def test_ply_contact_mesh_matches_the_stl(client, box_id):
    job = wait_job(client, submit(client, box_id, **FAST)["id"])
    stl = contact_mesh(client, job["id"])
    response = client.get(f"/v1/jobs/{job['id']}/contact-mesh.ply")
    assert response.status_code == 200
    ply = trimesh.load(io.BytesIO(response.content), file_type="ply", process=False)
    np.testing.assert_allclose(ply.triangles, stl, atol=1e-6)


def test_submission_answer_has_location_and_retry_after(client, box_id):
    response = client.post("/v1/jobs", json={"mesh_id": box_id, **FAST})
    assert response.status_code == 202
    job = response.json()
    assert response.headers["location"].endswith(f"/v1/jobs/{job['id']}")
    assert int(response.headers["retry-after"]) >= 1
    assert job["status"] in ("queued", "running") and job["result"] is None
    done = wait_job(client, job["id"])
    final = client.get(f"/v1/jobs/{job['id']}")
    assert done["status"] == "succeeded" and "retry-after" not in final.headers


MESH = "0" * 64


@pytest.mark.parametrize(
    "params, field",
    [
        ({"alpha": 1.0}, "alpha"),
        ({"alpha": 0}, "alpha"),
        ({"contacts": 6}, "contacts"),
        ({"contacts": "many"}, "contacts"),
        ({"contacts": 7.5}, "contacts"),
        ({"restarts": 0}, "restarts"),
        ({"restarts": 10_000}, "restarts"),
        ({"alternatives": 1000}, "alternatives"),
        ({"method": "magic"}, "method"),
        ({"min_distance": -1}, "min_distance"),
        ({"fixed": [{"point": [0, 0]}]}, "fixed.0.point"),
        ({"fixed": [{"face": -1}]}, "fixed.0.face"),
        ({"fixed": ["x"]}, "fixed.0"),
        ({"forbidden": {"boxes": [{"min": [1, 1, 1], "max": [0, 0, 0]}]}}, "forbidden.boxes.0"),
        ({"forbidden": {"cones": [{"direction": [0, 0, 0], "angle_deg": 10}]}},
         "forbidden.cones.0"),
        ({"forbidden": {"spheres": [{"center": [0, 0, 0], "radius": 0}]}},
         "forbidden.spheres.0.radius"),
        ({"restart": 3}, "restart"),
        ({"time_limit_s": 0}, "time_limit_s"),
    ],
)
def test_field_errors_are_422_naming_the_field(client, box_id, params, field):
    response = client.post("/v1/jobs", json={"mesh_id": box_id, **params})
    assert response.status_code == 422, response.text
    body = response.json()
    assert body["type"] == "/problems/validation-error"
    assert field in [e["field"] for e in body["errors"]], body


@pytest.mark.parametrize(
    "params, field",
    [
        ({"fixed": [48]}, "fixed.0"),
        ({"fixed": [{"face": 1000}]}, "fixed.0.face"),
        ({"fixed": [3, 3]}, "fixed.1"),
        ({"fixed": [3], "forbidden": {"faces": [3]}}, "fixed.0"),
        ({"forbidden": {"faces": [0, 48]}}, "forbidden.faces.1"),
        ({"forbidden": {"faces": list(range(48))}}, "forbidden.faces"),
        ({"contacts": 7, "fixed": [0, 1, 2, 3, 4, 5, 6]}, "fixed"),
        ({"time_limit_s": 10**9}, "time_limit_s"),
    ],
)
def test_mesh_dependent_errors_are_422_before_acceptance(client, box_id, params, field):
    response = client.post("/v1/jobs", json={"mesh_id": box_id, **params})
    assert response.status_code == 422, response.text
    assert field in [e["field"] for e in response.json()["errors"]]


def test_unknown_mesh_in_body_is_422(client):
    response = client.post("/v1/jobs", json={"mesh_id": MESH})
    assert response.status_code == 422
    assert response.json()["errors"][0]["field"] == "mesh_id"


def test_malformed_json_is_a_problem(client):
    response = client.post("/v1/jobs", content=b"{nope", headers={"Content-Type":
                                                                  "application/json"})
    assert response.status_code == 422
    assert response.headers["content-type"] == "application/problem+json"


def test_solver_refusal_fails_the_job_with_its_problem(client):
    """A box whose top and bottom are forbidden: the side faces leave it free to slide in z."""
    tri = box_triangles((3.0, 2.0, 1.0), 1)
    caps = [i for i, t in enumerate(tri) if np.allclose(np.abs(t[:, 2]), 0.5)]
    assert len(caps) == len(tri) // 3  # two of the six faces
    mesh_id = upload_id(client, binary_stl(tri))
    job = wait_job(client, submit(client, mesh_id, **FAST, forbidden={"faces": caps})["id"])
    assert job["status"] == "failed" and job["result"] is None, job
    assert job["error"]["type"] == "/problems/no-form-closure", job["error"]
    assert job["error"]["kind"] == "free_twist", job["error"]
    twist = np.asarray(job["error"]["certificate"], float)
    assert abs(twist[2]) / np.linalg.norm(twist) > 0.999, twist  # translation along z
    missing = client.get(f"/v1/jobs/{job['id']}/contact-mesh.stl")
    assert missing.status_code == 409
    assert missing.json()["type"] == "/problems/result-not-available"


def test_faceted_sphere_holds_only_through_its_facets(client):
    sphere = trimesh.creation.icosphere(subdivisions=2)
    data = binary_stl(np.asarray(sphere.triangles))
    job = wait_job(client, submit(client, upload_id(client, data), **FAST)["id"])
    assert job["status"] == "succeeded", job
    check_result(job["result"], fc.parse_stl(data), contact_mesh(client, job["id"]))
    assert any("nearly symmetric" in str(w) for w in job["result"]["warnings"])
    assert 0 < job["result"]["fixture"]["quality"] < MIN_QUALITY


def test_idempotent_retries(client, box_id):
    body = {"mesh_id": box_id, **FAST, "seed": 3}
    headers = {"Idempotency-Key": "retry-me-1"}
    first = client.post("/v1/jobs", json=body, headers=headers)
    again = client.post("/v1/jobs", json={**body, "alpha": 0.75}, headers=headers)
    assert first.status_code == again.status_code == 202
    assert first.json()["id"] == again.json()["id"]
    assert again.headers["idempotent-replayed"] == "true"
    other = client.post("/v1/jobs", json={**body, "seed": 4}, headers=headers)
    assert other.status_code == 422
    assert other.json()["type"] == "/problems/idempotency-key-reused"
    fresh = client.post("/v1/jobs", json=body, headers={"Idempotency-Key": "retry-me-2"})
    assert fresh.status_code == 202 and fresh.json()["id"] != first.json()["id"]


def test_listing_filters_and_cursor_pagination(client):
    mesh_id = upload_id(client, binary_stl(box_triangles((2.0, 3.0, 1.5), 1)))
    ids = [submit(client, mesh_id, **FAST, seed=s)["id"] for s in range(5)]
    for job_id in ids:
        wait_job(client, job_id)
    seen, cursor, pages = [], None, 0
    while True:
        params = {"mesh_id": mesh_id, "limit": 2, **({"cursor": cursor} if cursor else {})}
        response = client.get("/v1/jobs", params=params)
        assert response.status_code == 200
        page = response.json()
        seen += [j["id"] for j in page["items"]]
        assert all("result" not in j for j in page["items"])
        pages += 1
        cursor = page["next_cursor"]
        if cursor is None:
            assert "link" not in response.headers
            break
        assert 'rel="next"' in response.headers["link"]
    assert seen == ids[::-1] and pages == 3
    ok = client.get("/v1/jobs", params={"mesh_id": mesh_id, "status": "succeeded"}).json()
    assert {j["id"] for j in ok["items"]} == set(ids)
    none = client.get("/v1/jobs", params={"mesh_id": mesh_id, "status": "queued"}).json()
    assert none["items"] == []
    bad = client.get("/v1/jobs", params={"cursor": "garbage"})
    assert bad.status_code == 422 and bad.json()["errors"][0]["field"] == "cursor"
    assert client.get("/v1/jobs", params={"status": "sleeping"}).status_code == 422


def test_finished_job_cannot_be_cancelled(client, box_id):
    job = wait_job(client, submit(client, box_id, **FAST)["id"])
    response = client.post(f"/v1/jobs/{job['id']}:cancel")
    assert response.status_code == 409 and response.json()["type"] == "/problems/job-finished"


def test_unknown_job_is_404_problem(client):
    for method, path in [("GET", "/v1/jobs/nope"), ("POST", "/v1/jobs/nope:cancel"),
                         ("GET", "/v1/jobs/nope/contact-mesh.stl")]:
        response = client.request(method, path)
        assert response.status_code == 404
        assert response.json()["type"] == "/problems/job-not-found"


def test_solve_in_one_call_with_wait(client):
    data = binary_stl(box_triangles((3.0, 1.0, 2.0), 1))
    response = client.post(
        "/v1/solve", params={"wait": 60, "units": "mm"},
        files={"file": ("part.stl", data, "model/stl")},
        data={"params": '{"target_candidates": 2000, "restarts": 1, "upper_bound": false}'},
    )
    assert response.status_code in (200, 202), response.text
    job = response.json()
    if response.status_code == 202:  # a loaded machine may need longer than 60 s
        job = wait_job(client, job["id"])
    assert job["status"] == "succeeded"
    assert response.headers["location"].endswith(f"/v1/jobs/{job['id']}")
    mesh = client.get(f"/v1/meshes/{job['mesh_id']}").json()
    assert mesh["units"] == "mm" and mesh["triangles"] == 48
    check_result(job["result"], fc.parse_stl(data), contact_mesh(client, job["id"]))


def test_solve_without_wait_answers_202_and_checks_params_first(client):
    data = binary_stl(box_triangles((3.0, 1.0, 2.5), 1))
    files = {"file": ("part.stl", data, "model/stl")}
    bad = client.post("/v1/solve", files=files, data={"params": '{"alpha": 2}'})
    assert bad.status_code == 422 and bad.json()["errors"][0]["field"] == "params.alpha"
    broken = client.post("/v1/solve", files=files, data={"params": "{not json"})
    assert broken.status_code == 422 and broken.json()["errors"][0]["field"] == "params"
    ok = client.post("/v1/solve", files=files,
                     data={"params": '{"target_candidates": 2000, "restarts": 1}'})
    assert ok.status_code == 202 and ok.headers["retry-after"]
    assert wait_job(client, ok.json()["id"])["status"] == "succeeded"
    too_long = client.post("/v1/solve", params={"wait": 61}, files=files)
    assert too_long.status_code == 422


def test_operations_endpoints(client):
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz")
    assert ready.status_code == 200 and ready.json()["status"] == "ready"
    assert set(ready.json()["checks"]) == {"pool", "webhooks", "storage", "queue"}
    metrics = client.get("/metrics")
    assert metrics.headers["content-type"].startswith("text/plain")
    text = metrics.text
    for name in ("fixture_jobs{status=\"succeeded\"}", "fixture_queue_depth",
                 "fixture_solve_seconds_bucket", "fixture_upload_bytes_total",
                 "fixture_workers 2"):
        assert name in text, name
    problem = client.get("/problems/queue-full").json()
    assert problem["status"] == 503 and problem["type"] == "/problems/queue-full"
    assert client.get("/problems/unheard-of").status_code == 404
