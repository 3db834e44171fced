"""The contact mesh: conforming refinement, file-face provenance, edge neighbours."""

import numpy as np
import pytest

import fixture_core as fc
from fixture_core.contacts import edge_adjacency, refine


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
