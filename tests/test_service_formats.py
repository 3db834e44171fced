"""End to end: STEP (B-rep faces), OBJ, PLY, 3MF and GLB uploads on a real server.

The STEP part is written by the test (:mod:`tests.step_files`); with ``../shared/step``
beside the repository every real STEP part there is uploaded and solved too (skipped, with
the reason, when the folder is absent).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tests.service_support.api import submit, wait_job
from tests.service_support.fixtures import client_fixture, service_fixture

from .step_files import lblock, lblock_step

pytestmark = pytest.mark.server

service = service_fixture()
client = client_fixture()

REPO = Path(__file__).resolve().parents[1]
SHARED_STEP = REPO.parent / "shared" / "step"
FAST = {"target_candidates": 1500, "restarts": 1, "kicks": 2, "upper_bound": False}


def _step_upload(client, data, how="raw", **params):
    if how == "raw":
        return client.post("/v1/meshes", content=data, params=params or None,
                           headers={"Content-Type": "model/step"})
    return client.post("/v1/meshes", files={"file": ("lblock.step", data,
                                                      "application/octet-stream")},
                       data={k: str(v) for k, v in params.items()} or None)


def _succeeded(client, mesh_id, **params) -> dict:
    job = wait_job(client, submit(client, mesh_id, **{**FAST, **params})["id"])
    assert job["status"] == "succeeded", job
    return job["result"] or client.get(job["result_url"]).json()


@pytest.fixture(scope="module")
def lblock_mesh(service):
    with service.client() as c:
        response = _step_upload(c, lblock_step("mm"))
        assert response.status_code == 201, response.text
        return response.json()


def test_step_upload_lists_brep_faces_and_units(client, lblock_mesh):
    data = lblock_step("mm")
    body = lblock_mesh
    assert body["id"] == hashlib.sha256(data).hexdigest()
    assert body["format"] == "step" and body["units"] == body["file_units"] == "mm"
    assert body["tessellation"]["linear_deflection"] > 0
    faces = body["brep_faces"]
    assert [f["index"] for f in faces] == list(range(8))
    assert all(f["type"] == "plane" and f["triangles"] >= 2 for f in faces)
    assert sum(f["triangles"] for f in faces) == body["triangles"]
    # Areas against the L-block's own polygons (shoelace, in the test).
    vertices, polys = lblock()
    for f, poly in zip(faces, polys, strict=True):
        p = vertices[poly]
        area = 0.5 * np.linalg.norm(np.sum(np.cross(p, np.roll(p, -1, axis=0)), axis=0))
        assert f["area"] == pytest.approx(area, rel=1e-6)
    # Multipart, the same bytes: the same mesh. The download is the STEP file itself.
    again = _step_upload(client, data, "multipart")
    assert again.status_code == 200 and again.json()["id"] == body["id"], again.text
    blob = client.get(f"/v1/meshes/{body['id']}/stl")
    assert blob.content == data and blob.headers["content-type"] == "model/step"
    # The tessellation as STL: facet k is face k, each on the polygon of its B-rep face.
    stl = client.get(f"/v1/meshes/{body['id']}/triangles.stl")
    assert stl.status_code == 200 and stl.headers["content-type"] == "model/stl"
    record = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])
    facets = np.frombuffer(stl.content, record, offset=84)
    assert len(facets) == body["triangles"] == int.from_bytes(stl.content[80:84], "little")
    tri = facets["vertices"].astype(np.float64)
    job = _succeeded(client, body["id"])
    for c in job["fixture"]["contacts"]:
        # The contact point is in its face's triangle: barycentric coordinates >= 0.
        a, b, d = tri[c["face"]]
        m = np.column_stack([b - a, d - a, np.cross(b - a, d - a)])
        u, v, off = np.linalg.solve(m, np.array(c["point"]) - a)
        assert min(u, v, 1 - u - v) > -1e-5 and abs(off) < 1e-5, (c, u, v, off)


def test_step_job_reports_brep_face_on_every_contact(client, lblock_mesh):
    vertices, polys = lblock()
    result = _succeeded(client, lblock_mesh["id"], fixed=[{"brep_face": 7}],
                        forbidden={"brep_faces": [3, 6]})
    assert result["frame"]["units"] == "mm"
    contacts = result["fixture"]["contacts"]
    for c in contacts:
        k = c["brep_face"]
        assert isinstance(k, int) and k not in (3, 6)
        p = vertices[polys[k]]
        n = np.cross(p[1] - p[0], p[2] - p[0])
        assert abs(np.dot(np.array(c["point"]) - p[0], n / np.linalg.norm(n))) < 1e-5
    assert [c["brep_face"] for c in contacts if c["fixed"]] == [7]
    regions = result["icr"]["regions"]
    assert regions and all(r["brep_faces"] for r in regions)
    assert all(not {3, 6} & set(r["brep_faces"]) for r in regions)


@pytest.mark.parametrize(("params", "field"), [
    ({"fixed": [{"brep_face": 8}]}, "fixed.0.brep_face"),
    ({"fixed": [{"brep_faces": [1, 12]}]}, "fixed.0.brep_faces.1"),
    ({"forbidden": {"brep_faces": [99]}}, "forbidden.brep_faces.0"),
])
def test_unknown_brep_face_is_422_naming_it(client, lblock_mesh, params, field):
    response = client.post("/v1/jobs", json={"mesh_id": lblock_mesh["id"], **FAST, **params})
    assert response.status_code == 422, response.text
    errors = response.json()["errors"]
    assert any(e["field"] == field and "unknown B-rep face" in e["detail"] for e in errors), \
        errors


def test_brep_face_on_an_stl_mesh_is_422(client):
    stl = trimesh.creation.box((1, 2, 3)).export(file_type="stl")
    mesh = client.post("/v1/meshes", content=stl, headers={"Content-Type": "model/stl"}).json()
    response = client.post("/v1/jobs", json={"mesh_id": mesh["id"], **FAST,
                                             "fixed": [{"brep_face": 0}]})
    assert response.status_code == 422 and "no B-rep faces" in response.text, response.text
    assert mesh["brep_faces"] is None and mesh["file_units"] is None


def test_step_tolerance_is_a_parameter_and_another_mesh(client):
    data = lblock_step("in", 0.1)
    fine = _step_upload(client, data, tolerance=0.01)
    assert fine.status_code == 201, fine.text
    body = fine.json()
    assert body["units"] == "in" and body["tessellation"]["linear_deflection"] == 0.01
    assert body["id"] != hashlib.sha256(data).hexdigest()
    np.testing.assert_allclose(body["bounding_box"]["max"], [6, 5, 3], atol=1e-5)
    coarse = _step_upload(client, data, "multipart", tolerance=5)  # 5 in on a 8.5 in part
    assert coarse.status_code == 422 and coarse.json()["parameter"] == "tolerance", coarse.text
    negative = _step_upload(client, data, tolerance=-1)
    assert negative.status_code == 422, negative.text
    stl = trimesh.creation.box((1, 1, 1)).export(file_type="stl")
    on_stl = client.post("/v1/meshes?tolerance=0.01", content=stl,
                         headers={"Content-Type": "model/stl"})
    assert on_stl.status_code == 422 and "STEP files only" in on_stl.text, on_stl.text
    clash = _step_upload(client, data, units="mm")
    assert clash.status_code == 422 and "'in'" in clash.text, clash.text


def _two_bodies():
    a = trimesh.creation.box((10, 20, 30))
    b = trimesh.creation.icosphere(1, 5)
    b.apply_translation((40, 0, 0))
    return trimesh.util.concatenate([a, b])


@pytest.mark.parametrize(("fmt", "media_type", "units"), [
    ("obj", "model/obj", None), ("ply", "model/ply", None), ("3mf", "model/3mf", "mm"),
    ("glb", "model/gltf-binary", None)])
def test_mesh_formats_round_trip(client, fmt, media_type, units):
    mesh = _two_bodies()
    data = mesh.export(file_type=fmt)
    data = data.encode() if isinstance(data, str) else data
    raw = client.post("/v1/meshes", content=data, headers={"Content-Type": media_type})
    assert raw.status_code == 201, raw.text
    body = raw.json()
    assert body["format"] == fmt and body["triangles"] == len(mesh.faces)
    assert body["units"] == units and body["bodies"] == 2 and body["brep_faces"] is None
    multipart = client.post("/v1/meshes", files={"file": (f"part.{fmt}", data,
                                                          "application/octet-stream")})
    assert multipart.status_code == 200 and multipart.json()["id"] == body["id"]
    assert client.get(f"/v1/meshes/{body['id']}/stl").content == data
    # Faces keep the file's order: a contact's face is a triangle of the exported mesh
    # whose plane holds the contact point.
    result = _succeeded(client, body["id"], body=0)
    assert result["frame"]["units"] == units
    for c in result["fixture"]["contacts"]:
        assert c["brep_face"] is None
        tri = mesh.triangles[c["face"]]
        n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        assert abs(np.dot(np.array(c["point"]) - tri[0], n / np.linalg.norm(n))) < 1e-4


@pytest.mark.parametrize(("data", "headers", "files", "status", "reason"), [
    (b"ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n#1=FOO(;\nENDSEC;\n",
     {"Content-Type": "model/step"}, None, 422, "unreadable"),
    (None, None, ("part.step", b"solid x\nendsolid x\n", "model/step"), 422, "wrong_format"),
    (None, None, ("part.iges", b"IGES bytes", "application/octet-stream"), 422,
     "unsupported_format"),
    (b"glTF\x02\x00\x00\x00" + b"\x00" * 40, {"Content-Type": "model/gltf-binary"}, None, 422,
     "unreadable"),
    (b"anything", {"Content-Type": "application/iges"}, None, 415, None),
])
def test_bad_files_are_4xx_naming_the_problem(client, data, headers, files, status, reason):
    if files is not None:
        response = client.post("/v1/meshes", files={"file": files})
    else:
        response = client.post("/v1/meshes", content=data, headers=headers)
    assert response.status_code == status, response.text
    if reason is not None:
        assert response.json()["reason"] == reason, response.text
    assert client.get("/healthz").status_code == 200


def test_solve_endpoint_takes_step(client):
    response = client.post("/v1/solve?wait=60", files={"file": ("part.stp", lblock_step("mm"),
                                                                "model/step")},
                           data={"params": '{"target_candidates": 1500, "restarts": 1, '
                                           '"kicks": 2, "upper_bound": false}'})
    assert response.status_code in (200, 202), response.text
    job = wait_job(client, response.json()["id"])
    assert job["status"] == "succeeded", job
    assert all(isinstance(c["brep_face"], int) for c in job["result"]["fixture"]["contacts"])


def _shared_step():
    if not SHARED_STEP.is_dir():
        return [pytest.param(None, marks=pytest.mark.skip(
            reason=f"real STEP parts not found at {SHARED_STEP} (../shared/step beside the "
                   f"repo)"), id="shared-step-missing")]
    return [pytest.param(p, id=p.name, marks=pytest.mark.slow)
            for p in sorted(SHARED_STEP.glob("*.stp"))]


@pytest.mark.parametrize("path", _shared_step())
def test_shared_step_parts_upload_and_solve(client, path):
    data = path.read_bytes()
    response = client.post("/v1/meshes", content=data, headers={"Content-Type": "model/step"})
    assert response.status_code in (200, 201), response.text
    mesh = response.json()
    assert mesh["format"] == "step" and mesh["brep_faces"]
    # The unit the file's header states (read here with a regex of the test's own).
    text = data.decode("latin-1")
    expected = "in" if "CONVERSION_BASED_UNIT('INCH'" in text else "mm"
    assert mesh["units"] == expected
    params = {"body": 0} if mesh["bodies"] > 1 else {}
    result = _succeeded(client, mesh["id"], **params)
    count = len(mesh["brep_faces"])
    for c in result["fixture"]["contacts"]:
        assert isinstance(c["brep_face"], int) and 0 <= c["brep_face"] < count, c
    assert all(r["brep_faces"] for r in result["icr"]["regions"])
    assert result["frame"]["units"] == expected


def test_step_regions_at_a_new_alpha_and_evaluations_carry_brep_faces(client, lblock_mesh):
    job = wait_job(client, submit(client, lblock_mesh["id"], **FAST)["id"])
    assert job["status"] == "succeeded", job
    r = client.post(f"/v1/jobs/{job['id']}/regions", json={"alpha": 0.5})
    assert r.status_code == 201, r.text
    assert all(g["brep_faces"] for g in r.json()["icr"]["regions"])
    contacts = [{"brep_face": 7}, {"point": job["result"]["fixture"]["contacts"][1]["point"]}]
    contacts += [{"point": c["point"]} for c in job["result"]["fixture"]["contacts"][2:]]
    e = client.post("/v1/evaluations", json={"mesh_id": lblock_mesh["id"], "contacts": contacts,
                                             "target_candidates": 1500, "upper_bound": False})
    assert e.status_code == 200, e.text
    body = e.json()
    assert body["fixture"]["contacts"][0]["brep_face"] == 7
    assert all(isinstance(c["brep_face"], int) for c in body["fixture"]["contacts"])
    assert body["frame"]["units"] == "mm"
