"""A file with two bodies (issue 10, item 3): refused by default, then solved one body at a time.

The file holds a cube first and an L-shaped bracket after it, so the larger body (the
bracket, body 0) does not start at face 0. Everything the tests compare against is computed
here: connected components of the file's triangles by shared edges (scipy's csgraph on an
adjacency built in the test), volumes and centres of mass by trimesh's mass properties of
each body alone, and the fixture's quality by Qhull on wrenches taken about that centre.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull

import fixture_core as fc
from fixture_core.cli import main as cli_main

from .service_support.fixtures import client_fixture, service_fixture
from .service_support.stl import binary_stl

CUBE_FACES = 12


def _bracket() -> trimesh.Trimesh:
    import manifold3d as m3d

    base = m3d.Manifold.cube([4.0, 3.0, 0.6])
    wall = m3d.Manifold.cube([0.6, 3.0, 2.5])
    hole = m3d.Manifold.cylinder(1.0, 0.5, 0.5, 48).translate([2.5, 1.5, -0.2])
    mesh = ((base + wall) - hole).to_mesh()
    return trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts))


@pytest.fixture(scope="module")
def bodies():
    """(file triangles (F, 3, 3), cube mesh, bracket mesh): the cube's 12 faces come first."""
    cube = trimesh.creation.box([1.5, 1.5, 1.5])
    cube.apply_translation([7.0, 1.5, 0.75])
    bracket = _bracket()
    return np.concatenate([cube.triangles, bracket.triangles]), cube, bracket


def _components(triangles: np.ndarray) -> np.ndarray:
    """(F,) component label per file triangle: faces sharing an edge are connected."""
    flat = np.round(triangles.reshape(-1, 3), 9)
    _, vid = np.unique(flat, axis=0, return_inverse=True)
    vid = vid.reshape(-1, 3)
    edges = np.sort(vid[:, [[0, 1], [1, 2], [2, 0]]], axis=2).reshape(-1, 2)
    face = np.repeat(np.arange(len(vid)), 3)
    _, edge_id = np.unique(edges, axis=0, return_inverse=True)
    edge_id = edge_id.ravel()
    # Faces and edges as one bipartite graph.
    n_f, n_e = len(vid), int(edge_id.max()) + 1
    g = coo_matrix((np.ones(len(face)), (face, n_f + edge_id)), shape=(n_f + n_e,) * 2)
    _, labels = connected_components(g, directed=False)
    return labels[:n_f]


def _qhull_quality(W: np.ndarray) -> float:
    hull = ConvexHull(W)
    # equations: n . x + d <= 0 inside, |n| = 1; the origin's distance to a facet is -d.
    return float(np.min(-hull.equations[:, -1]))


def test_two_bodies_are_refused_with_each_body_listed(bodies):
    tri, cube, bracket = bodies
    labels = _components(tri)
    assert len(np.unique(labels)) == 2
    with pytest.raises(fc.MultipleBodiesError) as info:
        fc.solve(tri, restarts=1, target_candidates=2000)
    err = info.value
    d = err.to_dict()
    assert d["code"] == "multiple-bodies" and d["count"] == 2 and d["parameter"] == "body"
    listed = d["bodies"]
    assert [b["index"] for b in listed] == [0, 1]
    big, small = listed
    # Largest first, by volume (both bodies are closed): the bracket, though it comes second.
    assert big["volume"] == pytest.approx(bracket.volume, rel=1e-9)
    assert small["volume"] == pytest.approx(cube.volume, rel=1e-9)
    bracket_faces = np.flatnonzero(labels == labels[CUBE_FACES])
    assert big["faces"] == {"first": int(bracket_faces.min()), "last": int(bracket_faces.max()),
                            "count": len(bracket_faces), "contiguous": True}
    assert small["faces"] == {"first": 0, "last": CUBE_FACES - 1, "count": CUBE_FACES,
                              "contiguous": True}
    assert big["triangles"] == len(bracket.faces) and small["triangles"] == CUBE_FACES
    np.testing.assert_allclose(big["bounding_box"]["min"], bracket.bounds[0], atol=1e-12)
    np.testing.assert_allclose(big["bounding_box"]["max"], bracket.bounds[1], atol=1e-12)
    np.testing.assert_allclose(small["bounding_box"]["max"], cube.bounds[1], atol=1e-12)
    for name in ("2 bodies", "body=", "rigid", "body 0:", "body 1:", "faces 0..11"):
        assert name in err.message, name


def test_body_out_of_range_and_conflicting_modes_name_the_parameter(bodies):
    tri, _, _ = bodies
    with pytest.raises(fc.InvalidParameterError) as info:
        fc.solve(tri, body=2, restarts=1, target_candidates=2000)
    assert info.value.parameter == "body" and "[0, 1]" in info.value.message
    with pytest.raises(fc.InvalidParameterError) as info:
        fc.solve(tri, body=0, bodies="rigid")
    assert info.value.parameter == "body"
    with pytest.raises(fc.InvalidParameterError) as info:
        fc.solve(tri, bodies="all")
    assert info.value.parameter == "bodies"


@pytest.fixture(scope="module")
def body0_result(bodies):
    tri, _, _ = bodies
    return fc.solve(tri, body=0, restarts=2, kicks=5, target_candidates=3000)


def test_body0_is_solved_on_its_own_faces_about_its_own_centre(bodies, body0_result):
    tri, _, bracket = bodies
    labels = _components(tri)
    mine = labels == labels[CUBE_FACES]  # the bracket's file faces, by the test's own labels
    d = body0_result.to_dict()
    faces = [c["face"] for c in d["fixture"]["contacts"]]
    assert all(mine[f] for f in faces), faces
    region_faces = [f for r in d["icr"]["regions"] for f in r["faces"]]
    assert region_faces and all(mine[f] for f in region_faces)
    assert d["stats"]["body"] == {"bodies": 2, "mode": "one", "index": 0}
    # Faces keep their file indices: each contact lies on its file triangle.
    for c in d["fixture"]["contacts"]:
        a, b, cc = tri[c["face"]]
        n = np.cross(b - a, cc - a)
        assert abs(np.dot(np.asarray(c["point"]) - a, n / np.linalg.norm(n))) < 1e-9

    # The chosen body's own centre of mass, from trimesh's mass properties of its submesh.
    sub = trimesh.Trimesh(vertices=tri[mine].reshape(-1, 3),
                          faces=np.arange(3 * int(mine.sum())).reshape(-1, 3))
    sub.merge_vertices()
    assert sub.is_watertight
    com = sub.center_mass
    np.testing.assert_allclose(com, bracket.center_mass, atol=1e-9)
    np.testing.assert_allclose(d["frame"]["center_of_mass"], com, atol=1e-9)
    assert d["frame"]["reference"] == "center_of_mass"
    # The torque scale is measured on the bracket alone: the cube, 7 units away, is farther
    # from the bracket's centre than any point of the bracket.
    reach = np.linalg.norm(tri[mine].reshape(-1, 3) - com, axis=1).max()
    assert d["frame"]["torque_scale"] <= reach + 1e-9

    L = d["frame"]["torque_scale"]
    p = np.array([c["point"] for c in d["fixture"]["contacts"]])
    n = np.array([c["normal"] for c in d["fixture"]["contacts"]])
    W = np.hstack([n, np.cross(p - com, n) / L])
    q = _qhull_quality(W)
    assert q == pytest.approx(d["fixture"]["quality"], abs=1e-9)
    assert q > 0.05  # a real fixture of the bracket, not the rigid pair's 0.07 compromise


def test_rigid_keeps_the_assembly_and_says_so(bodies):
    tri, _, _ = bodies
    r = fc.solve(tri, bodies="rigid", restarts=1, kicks=0, target_candidates=2000,
                 upper_bound=False)
    d = r.to_dict()
    assert d["stats"]["body"]["mode"] == "rigid"
    assert any(w["code"] == "rigid_assembly" and "one rigid assembly" in w["message"]
               for w in d["warnings"])
    # About the centre of mass of both bodies together.
    np.testing.assert_allclose(d["frame"]["center_of_mass"], r.part.center_of_mass)


def test_cli_exits_2_listing_the_bodies_then_solves_body_0(bodies, tmp_path, capsys):
    tri, _, _ = bodies
    path = tmp_path / "two.stl"
    path.write_bytes(binary_stl(tri))
    assert cli_main(["solve", str(path), "--restarts", "1", "--target-candidates", "2000",
                     "--no-upper-bound"]) == 2
    err = capsys.readouterr().err
    assert "2 bodies" in err and "body 0:" in err and "body 1:" in err
    out = tmp_path / "r.json"
    assert cli_main(["solve", str(path), "--body", "0", "--restarts", "1",
                     "--target-candidates", "2000", "--no-upper-bound", "--json",
                     str(out)]) == 0
    import json

    data = json.loads(out.read_text())
    assert all(c["face"] >= CUBE_FACES for c in data["fixture"]["contacts"])


# -- the service: a real server process -----------------------------------------------------

service = service_fixture(workers=1)
client = client_fixture()


@pytest.mark.server
def test_service_refuses_two_bodies_with_422_then_solves_body_0(bodies, client):
    tri, cube, bracket = bodies
    response = client.post("/v1/meshes", content=binary_stl(tri),
                           headers={"Content-Type": "model/stl"})
    assert response.status_code == 201, response.text
    mesh = response.json()
    assert mesh["bodies"] == 2 and [b["index"] for b in mesh["body_details"]] == [0, 1]
    fast = {"target_candidates": 2000, "restarts": 1, "upper_bound": False}

    answer = client.post("/v1/jobs", json={"mesh_id": mesh["id"], **fast})
    assert answer.status_code == 422, answer.text
    assert answer.headers["content-type"].startswith("application/problem+json")
    problem = answer.json()
    assert problem["type"] == "/problems/multiple-bodies" and problem["count"] == 2
    assert [b["faces"]["first"] for b in problem["bodies"]] == [CUBE_FACES, 0]
    assert problem["bodies"][0]["volume"] == pytest.approx(bracket.volume, rel=1e-9)
    assert problem["bodies"][1]["volume"] == pytest.approx(cube.volume, rel=1e-9)

    out_of_range = client.post("/v1/jobs", json={"mesh_id": mesh["id"], "body": 2, **fast})
    assert out_of_range.status_code == 422
    assert [e["field"] for e in out_of_range.json()["errors"]] == ["body"]

    from .service_support.api import wait_job

    answer = client.post("/v1/jobs", json={"mesh_id": mesh["id"], "body": 0, **fast})
    assert answer.status_code == 202, answer.text
    job = wait_job(client, answer.json()["id"])
    assert job["status"] == "succeeded", job
    assert job["params"]["body"] == 0 and job["params"]["bodies"] == "one"
    labels = _components(tri)
    mine = labels == labels[CUBE_FACES]
    assert all(mine[c["face"]] for c in job["result"]["fixture"]["contacts"])


def test_open_bodies_are_ranked_by_area_and_have_no_volume():
    cube = trimesh.creation.box([1.0, 1.0, 1.0]).triangles  # closed, area 6
    tray = trimesh.creation.box([2.0, 2.0, 2.0])
    tray = tray.triangles[tray.face_normals[:, 2] < 0.5] + 10.0  # open top, area 20
    part = fc.load_part(np.concatenate([cube, tray]))
    assert part.bodies == 2 and not part.watertight
    first, second = part.body_table
    assert first["faces"]["first"] == len(cube) and first["volume"] is None
    assert first["area"] == pytest.approx(20.0) and not first["watertight"]
    assert second["volume"] == pytest.approx(1.0) and second["watertight"]


def test_a_closed_body_wound_inward_among_several_is_turned_outward():
    cube = trimesh.creation.box([1.0, 1.0, 1.0]).triangles
    big = trimesh.creation.box([3.0, 3.0, 3.0]).triangles + 10.0
    part = fc.load_part(np.concatenate([cube[:, ::-1], big]))  # the small cube inside out
    tri = np.asarray(part.mesh.vertices)[part.mesh.faces]
    labels = _components(tri)
    for lab in np.unique(labels):
        t = tri[labels == lab]
        signed = np.einsum("ij,ij->", t[:, 0], np.cross(t[:, 1], t[:, 2])) / 6.0
        assert signed > 0  # outward: positive enclosed volume
    assert part.winding_repaired
