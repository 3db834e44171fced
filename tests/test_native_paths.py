"""Fast paths for large native meshes (issue 13) against the computations they replace."""

import numpy as np
import trimesh

import fixture_core as fc
from fixture_core.wrench import default_torque_scale, face_torque_scale


def test_face_torque_scale_is_the_corner_maximum_to_the_bit():
    rng = np.random.default_rng(3)
    part = fc.load_part(trimesh.creation.icosphere(3))
    cs = fc.build_contact_set(part, target_candidates=5000)
    center = part.center_of_mass + rng.normal(size=3) * 0.1
    for faces in (cs.faces, cs.faces[rng.random(len(cs.faces)) < 0.3], cs.faces[:1]):
        # The old gather: every corner of every face, shared vertices many times over.
        assert face_torque_scale(cs.vertices, faces, center) == \
            default_torque_scale(cs.vertices[faces.ravel()], center)


def _meshes(bracket_mesh):
    rng = np.random.default_rng(5)
    sphere = trimesh.creation.icosphere(3)
    moved = trimesh.Trimesh(sphere.vertices * [3.0, 1.0, 0.5] + [1e3, -2e3, 5e2], sphere.faces,
                            process=False)  # far from the origin: the offset matters
    shaken = trimesh.Trimesh(sphere.vertices + rng.normal(size=sphere.vertices.shape) * 0.01,
                             sphere.faces, process=False)
    return [trimesh.creation.box((3.0, 2.0, 1.0)), sphere, moved, shaken, bracket_mesh]


def test_mass_is_trimesh_mass_properties_to_the_bit(bracket_mesh):
    from fixture_core.corners import Corners

    for mesh in _meshes(bracket_mesh):
        mesh = trimesh.Trimesh(np.array(mesh.vertices), np.array(mesh.faces), process=False)
        ref = trimesh.triangles.mass_properties(mesh.triangles, crosses=mesh.triangles_cross)
        volume, com = Corners(mesh.vertices, mesh.faces).mass()
        assert volume == ref.volume
        np.testing.assert_array_equal(com, ref.center_mass)


def _components_by_union_find(faces, n_vertices):
    parent = list(range(n_vertices))

    def root(v):
        while parent[v] != v:
            parent[v] = parent[parent[v]]
            v = parent[v]
        return v

    for a, b, c in faces:
        for u, v in ((a, b), (b, c)):
            parent[root(int(u))] = root(int(v))
    return np.array([root(int(f[0])) for f in faces])


def test_bodies_fast_paths_give_the_same_labels_and_table(bracket_mesh):
    from fixture_core.bodies import label_bodies

    box = trimesh.creation.box().triangles
    soups = [np.concatenate([box, trimesh.creation.icosphere(2).triangles + 3.0,
                             box[:, ::-1] * 0.5 - 3.0]),  # three bodies, one inward
             np.concatenate([box, box + 5.0, box[:6] - 4.0]),  # closed and open bodies
             bracket_mesh.triangles, trimesh.creation.icosphere(3).triangles]
    for tri in soups:
        part = fc.load_part(tri)
        faces, vertices = np.asarray(part.mesh.faces), np.asarray(part.mesh.vertices)
        # Components: faces with the same union-find root are one body, and no others.
        roots = _components_by_union_find(faces, len(vertices))
        same_root = roots[:, None] == roots[None]
        assert np.array_equal(same_root, part.body_of[:, None] == part.body_of[None])
        # The table without the caller's corners and areas (computed inside, the old way).
        plain_labels, plain = label_bodies(faces, vertices, part.face_map)
        np.testing.assert_array_equal(plain_labels, part.body_of)
        assert plain == list(part.body_table)
        for b in part.body_table:  # the boxes, against the corners of the body's faces
            corners = vertices[faces[part.body_of == b["index"]]].reshape(-1, 3)
            assert b["bounding_box"] == {"min": corners.min(0).tolist(),
                                         "max": corners.max(0).tolist()}


def _einsum_long_edges(V, F, h):
    """The edge test as it was: one (F, 3, 3) gather and one contraction."""
    tri = V[F]
    d = tri - tri[:, [1, 2, 0]]
    return np.einsum("ijk,ijk->ij", d, d) > h * h


def test_edge_and_corner_lengths_are_the_old_ones_to_the_bit():
    from fixture_core.contacts import _long_edges
    from fixture_core.extent import circumradii

    rng = np.random.default_rng(11)
    for scale in (1e-3, 1.0, 1e4):
        V = rng.normal(size=(500, 3)) * scale
        F = rng.integers(0, len(V), size=(3000, 3))
        tri = V[F]
        lengths = np.linalg.norm(tri - tri[:, [1, 2, 0]], axis=2)
        for h in np.quantile(lengths, [0.1, 0.5, 0.9]):
            np.testing.assert_array_equal(_long_edges(V, F, h)[0], _einsum_long_edges(V, F, h))
        # Exactly at an edge's length, where one rounding would tell.
        d = tri[:, 0] - tri[:, 1]
        h = float(np.sqrt(np.einsum("ij,ij->i", d, d)[7]))
        np.testing.assert_array_equal(_long_edges(V, F, h)[0], _einsum_long_edges(V, F, h))
        centroids = tri.mean(1)
        dd = tri - centroids[:, None]
        np.testing.assert_array_equal(circumradii(tri, centroids),
                                      np.sqrt(np.einsum("ijk,ijk->ij", dd, dd).max(axis=1)))
        # And the radius bounds every point of the triangle (barycentric samples).
        w = rng.dirichlet(np.ones(3), size=len(tri))
        inside = np.einsum("ij,ijk->ik", w, tri)
        assert np.all(np.linalg.norm(inside - centroids, axis=1)
                      <= circumradii(tri, centroids) * (1 + 1e-12))


def test_longest_edges_are_the_old_norms_to_the_bit():
    from fixture_core.contacts import longest_edges

    rng = np.random.default_rng(13)
    for scale in (1e-4, 1.0, 1e5):
        tri = rng.normal(size=(20000, 3, 3)) * scale
        old = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2).max(1)
        np.testing.assert_array_equal(longest_edges(tri), old)
        # Independent: the three lengths written out.
        edges = [np.sqrt(((tri[:, (k + 1) % 3] - tri[:, k]) ** 2).sum(1)) for k in range(3)]
        np.testing.assert_allclose(longest_edges(tri), np.max(edges, axis=0), rtol=1e-15)


def _t_junction_box():
    """A box whose first triangle is split at the midpoint m of its edge ab, with the
    zero-area triangle (a, b, m) that closes the T-junction."""
    tri = trimesh.creation.box().triangles
    a, b, c = tri[0]
    m = (a + b) / 2
    return np.concatenate([[[a, m, c], [m, b, c]], tri[1:], [[a, b, m]]])


def _expected_faces(tri):
    """The rule, with trimesh: without the zero-area faces if that is watertight, else with
    them if that is, else without them."""
    part = fc.load_part(tri)  # only for the merged vertices' grid, see below
    flat = tri.reshape(-1, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    zero = area <= fc.DEFAULT_TOLERANCES.area(part.size)
    merged = trimesh.Trimesh(flat, np.arange(len(flat)).reshape(-1, 3))  # merges vertices
    lean = trimesh.Trimesh(merged.vertices, merged.faces[~zero], process=False)
    full = trimesh.Trimesh(merged.vertices, merged.faces, process=False)
    if lean.is_watertight:
        return np.flatnonzero(~zero)
    return np.arange(len(tri)) if full.is_watertight else np.flatnonzero(~zero)


def test_zero_area_faces_kept_exactly_when_they_close_the_surface():
    box = trimesh.creation.box().triangles
    line = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], float) + 5.0
    pillow = line[[[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]]]  # closed, all zero area
    a, b = box[0][0], box[0][1]
    stray = np.array([[a, b, (a + b) / 2]])  # a third face on the edge ab
    cases = {"t_junction": _t_junction_box(), "closed_pillow": np.concatenate([box, pillow]),
             "stray": np.concatenate([box, stray]), "open_t": _t_junction_box()[1:]}
    chosen = {}
    for name, tri in cases.items():
        part = fc.load_part(tri)
        np.testing.assert_array_equal(part.face_map, _expected_faces(tri), err_msg=name)
        chosen[name] = len(part.face_map) == len(tri)
    # Both outcomes are exercised.
    assert chosen == {"t_junction": True, "closed_pillow": False, "stray": False,
                      "open_t": False}


def _adjacency_by_dictionary(faces):
    """Faces sharing an edge that exactly two faces have, from a dictionary of edges."""
    owners = {}
    for f, row in enumerate(np.asarray(faces)):
        for k in range(3):
            owners.setdefault(frozenset((int(row[k]), int(row[(k + 1) % 3]))), []).append(f)
    pairs = {tuple(sorted(v)) for v in owners.values() if len(v) == 2}
    return {(i, j) for i, j in pairs} | {(j, i) for i, j in pairs}


def test_unrefined_adjacency_from_the_load_is_edge_adjacency(bracket_mesh):
    from fixture_core.contacts import edge_adjacency

    box = trimesh.creation.box().triangles
    flipped = box.copy()
    flipped[::4] = flipped[::4, ::-1]  # winding repaired during the load
    sources = [box, flipped, box[:-2], _t_junction_box(), np.concatenate([box, box + 3.0]),
               np.concatenate([box, [[box[0][0], box[0][1], box[0][0] + [0, 0, 0.3]]]]),
               bracket_mesh.triangles]  # the sixth: an edge of three faces
    for tri in sources:
        part = fc.load_part(tri)
        assert part.edge_pairs is not None
        cs = fc.build_contact_set(part, max_edge=np.inf)
        ref = edge_adjacency(part.mesh.faces)
        assert cs.adjacency.shape == ref.shape
        np.testing.assert_array_equal(cs.adjacency.indptr, ref.indptr)
        np.testing.assert_array_equal(cs.adjacency.indices, ref.indices)
        rows, cols = cs.adjacency.nonzero()
        assert set(zip(rows.tolist(), cols.tolist(), strict=True)) == \
            _adjacency_by_dictionary(part.mesh.faces)
