"""End to end: STL uploads (raw body and multipart), mesh resources, and their errors."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

import fixture_core as fc
from tests.service_support.api import upload
from tests.service_support.fixtures import client_fixture, service_fixture
from tests.service_support.stl import (
    ascii_stl,
    binary_stl,
    box_triangles,
    paper_box_stl,
    shared_mesh_params,
)

pytestmark = pytest.mark.server

service = service_fixture()
client = client_fixture()


def check_mesh_body(body: dict, data: bytes) -> None:
    """The mesh body agrees with what the core finds in the same bytes."""
    part = fc.load_part(data)
    assert body["id"] == hashlib.sha256(data).hexdigest()
    assert body["bytes"] == len(data)
    assert body["triangles"] == part.file_triangles == len(fc.parse_stl(data))
    assert body["triangles_dropped"] == part.dropped
    assert body["watertight"] == part.watertight
    assert body["winding_repaired"] == part.winding_repaired
    np.testing.assert_allclose(body["bounding_box"]["min"], part.bounds[0])
    np.testing.assert_allclose(body["bounding_box"]["max"], part.bounds[1])
    np.testing.assert_allclose(body["center_of_mass"], part.center_of_mass)


@pytest.mark.parametrize("make, fmt", [(binary_stl, "binary"), (ascii_stl, "ascii")])
def test_generated_mesh_both_ways_is_one_mesh(client, make, fmt):
    data = make(box_triangles((3.0, 2.0, 1.0), 1))
    first = upload(client, data, "raw")
    assert first.status_code in (200, 201), first.text
    second = upload(client, data, "multipart", filename="box.stl")
    assert second.status_code == 200, second.text
    assert first.json()["id"] == second.json()["id"]
    body = first.json()
    check_mesh_body(body, data)
    assert body["format"] == fmt and body["watertight"] and body["triangles"] == 48
    assert first.headers["location"].endswith(f"/v1/meshes/{body['id']}")
    fetched = client.get(first.headers["location"])
    assert fetched.status_code == 200 and fetched.json() == body
    blob = client.get(f"/v1/meshes/{body['id']}/stl")
    assert blob.status_code == 200 and blob.content == data
    assert blob.headers["content-type"] == "model/stl"


def test_new_upload_is_201_with_location(client):
    data = paper_box_stl()
    response = upload(client, data, "multipart", filename="paper_box.stl", units="mm")
    assert response.status_code == 201, response.text
    body = response.json()
    assert body["triangles"] == 3422 and body["units"] == "mm"
    assert body["filename"] == "paper_box.stl"
    assert response.headers["location"].endswith(f"/v1/meshes/{body['id']}")


@pytest.mark.parametrize("path", shared_mesh_params())
def test_shared_mesh_uploads_both_ways(client, path):
    data = path.read_bytes()
    raw = upload(client, data, "raw", content_type="application/octet-stream")
    multipart = upload(client, data, "multipart", filename=path.name)
    assert raw.status_code in (200, 201), raw.text
    assert multipart.status_code == 200, multipart.text
    assert raw.json()["id"] == multipart.json()["id"]
    check_mesh_body(raw.json(), data)


def test_curl_default_content_type_is_taken_as_raw_stl(client):
    # `curl --data-binary @part.stl` without -H sends application/x-www-form-urlencoded.
    data = binary_stl(box_triangles((1.0, 1.0, 2.0)))
    response = client.post("/v1/meshes", content=data,
                           headers={"Content-Type": "application/x-www-form-urlencoded"})
    assert response.status_code in (200, 201) and response.json()["triangles"] == 12


BOX = binary_stl(box_triangles((2.0, 2.0, 2.0)))


@pytest.mark.parametrize(
    "data, reason",
    [
        (b"", "empty"),
        (b"   \n", "empty"),
        (BOX[:84], "count_mismatch"),
        (BOX[:84 + 50 * 5 + 20], "truncated"),
        (b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n", "truncated"),
        (b"this is a plain text file, not a mesh\n" * 10, "not_stl"),
        (b"\x89PNG\r\n\x1a\n" + bytes(200), "not_stl"),
        (BOX[:80] + (1000).to_bytes(4, "little") + BOX[84:], "count_mismatch"),
    ],
    ids=["empty", "blank", "header-only", "truncated-binary", "truncated-ascii", "text",
         "png", "header-claims-more"],
)
def test_broken_files_are_422_with_the_reason(client, data, reason):
    for how in ("raw", "multipart"):
        response = upload(client, data, how)
        assert response.status_code == 422, response.text
        assert response.headers["content-type"] == "application/problem+json"
        body = response.json()
        assert body["type"] == "/problems/invalid-mesh" and body["reason"] == reason
        assert body["status"] == 422 and body["detail"]


def test_non_finite_coordinates_are_422(client):
    tri = box_triangles((1.0, 1.0, 1.0)).copy()
    tri[3, 1, 2] = np.nan
    response = upload(client, binary_stl(tri))
    assert response.status_code == 422 and response.json()["reason"] == "non_finite"


def test_wrong_media_type_is_415(client):
    response = client.post("/v1/meshes", json={"file": "x"})
    assert response.status_code == 415
    assert response.json()["type"] == "/problems/unsupported-media-type"


def test_multipart_without_file_or_with_unknown_field_is_422(client):
    no_file = client.post("/v1/meshes", files={"other": ("a.stl", BOX, "model/stl")})
    assert no_file.status_code == 422
    assert no_file.json()["errors"][0]["field"] == "other"
    only_units = client.post("/v1/meshes", data={"units": "mm"},
                             files={"x": ("", b"", "text/plain")})
    assert only_units.status_code == 422


def test_units_are_echoed_validated_and_never_changed_silently(client):
    data = binary_stl(box_triangles((4.0, 1.0, 1.0)))
    plain = upload(client, data)
    assert plain.status_code == 201 and plain.json()["units"] is None
    declared = upload(client, data, units="in")
    assert declared.status_code == 200 and declared.json()["units"] == "in"
    conflict = upload(client, data, "multipart", units="mm")
    assert conflict.status_code == 409 and conflict.json()["type"] == "/problems/mesh-units-conflict"
    bogus = upload(client, data, units="furlong")
    assert bogus.status_code == 422 and bogus.json()["errors"][0]["field"] == "units"


def test_unknown_mesh_is_404_problem(client):
    for path in ("/v1/meshes/" + "0" * 64, "/v1/meshes/" + "0" * 64 + "/stl"):
        response = client.get(path)
        assert response.status_code == 404
        assert response.json()["type"] == "/problems/mesh-not-found"
    assert client.delete("/v1/meshes/" + "0" * 64).status_code == 404


def test_delete_removes_the_mesh_and_its_bytes(client):
    data = binary_stl(box_triangles((5.0, 1.0, 1.0)))
    mesh_id = upload(client, data).json()["id"]
    assert client.delete(f"/v1/meshes/{mesh_id}").status_code == 204
    assert client.get(f"/v1/meshes/{mesh_id}").status_code == 404
    assert client.get(f"/v1/meshes/{mesh_id}/stl").status_code == 404
    assert upload(client, data).status_code == 201  # stored again from scratch


def test_method_not_allowed_is_405_problem_with_allow(client):
    response = client.put("/v1/meshes")
    assert response.status_code == 405
    assert response.headers["allow"] == "POST"
    assert response.json()["type"] == "/problems/method-not-allowed"
