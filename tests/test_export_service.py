"""End to end: ``result.glb``, ``result.ply`` and ``regions.csv`` of a job, from a live service."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest
import trimesh

import fixture_core as fc
from fixture_core import export
from tests.service_support.api import FAST, LONG, submit, upload_id, wait_job, wait_working
from tests.service_support.checks import _inside
from tests.service_support.fixtures import client_fixture, service_fixture
from tests.service_support.stl import binary_stl, box_triangles
from tests.test_export import glb_face_colors

pytestmark = pytest.mark.server

service = service_fixture()
client = client_fixture()

EXPORTS = {"result.glb": "model/gltf-binary", "result.ply": "application/ply",
           "regions.csv": "text/csv; charset=utf-8"}


@pytest.fixture(scope="module")
def solved(service):
    """A finished job on a coarse box (a few faces, refined: regions span several faces)."""
    data = binary_stl(box_triangles((3.0, 2.0, 1.0), 1))
    with service.client() as c:
        mesh_id = upload_id(c, data)
        # Fine enough that regions reach across the two triangles of a side.
        job = wait_job(c, submit(c, mesh_id, **{**FAST, "target_candidates": 10_000},
                                 alpha=0.5)["id"])
        assert job["status"] == "succeeded", job["error"]
        stl = c.get(f"/v1/jobs/{job['id']}/contact-mesh.stl").content
    return job, fc.parse_stl(data), fc.parse_stl(stl)


def test_glb_loads_back_with_region_colours_and_markers(client, solved):
    job, _, contact_tris = solved
    response = client.get(f"/v1/jobs/{job['id']}/result.glb")
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "model/gltf-binary"
    assert response.headers["content-disposition"].endswith('-result.glb"')
    scene = trimesh.load(io.BytesIO(response.content), file_type="glb", process=False)
    result = job["result"]
    surface = scene.geometry["contact_mesh"]
    assert len(surface.faces) == len(contact_tris)
    colors = glb_face_colors(surface)
    palette = export.contact_colors(len(result["fixture"]["contacts"]))
    covered = np.zeros(len(contact_tris), bool)
    for region in result["icr"]["regions"]:
        assert (colors[region["candidates"]] == palette[region["contact"]]).all()
        covered[region["candidates"]] = True
    assert covered.any()
    assert (colors[~covered] == export.NEUTRAL).all()
    for i, contact in enumerate(result["fixture"]["contacts"]):
        transform, _ = scene.graph[f"contact_{i}"]
        np.testing.assert_allclose(transform[:3, 3], contact["point"], atol=1e-6)
        assert f"contact_{i}_arrow" in scene.graph.nodes


def test_ply_is_the_coloured_contact_mesh(client, solved):
    job, _, contact_tris = solved
    response = client.get(f"/v1/jobs/{job['id']}/result.ply")
    assert response.status_code == 200 and response.headers["content-type"] == "application/ply"
    mesh = trimesh.load(io.BytesIO(response.content), file_type="ply", process=False)
    np.testing.assert_allclose(mesh.triangles, contact_tris, atol=1e-6)
    colors = np.asarray(mesh.visual.face_colors)
    for region in job["result"]["icr"]["regions"]:
        expected = export.contact_colors(7)[region["contact"]]
        assert (colors[region["candidates"]] == expected).all()


def test_regions_csv_rows_match_the_regions(client, solved):
    job, file_tris, contact_tris = solved
    response = client.get(f"/v1/jobs/{job['id']}/regions.csv")
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(response.text)))
    regions = job["result"]["icr"]["regions"]
    assert any(len(r["faces"]) > 1 for r in regions), "want a region across several faces"
    assert [(int(r["contact"]), int(r["candidate"])) for r in rows] == [
        (r["contact"], c) for r in regions for c in r["candidates"]]
    faces_of = {r["contact"]: set(r["faces"]) for r in regions}
    cand = np.array([int(r["candidate"]) for r in rows])
    face = np.array([int(r["face"]) for r in rows])
    xyz = np.array([[float(r[k]) for k in "xyz"] for r in rows])
    np.testing.assert_allclose(xyz, contact_tris[cand].mean(1), atol=1e-9)
    assert all(int(r["face"]) in faces_of[int(r["contact"])] for r in rows)
    # The face named is the file's triangle that holds the candidate.
    assert _inside(xyz, file_tris[face], 1e-6).all()


@pytest.mark.parametrize("name", list(EXPORTS))
def test_unknown_job_is_404(client, name):
    response = client.get(f"/v1/jobs/no-such-job/{name}")
    assert response.status_code == 404
    assert response.headers["content-type"] == "application/problem+json"
    assert response.json()["type"] == "/problems/job-not-found"


def test_unfinished_and_failed_jobs_are_409(client):
    mesh_id = upload_id(client, binary_stl(box_triangles((3.0, 2.0, 1.0), 2)))
    job = submit(client, mesh_id, **LONG)
    try:
        wait_working(client, job["id"])
        for name in EXPORTS:
            response = client.get(f"/v1/jobs/{job['id']}/{name}")
            assert response.status_code == 409, (name, response.text)
            body = response.json()
            assert body["type"] == "/problems/result-not-available"
            assert body["status"] == 409 and body["job_id"] == job["id"]
            assert body["job_status"] == "running"
    finally:
        client.post(f"/v1/jobs/{job['id']}:cancel")
    response = client.get(f"/v1/jobs/{job['id']}/result.glb")
    assert response.status_code == 409 and response.json()["status"] == 409
