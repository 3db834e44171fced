"""The parts the quality benchmarks use: the shared meshes and the tests' generated parts.

The generated box, bracket and wedge are built exactly as ``tests/conftest.py`` builds them
(``box_triangles``, ``bracket_mesh``, ``wedge_mesh``), so a best-known value here is the one
the tests' parts can reach.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SHARED = ROOT.parent / "shared" / "meshes"


def box():
    from fixture_core.shapes import paper_box

    return paper_box(3422)


def bracket():
    import manifold3d as m3d
    import trimesh

    base = m3d.Manifold.cube([4.0, 3.0, 0.6])
    wall = m3d.Manifold.cube([0.6, 3.0, 2.5])
    hole = m3d.Manifold.cylinder(1.0, 0.5, 0.5, 48).translate([2.5, 1.5, -0.2])
    mesh = ((base + wall) - hole).to_mesh()
    return trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts))


def wedge():
    import trimesh

    v = np.array([[0, 0, 0], [4, 0, 0], [0, 0, 2], [0, 3, 0], [4, 3, 0], [0, 3, 2]], float)
    f = np.array([[0, 2, 1], [3, 4, 5], [0, 1, 4], [0, 4, 3], [0, 3, 5], [0, 5, 2],
                  [1, 2, 5], [1, 5, 4]])
    return trimesh.Trimesh(v, f[:, ::-1], process=False)


GENERATED = {"box": box, "bracket": bracket, "wedge": wedge}


def shared_parts() -> dict:
    """``{name: path}`` of ../shared/meshes/*.stl; empty (with a message) when absent.

    The faceted sphere is included: frictionless contacts hold it only through its
    tessellation (quality about 0.02), which the solver finds like any other optimum.
    """
    if not SHARED.is_dir():
        print(f"shared meshes not found at {SHARED}: skipping them", file=sys.stderr)
        return {}
    return {p.stem: p for p in sorted(SHARED.glob("*.stl"))}


def all_parts() -> dict:
    """``{name: source}``: the shared meshes (paths) then the generated parts (callables)."""
    return {**shared_parts(), **GENERATED}


def load(source):
    """A solver source: a path as it is, a generated part built."""
    return source() if callable(source) else source


def warm() -> float:
    """Load what a service worker has loaded before its first job (numba, the compiled swap
    and search kernels from numba's cache, compiling them once per checkout) with one budgeted
    solve of a 12-triangle box, outside any clock. Returns its seconds.

    Without it the first timed solve of a process pays that import inside its budget (about
    0.5 s at load 6), which a worker never does (the forkserver preloads the kernels); a
    library user's first solve in a fresh process still does (``solve``'s docstring).
    """
    import time

    import trimesh

    import fixture_core as fc

    t = time.perf_counter()
    # A budget, so that every search kernel runs: the seeds, the climbs and the kicks.
    fc.solve(fc.load_part(trimesh.creation.box()), target_candidates=200, time_budget_s=0.2,
             upper_bound=False)
    return time.perf_counter() - t
