"""STL bytes for tests: generated parts (always available) and the shared real meshes."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest
import trimesh

from fixture_core.shapes import paper_box

from .server import REPO

SHARED_MESHES = REPO.parent / "shared" / "meshes"


def to_trimesh(triangles: np.ndarray) -> trimesh.Trimesh:
    """Triangles in order, unmerged, so that face k of the file is ``triangles[k]``."""
    tri = np.asarray(triangles, dtype=np.float64)
    return trimesh.Trimesh(tri.reshape(-1, 3), np.arange(3 * len(tri)).reshape(-1, 3),
                           process=False)


def binary_stl(triangles: np.ndarray) -> bytes:
    return to_trimesh(triangles).export(file_type="stl")


def ascii_stl(triangles: np.ndarray) -> bytes:
    return to_trimesh(triangles).export(file_type="stl_ascii").encode()


@cache
def box_triangles(extents=(3.0, 2.0, 1.0), subdivisions: int = 0) -> np.ndarray:
    mesh = trimesh.creation.box(extents)
    for _ in range(subdivisions):
        mesh = mesh.subdivide()
    return np.asarray(mesh.triangles)


@cache
def paper_box_stl() -> bytes:
    """The paper's parallelepiped, 3 x 2 x 1 with exactly 3,422 triangles (binary STL)."""
    return binary_stl(paper_box(3422))


def shared_mesh_paths() -> list[Path]:
    return sorted(SHARED_MESHES.glob("*.stl")) if SHARED_MESHES.is_dir() else []


def shared_mesh_params():
    """``pytest.param`` per shared mesh, or one skipped case that says why there are none."""
    paths = shared_mesh_paths()
    if not paths:
        reason = f"real workpiece meshes not found at {SHARED_MESHES} (../shared/meshes)"
        return [pytest.param(None, marks=pytest.mark.skip(reason=reason),
                             id="shared-meshes-missing")]
    return [pytest.param(p, id=p.name, marks=pytest.mark.slow) for p in paths]
