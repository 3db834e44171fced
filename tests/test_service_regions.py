"""A new alpha without a new search, and evaluating a given fixture, against a real server.

``POST /v1/jobs/{id}/regions`` (issue 13) and ``POST /v1/evaluations`` (issue 14). The
promises are checked with ``tests.independent`` (Qhull, a closed form of the tests' own,
uniform random points anywhere in the region triangles of the downloaded contact mesh),
never with the library's code.
"""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from tests import independent as ind
from tests.service_support.api import FAST, submit, upload_id, wait_job
from tests.service_support.fixtures import client_fixture, server_factory_fixture, service_fixture
from tests.service_support.stl import binary_stl, box_triangles

service = service_fixture()
client = client_fixture()
server = server_factory_fixture()

EXTENTS = (3.0, 2.0, 1.0)


@pytest.fixture(scope="module")
def job(service):
    data = binary_stl(box_triangles(EXTENTS, 1))
    with service.client() as c:
        mesh_id = upload_id(c, data)
        job = wait_job(c, submit(c, mesh_id, **FAST, kicks=2, alpha=0.75)["id"])
        assert job["status"] == "succeeded", job["error"]
    return job, data, mesh_id


def _hold(result: dict, icr: dict, data: bytes, contact_stl: bytes, samples=3000):
    """Sampled fixtures from ``icr`` (uniform and at corners) all reach its min_quality."""
    doc = {**result, "icr": icr}
    regions = ind.region_triangles(doc, ind.stl_triangles(data), ind.stl_triangles(contact_stl),
                                   normals="face")
    worst = np.inf
    for seed, at in enumerate(("uniform", "corners")):
        W = ind.sample_fixtures(doc, regions, samples, np.random.default_rng(seed), at=at)
        q = ind.qualities(W)
        worst = min(worst, float(q.min()))
    assert worst >= icr["min_quality"] - ind.QUALITY_TOL_FLOAT32, (worst, icr["min_quality"])
    return worst


@pytest.mark.e2e
def test_new_alpha_regions_hold_their_promise(client, job):
    job, data, _ = job
    jid, result = job["id"], job["result"]
    contact_stl = client.get(f"/v1/jobs/{jid}/contact-mesh.stl").content
    sizes = {}
    for alpha in (0.3, 0.9):
        r = client.post(f"/v1/jobs/{jid}/regions", json={"alpha": alpha})
        assert r.status_code == 201, r.text
        assert r.headers["location"].endswith(f"/v1/jobs/{jid}/regions/{alpha!r}")
        assert r.headers["server-timing"].startswith("regions;dur=")
        body = r.json()
        assert body["id"] == repr(alpha) and body["job_id"] == jid and body["alpha"] == alpha
        icr = body["icr"]
        assert icr["alpha"] == alpha
        assert icr["min_quality"] == pytest.approx(alpha * result["fixture"]["quality"], rel=1e-12)
        assert [g["contact"] for g in icr["regions"]] == [g["contact"] for g in result["icr"]["regions"]]
        for g in icr["regions"]:
            assert g["area"] >= 0 and g["max_move"] is not None and g["max_move"] >= 0
        _hold(result, icr, data, contact_stl)
        sizes[alpha] = icr["fixture_count"]
        # Stored beside the job: the same set again, by id or by another spelling of alpha.
        again = client.get(f"/v1/jobs/{jid}/regions/{alpha!r}")
        assert again.status_code == 200 and again.json()["icr"] == icr
        assert client.get(f"/v1/jobs/{jid}/regions/{alpha:e}").json()["icr"] == icr
        repost = client.post(f"/v1/jobs/{jid}/regions", json={"alpha": alpha})
        assert repost.status_code == 200 and repost.json()["icr"] == icr
        rows = list(csv.DictReader(io.StringIO(
            client.get(f"/v1/jobs/{jid}/regions/{alpha!r}/regions.csv").text)))
        assert len(rows) == sum(g["size"] for g in icr["regions"])
        assert {int(x["candidate"]) for x in rows} == {c for g in icr["regions"] for c in g["candidates"]}
    assert sizes[0.3] >= sizes[0.9]
    listed = client.get(f"/v1/jobs/{jid}/regions").json()["items"]
    assert [x["alpha"] for x in listed] == [0.3, 0.9]


@pytest.mark.e2e
def test_the_job_alpha_reproduces_the_job_regions(client, job):
    job, _, _ = job
    r = client.post(f"/v1/jobs/{job['id']}/regions", json={"alpha": 0.75})
    assert r.status_code == 201
    assert r.json()["icr"] == job["result"]["icr"]


@pytest.mark.e2e
def test_regions_errors(client, job, service):
    job, _, mesh_id = job
    jid = job["id"]
    for bad in (0, 1, 1.5, -0.1, "x", None):
        r = client.post(f"/v1/jobs/{jid}/regions", json={"alpha": bad})
        assert r.status_code == 422, (bad, r.text)
        assert r.headers["content-type"].startswith("application/problem+json")
        assert "alpha" in r.text and r.json()["errors"][0]["field"] == "alpha"
    r = client.post(f"/v1/jobs/{jid}/regions", json={})
    assert r.status_code == 422 and "alpha" in r.text
    r = client.post("/v1/jobs/nosuchjob/regions", json={"alpha": 0.5})
    assert r.status_code == 404 and r.json()["type"].endswith("job-not-found")
    assert client.get(f"/v1/jobs/{jid}/regions/0.123").status_code == 404
    assert client.get(f"/v1/jobs/{jid}/regions/nonsense").status_code == 404
    # A job that has not finished: 409.
    queued = submit(client, mesh_id, target_candidates=20_000, restarts=5, kicks=50)
    r = client.post(f"/v1/jobs/{queued['id']}/regions", json={"alpha": 0.5})
    if r.status_code != 201:  # unless it already finished on a fast machine
        assert r.status_code == 409, r.text
        assert r.json()["type"].endswith("result-not-available")
    client.post(f"/v1/jobs/{queued['id']}:cancel")


@pytest.mark.e2e
def test_evaluation_of_a_known_fixture_matches_qhull(client, job):
    """The job's own contacts, given back as points: the quality to 1e-9 of Qhull's."""
    job, data, mesh_id = job
    result = job["result"]
    contacts = [{"point": c["point"]} for c in result["fixture"]["contacts"]]
    r = client.post("/v1/evaluations", json={"mesh_id": mesh_id, "contacts": contacts,
                                              "alpha": 0.5, "target_candidates": 2000,
                                              "upper_bound": False})
    assert r.status_code == 200, r.text
    assert r.headers["server-timing"].startswith("evaluate;dur=")
    e = r.json()
    c, L = ind.frame(e)
    W = ind.wrenches([x["point"] for x in contacts], [x["normal"] for x in
                                                     result["fixture"]["contacts"]], c, L)
    assert e["form_closure"] and abs(e["quality"] - ind.hull_quality(W)) <= 1e-9
    assert abs(e["quality"] - result["fixture"]["quality"]) <= 1e-9
    assert e["icr"]["min_quality"] == pytest.approx(0.5 * e["quality"])
    for g in e["icr"]["regions"]:
        assert g["area"] >= 0 and g["max_move"] >= 0
    # (That the regions of an evaluation hold is checked on the library's contact mesh in
    # tests/test_evaluate.py: the evaluation's mesh is not a download.)


@pytest.mark.e2e
def test_evaluation_optimise_and_errors(client, job):
    job, _, mesh_id = job
    start = [{"point": c["point"]} for c in job["result"]["initial_fixture"]["contacts"]]
    r = client.post("/v1/evaluations", json={"mesh_id": mesh_id, "contacts": start,
                                              "optimise": True, "target_candidates": 2000,
                                              "upper_bound": False})
    assert r.status_code == 200, r.text
    e = r.json()
    assert e["optimised"]["fixture"]["quality"] >= e["quality"]
    c, L = ind.frame(e)
    opt = e["optimised"]["fixture"]["contacts"]
    W = ind.wrenches([x["point"] for x in opt], [x["normal"] for x in opt], c, L)
    assert abs(ind.hull_quality(W) - e["optimised"]["fixture"]["quality"]) <= 1e-9
    base = {"mesh_id": mesh_id, "target_candidates": 2000, "upper_bound": False}
    r = client.post("/v1/evaluations", json={**base, "contacts": [0, 1, 2]})
    assert r.status_code == 422 and "contacts" in r.text
    r = client.post("/v1/evaluations", json={**base, "contacts": [0, 1, 2, 3, 4, 5, 10_000]})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "contacts.6"
    r = client.post("/v1/evaluations", json={**base, "contacts": [{"point": [50, 0, 0]}] + list(range(1, 7))})
    assert r.status_code == 422 and r.json()["type"].endswith("snap-too-far")
    r = client.post("/v1/evaluations", json={**base, "contacts": list(range(7)), "alpha": 1})
    assert r.status_code == 422 and "alpha" in r.text
    r = client.post("/v1/evaluations", json={**base, "mesh_id": "0" * 64, "contacts": list(range(7))})
    assert r.status_code == 422 and "mesh_id" in r.text
    r = client.post("/v1/evaluations", json={**base, "contacts": list(range(7)),
                                              "target_candidates": 10**7})
    assert r.status_code == 422
    # Not form closure: a certificate, no regions.
    r = client.post("/v1/evaluations", json={**base, "contacts": [0, 1, 2, 3, 4, 5, 6]})
    if r.status_code == 200 and not r.json()["form_closure"]:
        assert r.json()["certificate"]["vector"] and r.json()["icr"] is None


@pytest.mark.e2e
def test_another_tenants_job_and_mesh_are_not_found(server):
    """With API keys, a tenant can neither see another's regions nor evaluate its mesh."""
    a, b = {"X-API-Key": "tenant-a-key-01"}, {"X-API-Key": "tenant-b-key-02"}
    svc = server(workers=1, api_keys=f"{a['X-API-Key']},{b['X-API-Key']}")
    data = binary_stl(box_triangles(EXTENTS, 1))
    with svc.client() as c:
        mesh_id = c.post("/v1/meshes", content=data,
                         headers={**a, "Content-Type": "model/stl"}).json()["id"]
        job_id = c.post("/v1/jobs", json={"mesh_id": mesh_id, **FAST}, headers=a).json()["id"]
        from tests.service_support.api import wait_until

        wait_until(lambda: c.get(f"/v1/jobs/{job_id}", headers=a).json(),
                   lambda j: j["status"] in ("succeeded", "failed", "cancelled"))
        assert c.post(f"/v1/jobs/{job_id}/regions", json={"alpha": 0.5},
                      headers=a).status_code == 201
        for method, path, body in (("post", f"/v1/jobs/{job_id}/regions", {"alpha": 0.4}),
                                   ("get", f"/v1/jobs/{job_id}/regions/0.5", None),
                                   ("get", f"/v1/jobs/{job_id}/regions/0.5/regions.csv", None),
                                   ("get", f"/v1/jobs/{job_id}/regions", None)):
            r = c.request(method, path, json=body, headers=b)
            assert r.status_code == 404, (path, r.text)
            assert r.json()["type"].endswith("job-not-found")
            assert c.request(method, path, json=body).status_code == 401
        r = c.post("/v1/evaluations", json={"mesh_id": mesh_id, "contacts": list(range(7)),
                                            "target_candidates": 2000}, headers=b)
        assert r.status_code == 422 and "mesh_id" in r.text


@pytest.mark.e2e
def test_stored_sets_per_job_are_bounded(client, job):
    from service.analysis import MAX_STORED_SETS

    jid = job[0]["id"]
    alphas = [round(0.05 + 0.9 * k / (MAX_STORED_SETS + 4), 6) for k in range(MAX_STORED_SETS + 5)]
    for a in alphas:
        r = client.post(f"/v1/jobs/{jid}/regions", json={"alpha": a})
        assert r.status_code in (200, 201), r.text[:300]
    kept = client.get(f"/v1/jobs/{jid}/regions").json()["items"]
    assert len(kept) == MAX_STORED_SETS
    # The newest are kept, the oldest can be computed again.
    assert {i["alpha"] for i in kept} >= set(alphas[-5:])
    assert client.get(f"/v1/jobs/{jid}/regions/{alphas[0]}").status_code == 404
    assert client.post(f"/v1/jobs/{jid}/regions", json={"alpha": alphas[0]}).status_code == 201
