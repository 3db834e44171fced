"""fixture_core.corners: each column formula gives the bits of the expression it replaces."""

import numpy as np
import pytest
import trimesh

from fixture_core.contacts import longest_edges
from fixture_core.corners import Corners


def _bits(a):
    return np.asarray(a, np.float64).view(np.int64)


def _meshes():
    rng = np.random.default_rng(5)
    sphere = trimesh.creation.icosphere(3)
    box = trimesh.creation.box((3.0, 2.0, 1.0))
    # Faces through the origin (signed zeros in the tetrahedron volumes), far from the
    # origin (the mass integrals' offset), and random soups of every scale.
    yield box.vertices, box.faces
    yield sphere.vertices * 37.1 + 5e3, sphere.faces
    soup = rng.normal(size=(2000, 3)) * rng.uniform(1e-3, 1e3, (2000, 1))
    yield soup, rng.integers(0, 2000, (5000, 3))
    flat = np.c_[rng.normal(size=(300, 2)), np.zeros(300)]
    yield flat, rng.integers(0, 300, (700, 3))


def _trimesh_mass(mesh):
    """``mesh.mass_properties``' volume and centre (the crosses of the unshifted corners)."""
    from trimesh.triangles import mass_properties

    m = mass_properties(mesh.triangles, crosses=mesh.triangles_cross, skip_inertia=True)
    return m["volume"], m["center_mass"]


@pytest.mark.parametrize("case", range(4))
def test_columns_give_the_bits_of_the_triangle_expressions(case):
    vertices, faces = list(_meshes())[case]
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    c = Corners(vertices, faces)
    tri = vertices[faces]
    part_cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    np.testing.assert_array_equal(_bits(np.stack(c.part_cross(), 1)), _bits(part_cross))
    np.testing.assert_array_equal(_bits(c.area(c.part_cross())),
                                  _bits(0.5 * np.linalg.norm(part_cross, axis=1)))
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    np.testing.assert_array_equal(_bits(np.stack(c.trimesh_cross(), 1)),
                                  _bits(mesh.triangles_cross))
    np.testing.assert_array_equal(_bits(c.trimesh_area()), _bits(mesh.area_faces))
    np.testing.assert_array_equal(_bits(c.longest_edges()), _bits(longest_edges(tri)))
    points = tri[:, 0] + tri[:, 1]
    points += tri[:, 2]
    points /= 3.0  # as the contact set's _assemble computes its centroids
    np.testing.assert_array_equal(_bits(c.centroids()), _bits(points))
    six = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))
    np.testing.assert_array_equal(_bits(c.six_volumes()), _bits(six))
    with np.errstate(invalid="ignore", divide="ignore"):
        np.testing.assert_array_equal(
            _bits(c.solid_centroid(six)),
            _bits((six[:, None] * tri.sum(1)).sum(0) / (4.0 * six.sum())))
    with np.errstate(invalid="ignore", divide="ignore"):  # the flat case has no volume
        volume, com = c.mass()
        want_volume, want_com = _trimesh_mass(mesh)
    assert _bits(volume) == _bits(want_volume)
    np.testing.assert_array_equal(_bits(com), _bits(want_com))
    from fixture_core.extent import circumradii

    np.testing.assert_array_equal(_bits(c.circumradii(points)), _bits(circumradii(tri, points)))
    fresh = Corners(vertices, faces)
    with np.errstate(invalid="ignore", divide="ignore"):
        fresh.mass()  # keeps the areas of the crosses it computed
    np.testing.assert_array_equal(_bits(fresh.trimesh_area()), _bits(mesh.area_faces))
    keep = np.arange(len(faces)) % 3 != 1
    sub = c.subset(keep)
    np.testing.assert_array_equal(_bits(sub.longest_edges()), _bits(longest_edges(tri[keep])))
