"""The compiled load passes (fixture_core.loadkernel) give the numpy path's Part to the bit.

Each mesh is loaded twice, once with the compiled passes forced on (any size) and once with
the numpy ones forced; every array and table of the two Parts must be identical (bytes,
dtype and shape), and so must the contact sets built from them. The numpy path itself is
checked against ``np.unique``, trimesh and union-find in tests/test_part.py.
"""

import numpy as np
import pytest
import trimesh

import fixture_core as fc
from fixture_core import merge
from fixture_core.contacts import build_contact_set
from fixture_core.shapes import paper_box

pytest.importorskip("numba")


def _load(tri, compiled: bool, monkeypatch):
    with monkeypatch.context() as m:
        m.setattr(merge, "COMPILED_MIN_TRIANGLES", 0 if compiled else 2**62)
        part = fc.load_part(np.asarray(tri))
        if compiled:
            assert merge.compiled_kernels(part.file_triangles) is not None
        return part


def _same(a, b):
    """Bytes, dtype and shape."""
    if a is None or b is None:
        assert a is None and b is None
        return
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape
    assert a.tobytes() == b.tobytes()


def _assert_identical(a, b):
    for name in ("face_map", "offerable", "body_of", "center_of_mass", "edge_pairs"):
        _same(getattr(a, name), getattr(b, name))
    _same(a.mesh.vertices, b.mesh.vertices)
    _same(a.mesh.faces, b.mesh.faces)
    assert (a.volume, a.size, a.watertight, a.winding_repaired, a.bodies) == (
        b.volume, b.size, b.watertight, b.winding_repaired, b.bodies)
    assert a.summary() == b.summary()
    assert (a.corners is None) == (b.corners is None)
    if a.corners is not None:
        for ka, kb in zip(a.corners.c, b.corners.c, strict=True):
            for x, y in zip(ka, kb, strict=True):
                _same(x, y)
    ca, cb = build_contact_set(a), build_contact_set(b)
    for name in ("vertices", "faces", "points", "normals", "areas", "source_face", "offerable"):
        _same(getattr(ca, name), getattr(cb, name))
    for name in ("indptr", "indices", "data"):
        _same(getattr(ca.adjacency, name), getattr(cb.adjacency, name))


def _manifold(m):
    mesh = m.to_mesh()
    return np.asarray(mesh.vert_properties, np.float64)[:, :3][np.asarray(mesh.tri_verts)]


def _meshes():
    rng = np.random.default_rng(11)
    box = trimesh.creation.box((3.0, 2.0, 1.0)).triangles
    cube = trimesh.creation.box().triangles
    out = {"paper_box": paper_box(3422), "box_12": box, "icosphere": trimesh.creation.icosphere(
        3).triangles}
    flipped = paper_box(3422)
    flipped[::5] = flipped[::5, ::-1]
    out["inconsistent"] = flipped
    out["inverted"] = paper_box(2000)[:, ::-1]
    out["open"] = paper_box(3422)[:-25]
    zero = box[:4].copy()
    zero[:, 2] = (zero[:, 0] + zero[:, 1]) / 2  # zero area, three distinct vertices
    out["duplicates_and_zero_area"] = np.concatenate(
        [box, box[[1, 7]], box[[4]][:, ::-1], zero, [[box[0, 0], box[0, 0], box[0, 2]]]])
    out["stray_zero_area"] = np.concatenate([box, zero[:1]])
    out["three_bodies_one_inverted"] = np.concatenate(
        [box, cube[:, ::-1] + 5.0, trimesh.creation.icosphere(1).triangles - 5.0])
    out["bodies_touching_at_a_vertex"] = np.concatenate([cube, cube + 1.0])
    soup = cube[None] * rng.uniform(0.1, 1, (200, 1, 1, 1)) + rng.uniform(-20, 20, (200, 1, 1, 3))
    out["shuffled_soup_200_bodies"] = soup.reshape(-1, 3, 3)[rng.permutation(2400)]
    # Corners that share nothing: every corner its own vertex, so the merge's first table
    # fills and the merge is redone with a larger one.
    out["distinct_corners"] = rng.uniform(-1, 1, (3000, 3, 3))
    jitter = paper_box(1000)
    out["jittered_below_quantum"] = jitter + rng.uniform(-1, 1, jitter.shape) * 3e-10
    try:
        import manifold3d as m3d
    except ImportError:
        return out
    a = m3d.Manifold.cube((3, 2, 1), True)
    hole = m3d.Manifold.cylinder(3, 0.3, 0.3, 24, True)
    out["manifold_frame_and_two_more_bodies"] = _manifold(
        a - hole - hole.translate((1, 0, 0)) + m3d.Manifold.sphere(0.7, 32).translate((6, 0, 0))
        + m3d.Manifold.cube((1, 1, 1)).translate((-6, 0, 0)))
    out["manifold_hollow"] = _manifold(a - m3d.Manifold.sphere(0.4, 32))  # two shells
    return out


MESHES = _meshes()


@pytest.mark.parametrize("name", sorted(MESHES))
def test_compiled_passes_give_the_numpy_part(monkeypatch, name):
    tri = MESHES[name]
    _assert_identical(_load(tri, True, monkeypatch), _load(tri, False, monkeypatch))


def test_compiled_passes_on_a_large_box(monkeypatch):
    # Above the default threshold, where the service's workers take the compiled passes.
    tri = paper_box(120_000)
    _assert_identical(_load(tri, True, monkeypatch), _load(tri, False, monkeypatch))


def test_merge_is_exact_when_every_cell_hashes_to_one_slot(monkeypatch):
    # With zero multipliers every cell probes from the same slot: equal cells must still be
    # told apart by comparing the cells themselves.
    tri = np.concatenate([paper_box(500), paper_box(200) + 3.0])
    want = _load(tri, False, monkeypatch)
    with monkeypatch.context() as m:
        m.setattr(merge, "_MULTIPLIERS", (0, 0, 0, 0))
        got = _load(tri, True, monkeypatch)
    _assert_identical(got, want)


def test_only_large_meshes_in_processes_with_numba_take_the_compiled_passes():
    import sys

    assert merge.compiled_kernels(merge.COMPILED_MIN_TRIANGLES - 1) is None
    assert "numba" in sys.modules  # imported by importorskip above
    assert merge.compiled_kernels(merge.COMPILED_MIN_TRIANGLES) is not None


def test_non_finite_coordinates_are_refused_on_both_paths(monkeypatch):
    tri = paper_box(1000)
    tri[500, 1, 2] = np.nan
    for compiled in (True, False):
        with pytest.raises(fc.InvalidMeshError, match="non-finite"):
            _load(tri, compiled, monkeypatch)


def test_compiled_wrenches_are_numpys():
    from fixture_core import passkernel

    rng = np.random.default_rng(2)
    points = rng.normal(size=(5000, 3)) * rng.uniform(0, 100, (5000, 1))
    normals = rng.normal(size=(5000, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    center, L = rng.normal(size=3), 37.25
    want = np.hstack([normals, np.cross(points - center, normals) / L])
    _same(passkernel.wrenches(points, normals, center, L), want)
    # A column slice of a wider array, as the contact set's arrays may be.
    wide = np.hstack([points, normals])
    _same(passkernel.wrenches(wide[:, :3], wide[:, 3:], center, L), want)


def test_compiled_distance_bounds_are_numpys():
    from fixture_core import passkernel

    rng = np.random.default_rng(3)
    centroids = rng.normal(size=(4000, 3)) * 50.0
    radii = rng.uniform(0, 2, 4000)
    points = rng.normal(size=(7, 3)) * 50.0
    got = passkernel.lower_bounds(centroids, radii, points)
    for k, p in enumerate(points):
        d = centroids - p
        _same(got[k], np.sqrt(np.einsum("ij,ij->i", d, d)) - radii)


def test_solve_with_compiled_passes_is_the_numpy_solve(monkeypatch):
    from fixture_core import compiled

    part = fc.load_part(paper_box(6000))
    out = []
    for threshold in (0, 2**62):
        with monkeypatch.context() as m:
            m.setattr(compiled, "COMPILED_MIN_ROWS", threshold)
            out.append(fc.solve(part, restarts=2, kicks=2, seed=3, upper_bound=False).to_dict())
    for d in out:
        d.pop("stats")
    assert out[0] == out[1]


def test_compiled_corners_and_mass_are_numpys():
    from fixture_core import loadkernel
    from fixture_core.corners import Corners

    rng = np.random.default_rng(4)
    vertices = rng.normal(size=(3000, 3)) * rng.uniform(0.01, 100, (3000, 1)) + 7.0
    faces = rng.integers(0, 3000, (8000, 3))
    want = Corners(vertices, faces)
    got, area = Corners.compiled(vertices, faces, loadkernel)
    for k in range(3):
        for j in range(3):
            _same(got.c[k][j], want.c[k][j])
            _same(got.part_cross()[j], want.part_cross()[j])
    _same(area, want.area(want.part_cross()))
    v_got, com_got = got.mass()
    v_want, com_want = want.mass()
    assert v_got == v_want
    _same(com_got, com_want)
    _same(got.trimesh_area(), want.trimesh_area())
    six_got, six_want = got.six_volumes(), want.six_volumes()
    _same(six_got, six_want)
    _same(got.solid_centroid(six_got), want.solid_centroid(six_want))
    _same(got.centroids(), want.centroids())
    _same(got.longest_edges(), want.longest_edges())


@pytest.mark.parametrize("name", ["paper_box", "open", "duplicates_and_zero_area",
                                  "bodies_touching_at_a_vertex"])
def test_compiled_neighbour_table_is_numpys(monkeypatch, name):
    from fixture_core import compiled
    from fixture_core.edges import edge_pair_csr

    part = _load(MESHES[name], False, monkeypatch)
    pairs, n = part.edge_pairs, len(part.mesh.faces)
    out = []
    for threshold in (0, 2**62):
        with monkeypatch.context() as m:
            m.setattr(compiled, "COMPILED_MIN_ROWS", threshold)
            out.append(edge_pair_csr(pairs[:, 0], pairs[:, 1], n))
    for name in ("indptr", "indices", "data"):
        _same(getattr(out[0], name), getattr(out[1], name))
    assert out[0].has_sorted_indices and out[1].has_sorted_indices


def test_read_only_inputs_take_the_numpy_passes(monkeypatch):
    from fixture_core import compiled
    from fixture_core.wrench import wrenches

    rng = np.random.default_rng(5)
    points, normals = rng.normal(size=(300, 3)), rng.normal(size=(300, 3))
    want = np.hstack([normals, np.cross(points - 1.0, normals) / 2.0])
    points.flags.writeable = normals.flags.writeable = False
    with monkeypatch.context() as m:
        m.setattr(compiled, "COMPILED_MIN_ROWS", 0)
        _same(wrenches(points, normals, np.ones(3), 2.0), want)
