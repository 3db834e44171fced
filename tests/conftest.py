"""Shared fixtures: generated parts (always available) and the shared real meshes (optional)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

import fixture_core as fc
from fixture_core.shapes import paper_box

REPO = Path(__file__).resolve().parents[1]
SHARED_MESHES = REPO.parent / "shared" / "meshes"


def shared_mesh_paths():
    """Paths of ../shared/meshes/*.stl, or an empty list when the folder is absent."""
    return sorted(SHARED_MESHES.glob("*.stl")) if SHARED_MESHES.is_dir() else []


needs_shared = pytest.mark.skipif(
    not SHARED_MESHES.is_dir(),
    reason=f"real workpiece meshes not found at {SHARED_MESHES} (../shared/meshes beside the repo)",
)


def shared_params():
    """Parametrize over the shared meshes, or one skipped case that says why."""
    paths = shared_mesh_paths()
    if not paths:
        return [pytest.param(None, marks=needs_shared, id="shared-meshes-missing")]
    return [pytest.param(p, id=p.name) for p in paths]


@pytest.fixture(scope="session")
def box_triangles():
    """The paper's parallelepiped as file triangles (3,422, 3, 3), in file order."""
    return paper_box(3422)


@pytest.fixture(scope="session")
def box_part(box_triangles):
    return fc.load_part(box_triangles)


@pytest.fixture(scope="session")
def bracket_mesh():
    """An L-shaped bracket with a through hole, built with manifold3d booleans."""
    import manifold3d as m3d

    base = m3d.Manifold.cube([4.0, 3.0, 0.6])
    wall = m3d.Manifold.cube([0.6, 3.0, 2.5])
    hole = m3d.Manifold.cylinder(1.0, 0.5, 0.5, 48).translate([2.5, 1.5, -0.2])
    solid = (base + wall) - hole
    mesh = solid.to_mesh()
    return trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts))


@pytest.fixture(scope="session")
def bracket_part(bracket_mesh):
    return fc.load_part(bracket_mesh)


@pytest.fixture(scope="session")
def sphere_mesh():
    return trimesh.creation.icosphere(subdivisions=3, radius=1.0)


@pytest.fixture(scope="session")
def cylinder_mesh():
    return trimesh.creation.cylinder(radius=1.0, height=3.0, sections=48)


@pytest.fixture(scope="session")
def wedge_mesh():
    """A wedge: a right-triangle prism (legs 4 and 2, 3 deep), no two faces alike."""
    v = np.array([[0, 0, 0], [4, 0, 0], [0, 0, 2], [0, 3, 0], [4, 3, 0], [0, 3, 2]], float)
    f = np.array([[0, 2, 1], [3, 4, 5], [0, 1, 4], [0, 4, 3], [0, 3, 5], [0, 5, 2],
                  [1, 2, 5], [1, 5, 4]])
    mesh = trimesh.Trimesh(v, f[:, ::-1], process=False)  # wound outward
    assert mesh.is_watertight and mesh.volume > 0
    return mesh
