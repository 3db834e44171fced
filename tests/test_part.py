"""Part loading: face indices stay those of the file, whatever is dropped or repaired."""

import numpy as np
import trimesh

import fixture_core as fc


def test_face_map_follows_file_order_with_drops():
    box = trimesh.creation.box()
    tri = box.triangles.copy()
    degenerate = np.array([[[0, 0, 0], [1, 0, 0], [2, 0, 0]]], float) * 0.1  # collinear
    soup = np.concatenate([tri[:3], degenerate, tri[3:6], tri[2:3], tri[6:]])  # + a duplicate
    part = fc.load_part(soup)
    assert part.file_triangles == 14
    assert part.dropped_duplicate == 1
    assert part.dropped_degenerate == 1
    # Every kept, offerable face is the same triangle as the file's triangle at face_map.
    for k, f in enumerate(part.face_map):
        if part.offerable[k]:
            a = np.sort(part.mesh.triangles[k].round(9), axis=0)
            b = np.sort(soup[f].round(9), axis=0)
            np.testing.assert_allclose(a, b)
    assert 3 not in part.face_map[part.offerable]  # the degenerate one
    assert 6 in part.face_map and 7 not in part.face_map  # the duplicate of 2 (index 7) dropped
    assert part.watertight


def test_inverted_winding_is_repaired_and_reported():
    box = trimesh.creation.box()
    inverted = box.triangles[:, ::-1]
    part = fc.load_part(inverted)
    assert part.winding_repaired
    assert part.volume > 0
    assert any(w.code == "winding_repaired" and "winding" in w.message for w in part.warnings)


def test_inconsistent_winding_is_repaired():
    tri = trimesh.creation.box().triangles.copy()
    tri[[1, 4]] = tri[[1, 4]][:, ::-1]
    part = fc.load_part(tri)
    assert part.winding_repaired and part.mesh.is_winding_consistent
    assert part.volume > 0
    np.testing.assert_array_equal(part.face_map, np.arange(12))


def test_open_mesh_accepted_with_warning():
    tri = trimesh.creation.box().triangles[:-1]
    part = fc.load_part(tri)
    assert not part.watertight
    assert any(w.code == "open_mesh" and "not watertight" in w.message for w in part.warnings)
    assert part.summary()["warnings"][0]["code"] == "open_mesh"


def test_summary_is_plain_json(box_part):
    import json

    s = box_part.summary()
    json.dumps(s)
    assert s["triangles"] == 3422 and s["watertight"] and abs(s["volume"] - 6.0) < 1e-9


def test_disconnected_bodies_are_reported():
    tri = trimesh.creation.box().triangles
    part = fc.load_part(np.concatenate([tri, tri + 5.0]))
    assert part.bodies == 2 and part.summary()["bodies"] == 2
    assert any(w.code == "multiple_bodies" and w.details["bodies"] == 2 for w in part.warnings)
