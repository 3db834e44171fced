"""The contact mesh: conforming refinement, file-face provenance, edge neighbours."""

import numpy as np
import pytest
import trimesh

import fixture_core as fc
from fixture_core import contacts as C
from fixture_core.contacts import edge_adjacency, refine, refined_counts


def test_refinement_is_conforming_and_bounded(bracket_part):
    cs = fc.build_contact_set(bracket_part, max_edge=0.2)
    mesh = cs.to_trimesh()
    assert mesh.is_watertight  # no T-junctions: every edge still has exactly two faces
    edges = np.linalg.norm(mesh.vertices[mesh.edges_unique[:, 0]] - mesh.vertices[mesh.edges_unique[:, 1]], axis=1)
    assert edges.max() <= 0.2 + 1e-12
    assert np.isclose(cs.areas.sum(), bracket_part.mesh.area)
    # Every interior candidate has three edge neighbours on a closed mesh.
    assert np.all(cs.adjacency.sum(axis=1) == 3)


def test_candidates_remember_their_file_face(bracket_part):
    cs = fc.build_contact_set(bracket_part, max_edge=0.3)
    part = bracket_part
    # The candidate's centroid lies in the plane of its source face, with the same normal.
    k = np.searchsorted(part.face_map, cs.source_face)
    n_face = part.mesh.face_normals[k]
    np.testing.assert_allclose(cs.normals, -n_face, atol=1e-9)
    off = np.einsum("ij,ij->i", cs.points - part.mesh.triangles[k][:, 0], n_face)
    assert np.abs(off).max() < 1e-9


def test_default_size_is_about_target(bracket_part):
    cs = fc.build_contact_set(bracket_part, target_candidates=5000)
    assert 0.5 * 5000 <= len(cs) <= 2.0 * 5000


def test_never_coarser_than_input(box_part):
    cs = fc.build_contact_set(box_part, target_candidates=1000)
    assert len(cs) == 3422
    np.testing.assert_array_equal(np.sort(cs.source_face), np.arange(3422))


def test_refine_single_triangle_split_counts():
    V = np.array([[0, 0, 0], [4, 0, 0], [0, 1, 0]], float)
    F = np.array([[0, 1, 2]])
    V2, F2, parent = refine(V, F, 1.1)
    assert np.all(parent == 0)
    tri = V2[F2]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert np.isclose(area.sum(), 2.0)
    # Orientation kept: every child has the parent's normal direction (+z).
    assert np.all(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 2] > 0)


@pytest.mark.parametrize("n", [1, 2, 5])
def test_edge_adjacency_of_strip(n):
    # A strip of n quads = 2n triangles in a row: interior triangles have 2 neighbours.
    F = []
    for i in range(n):
        a, b, c, d = 2 * i, 2 * i + 2, 2 * i + 3, 2 * i + 1
        F += [[a, b, c], [a, c, d]]
    adj = edge_adjacency(np.array(F))
    assert adj.sum() == 2 * (2 * n - 1)


def _trial_count(vertices, faces, h):
    """The count the old ``_choose_h`` made: a real refinement of the faces, each alone."""
    tri = np.asarray(vertices)[faces].reshape(-1, 3)
    return len(refine(tri, np.arange(len(tri)).reshape(-1, 3), h)[1])


def _random_triangles(rng, n):
    """Fat, skinny and needle triangles in random positions and windings."""
    out = []
    for _ in range(n):
        kind = rng.integers(3)
        if kind == 0:
            t = rng.normal(size=(3, 3)) * rng.uniform(0.1, 10, size=3)
        else:
            long = rng.uniform(1, 50)
            tall = rng.uniform(1e-3, 2) if kind == 1 else rng.uniform(1, 20)
            t = np.array([[0, 0, 0], [long, 0, 0], [rng.uniform(-5, long + 5), tall, 0]])
            t = t @ np.linalg.qr(rng.normal(size=(3, 3)))[0] + rng.normal(size=3) * 10
        out.append(t if rng.random() < 0.5 else t[::-1])
    return np.array(out)


def test_refined_counts_equal_the_refinement_on_random_triangles():
    rng = np.random.default_rng(13)
    tri = _random_triangles(rng, 300)
    for t in tri:
        h = rng.uniform(0.03, 1.5) * np.linalg.norm(t[1] - t[0])
        V, F = t, np.array([[0, 1, 2]])
        assert refined_counts(V, F, h)[0] == len(refine(V, F, h)[1])
    # All at once, per face, against the parent of every child of one refinement.
    V, F = tri.reshape(-1, 3), np.arange(3 * len(tri)).reshape(-1, 3)
    for h in (0.5, 2.0, 7.0):
        expected = np.bincount(refine(V, F, h)[2], minlength=len(F))
        np.testing.assert_array_equal(refined_counts(V, F, h), expected)


def test_refined_counts_equal_the_refinement_on_meshes(bracket_mesh, sphere_mesh, box_triangles):
    rng = np.random.default_rng(5)
    meshes = [bracket_mesh, sphere_mesh, trimesh.creation.box((30.0, 20.0, 10.0)),
              trimesh.creation.cylinder(radius=1.0, height=3.0, sections=48),
              fc.load_part(box_triangles).mesh]
    for mesh in meshes:
        size = float(np.linalg.norm(mesh.extents))
        for div in (3, 10, 30, 60):
            h = size / div * rng.uniform(0.8, 1.25)
            V, F, parent = refine(mesh.vertices, mesh.faces, h)
            counts = refined_counts(mesh.vertices, mesh.faces, h)
            np.testing.assert_array_equal(counts, np.bincount(parent, minlength=len(mesh.faces)))


def test_refined_counts_stop_after_the_round_limit():
    V = np.array([[0, 0, 0], [64.0, 0, 0], [0, 64.0, 0]])
    F = np.array([[0, 1, 2]])
    assert refined_counts(V, F, 1.0, rounds=2)[0] == 16  # two rounds of 1 -> 4, then stop


@pytest.mark.parametrize("target", [1000, 5000, 20_000, 200_000])
def test_chosen_h_is_the_one_trial_refinements_chose(monkeypatch, bracket_part, box_part, target):
    # The counting changed (closed form instead of trial refinements), the choice must not.
    parts = [bracket_part, box_part, fc.load_part(trimesh.creation.box()),
             fc.load_part(trimesh.creation.icosphere(3, radius=5.0))]
    for part in parts:
        new = C._choose_h(part, target)
        with monkeypatch.context() as m:
            m.setattr(C, "_child_count", _trial_count)
            old = C._choose_h(part, target)
        assert new == old, (len(part.mesh.faces), target)


def test_million_candidates_from_the_box_in_one_refinement(monkeypatch):
    part = fc.load_part(trimesh.creation.box())
    calls = []
    real = C.refine
    monkeypatch.setattr(C, "refine", lambda *a: calls.append(1) or real(*a))
    cs = fc.build_contact_set(part, target_candidates=1_048_576)
    # 12 * 4^8: the nearest of the 4x staircase (the next step, 2x more, is farther in ratio).
    assert len(cs) == 786_432 and len(calls) == 1


def _reference_adjacency(faces):
    """Faces sharing an edge of exactly two faces, by a dictionary of edges."""
    owners = {}
    for f, tri in enumerate(faces):
        for k in range(3):
            owners.setdefault(frozenset((int(tri[k]), int(tri[(k + 1) % 3]))), []).append(f)
    pairs = {(a, b) for fs in owners.values() if len(fs) == 2 for a, b in (fs, fs[::-1])}
    rows, cols = zip(*sorted(pairs), strict=True) if pairs else ((), ())
    import scipy.sparse as sp

    n = len(faces)
    return sp.csr_array((np.ones(len(rows), bool), (rows, cols)), shape=(n, n))


def test_edge_adjacency_equals_a_dictionary_of_edges(bracket_part):
    cs = fc.build_contact_set(bracket_part, max_edge=0.5)
    # A non-manifold edge (three faces), and two faces that share two edges (a fold).
    odd = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [5, 6, 7], [6, 5, 7], [7, 8, 9]])
    for faces in (cs.faces, odd):
        got, want = edge_adjacency(faces), _reference_adjacency(faces)
        assert got.has_canonical_format
        np.testing.assert_array_equal(got.indptr, want.indptr)
        np.testing.assert_array_equal(got.indices, want.indices)


def _plain_refine(V, F, h):
    """refine's loop without its shortcuts: every face measured every round."""
    parent = np.arange(len(F))
    for _ in range(64):
        d = V[F] - V[F[:, [1, 2, 0]]]
        s = np.einsum("ijk,ijk->ij", d, d) > h * h
        if not s.any():
            break
        V, F, origin = C._split(V, F, s)
        parent = parent[origin]
    return V, F, parent


def test_refine_skipping_finished_faces_changes_nothing(bracket_mesh):
    V0, F0 = np.asarray(bracket_mesh.vertices), np.asarray(bracket_mesh.faces, np.int64)
    for h in (0.05, 0.3, 1.0):
        for got, want in zip(refine(V0, F0, h), _plain_refine(V0, F0, h), strict=True):
            np.testing.assert_array_equal(got, want)


def test_split_numbers_new_vertices_as_numpy_unique_did(monkeypatch, bracket_mesh):
    # _split numbers the split edges by one packed sort; np.unique's inverse is the reference.
    def numpy_rank(key, span):
        uniq, first, inverse = np.unique(key, return_index=True, return_inverse=True)
        return inverse, first, np.bincount(inverse)

    V0, F0 = np.asarray(bracket_mesh.vertices), np.asarray(bracket_mesh.faces, np.int64)
    for h in (0.1, 0.6):
        new = refine(V0, F0, h)
        with monkeypatch.context() as m:
            m.setattr(C, "dense_rank", numpy_rank)
            old = refine(V0, F0, h)
        for got, want in zip(new, old, strict=True):
            np.testing.assert_array_equal(got, want)


def _refine_measuring_every_face(V, F, h):
    """refine as it was: every face not unsplit last round measured again each round."""
    parent = np.arange(len(F), dtype=np.int64)
    done = 0
    for _ in range(64):
        s = np.zeros(F.shape, bool)
        tri = V[F[done:]]
        d = tri - tri[:, [1, 2, 0]]
        s[done:] = np.einsum("ijk,ijk->ij", d, d) > h * h
        if not s.any():
            break
        done = int(np.count_nonzero(~s.any(1)))
        V, F, origin = C._split(V, F, s)
        parent = parent[origin]
    return V, F, parent


@pytest.mark.parametrize("offset", [0.0, 1e4])
def test_refine_skips_only_faces_that_cannot_be_long(bracket_mesh, offset):
    # Children of a face split on all three edges are taken as short without measuring
    # them when its longest edge is well below 2 h: the mesh must be the measured one.
    rng = np.random.default_rng(2)
    meshes = [trimesh.creation.box((3.0, 2.0, 1.0)), trimesh.creation.icosphere(2),
              bracket_mesh]
    for mesh in meshes:
        V = np.asarray(mesh.vertices, np.float64) + offset
        F = np.asarray(mesh.faces, np.int64)
        edges = np.linalg.norm(V[F] - V[F][:, [1, 2, 0]], axis=2)
        for h in list(np.quantile(edges, [0.05, 0.3, 0.8])) + [float(edges.max()) / 3.7]:
            h *= rng.uniform(0.9, 1.1)
            got, want = C.refine(V, F, h), _refine_measuring_every_face(V, F, h)
            for g, w in zip(got, want, strict=True):
                np.testing.assert_array_equal(g, w)
