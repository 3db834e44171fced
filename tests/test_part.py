"""Part loading: face indices stay those of the file, whatever is dropped or repaired."""

import numpy as np
import pytest
import trimesh

import fixture_core as fc

from .conftest import shared_params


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


def _numpy_unique_rows(rows):
    """The merge as it was: numpy's row-wise unique (the reference for the packed keys)."""
    _, first, inverse, counts = np.unique(rows, axis=0, return_index=True,
                                          return_inverse=True, return_counts=True)
    return first, inverse.ravel(), counts


def _numpy_unique_columns(cols):
    return _numpy_unique_rows(np.stack(cols, axis=1))


def _assert_same_part(a, b):
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    np.testing.assert_array_equal(a.face_map, b.face_map)
    np.testing.assert_array_equal(a.offerable, b.offerable)
    np.testing.assert_array_equal(a.body_of, b.body_of)
    assert (a.dropped_degenerate, a.dropped_duplicate, a.watertight, a.winding_repaired,
            a.bodies) == (b.dropped_degenerate, b.dropped_duplicate, b.watertight,
                          b.winding_repaired, b.bodies)
    np.testing.assert_array_equal(a.center_of_mass, b.center_of_mass)


def _jittered_soup(rng):
    """Two boxes' triangles, each corner moved by less than the merge quantum, shuffled,
    with a duplicate, a reversed duplicate and a degenerate triangle."""
    box = np.concatenate([trimesh.creation.box((3.0, 2.0, 1.0)).triangles,
                          trimesh.creation.box((1.0, 1.0, 1.0)).triangles + 5.0])
    size = np.linalg.norm(np.ptp(box.reshape(-1, 3), axis=0))
    tri = box + rng.uniform(-1, 1, box.shape) * 1e-10 * size  # a tenth of the quantum
    tri = tri[rng.permutation(len(tri))]
    extra = np.array([tri[3], tri[5][::-1], [[0, 0, 0], [1, 0, 0], [2, 0, 0]]])
    return np.concatenate([tri[:10], extra, tri[10:]])


def test_packed_merge_gives_the_part_numpy_unique_gave(monkeypatch, bracket_mesh, box_triangles):
    from fixture_core import merge as merge_module

    rng = np.random.default_rng(7)
    sources = [_jittered_soup(rng) for _ in range(5)]
    sources += [bracket_mesh.triangles, box_triangles, trimesh.creation.icosphere(3).triangles]
    for tri in sources:
        new = fc.load_part(np.asarray(tri))
        with monkeypatch.context() as m:
            m.setattr(merge_module, "unique_columns", _numpy_unique_columns)
            m.setattr(merge_module, "COMPILED_MIN_TRIANGLES", 2**62)  # the numpy merge
            old = fc.load_part(np.asarray(tri))
        _assert_same_part(new, old)


def test_jitter_below_the_quantum_merges_by_grid_cell_and_keeps_file_order():
    rng = np.random.default_rng(3)
    tri = _jittered_soup(rng)
    part = fc.load_part(tri)
    # The rule, written out: corners merge when they round to the same cell of a grid of
    # merge_rel * size from the lowest corner. Jitter of a tenth of a cell mostly stays in
    # its cell; a corner near a cell's edge may fall on either side, and is then its own.
    flat = tri.reshape(-1, 3)
    lo, size = flat.min(0), np.linalg.norm(np.ptp(flat, axis=0))
    q = fc.DEFAULT_TOLERANCES.merge(size)
    used = tri[part.face_map].reshape(-1, 3)
    cells = {tuple(int(v) for v in np.round((p - lo) / q)) for p in used}
    assert len(part.mesh.vertices) == len(cells)
    assert 16 <= len(cells) < 3 * 16  # merged: each corner is in 6 triangles
    assert part.dropped_duplicate == 2 and part.dropped_degenerate == 1
    for k, f in enumerate(part.face_map):
        np.testing.assert_allclose(np.sort(part.mesh.triangles[k], 0), np.sort(tri[f], 0),
                                   atol=1e-9)


@pytest.mark.parametrize("path", shared_params())
def test_packed_merge_on_real_meshes(monkeypatch, path):
    from fixture_core import merge as merge_module

    data = path.read_bytes()
    new = fc.load_part(data)
    with monkeypatch.context() as m:
        m.setattr(merge_module, "unique_columns", _numpy_unique_columns)
        m.setattr(merge_module, "COMPILED_MIN_TRIANGLES", 2**62)  # the numpy merge
        old = fc.load_part(data)
    _assert_same_part(new, old)


def test_edge_groups_agree_with_trimesh(bracket_mesh):
    from fixture_core.part import _Edges

    box = trimesh.creation.box()
    flipped = box.faces.copy()
    flipped[[1, 4]] = flipped[[1, 4], ::-1]
    cases = [box.faces, flipped, box.faces[:-1], np.asarray(bracket_mesh.faces),
             np.concatenate([box.faces, box.faces[:2]])]  # an edge of three or four faces
    for faces in cases:
        mesh = trimesh.Trimesh(box.vertices if faces.max() < 8 else bracket_mesh.vertices,
                               faces, process=False)
        e = _Edges(np.asarray(faces, np.int64))
        assert (e.watertight, e.consistent) == (mesh.is_watertight, mesh.is_winding_consistent)


def test_closed_surface_shortcut_gives_what_the_edge_grouping_gives(bracket_mesh):
    # A closed surface is recognised from the sorted edge words alone; the pairs, the
    # winding verdict and the open faces must be those of the full grouping.
    from fixture_core.part import _Edges

    box = trimesh.creation.box()
    flipped = box.faces.copy()
    flipped[[1, 4]] = flipped[[1, 4], ::-1]
    for faces in (box.faces, flipped, np.asarray(bracket_mesh.faces)):
        faces = np.asarray(faces, np.int64)
        fast = _Edges(faces)
        assert fast._group is None  # the shortcut was taken
        slow = _Edges.__new__(_Edges)
        slow.n_faces, slow._group, slow.tail, slow.head = len(faces), None, fast.tail, fast.head
        nv = int(faces.max()) + 1
        slow._grouped(np.minimum(fast.tail, fast.head) * nv + np.maximum(fast.tail, fast.head),
                      nv)
        assert (fast.watertight, fast.consistent) == (slow.watertight, slow.consistent)
        np.testing.assert_array_equal(fast.edge_pairs(), slow.edge_pairs())
        np.testing.assert_array_equal(fast.open_faces(), slow.open_faces())


def test_bodies_from_the_edge_graph_are_the_face_graph_ones():
    # A closed surface's bodies come from the vertex graph of its sorted edges; the same
    # partition (and table) as from the faces' own edges, also where bodies touch at a
    # vertex only.
    from fixture_core.bodies import label_bodies
    from fixture_core.part import _Edges

    a = trimesh.creation.box((3.0, 2.0, 1.0))
    b = trimesh.creation.icosphere(1)
    touching = trimesh.creation.box((1.0, 1.0, 1.0))
    for parts in ([a, b.apply_translation([5, 0, 0])], [a], [a, touching.apply_translation(
            [2.0, 1.5, 1.0])]):
        mesh = trimesh.util.concatenate(parts)
        faces, vertices = np.asarray(mesh.faces), np.asarray(mesh.vertices)
        graph = _Edges(faces).vertex_graph()
        assert graph is not None
        fm = np.arange(len(faces))
        got = label_bodies(faces, vertices, fm, graph=graph)
        want = label_bodies(faces, vertices, fm)
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1] == want[1]
