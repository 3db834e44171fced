"""Shared fixtures: generated parts (always available) and the shared real meshes (optional).

Also the session-wide rules of the suite:

- the machine-speed factor: measured once at start (:mod:`tests.service_support.timing`),
  shown in the header, passed to pytest-xdist workers and subprocesses through the
  environment; wait bounds are stretched by it;
- under ``CI=true`` a skip fails the run unless ``tests/skip_allowlist.txt`` lists it
  (:mod:`tests.ci_skips`, whose hooks are imported here).
"""

from __future__ import annotations

import os
import sys

# One BLAS thread per test process, set before numpy is first imported here (and inherited by
# pytest-xdist workers and every subprocess a test starts), as service/worker.py does for jobs.
# Two workers on two cores, each with a BLAS pool the size of the machine, oversubscribe the
# cores: OpenBLAS threads spin while they wait for each other, and small dense work (SLSQP in
# tests/test_upper.py) ran 5-50x slower beside the other worker (RELIABILITY.md, "Suite cost
# and load (rel-suite)"). An operator's own setting is kept.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
BLAS_SET_TOO_LATE = "numpy" in sys.modules  # a plugin imported numpy first: reported below

from collections import Counter  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import trimesh  # noqa: E402

import fixture_core as fc  # noqa: E402
from fixture_core.shapes import paper_box  # noqa: E402
from tests.ci_skips import (  # noqa: E402, F401  (hooks: pytest finds them by name here)
    ci_enabled,
    pytest_collectreport,
    pytest_runtest_makereport,
    pytest_sessionfinish,
    pytest_terminal_summary,
)
from tests.service_support import timing  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED_MESHES = REPO.parent / "shared" / "meshes"


def pytest_configure(config):
    # Measured once, in the controller: pytest-xdist workers start later and inherit it.
    if timing.ENV not in os.environ:
        os.environ[timing.ENV] = str(timing.measure_speed_factor())


def _set_nodeid(item, nodeid: str) -> None:
    try:  # pytest >= 9.1 keeps a structured id (path, names, params)
        from _pytest.nodeid import coerce_node_id
    except ImportError:  # pragma: no cover - older pytest: a plain string
        item._nodeid = nodeid
    else:
        item._id = coerce_node_id(nodeid)


def pytest_collection_modifyitems(config, items):
    # Tests written with the old "e2e" marker are system tests all the same, and so is any
    # test that uses a service process made by tests/service_support/fixtures.py, even in a
    # module that forgot its pytestmark (make test-fast must not start servers).
    for item in items:
        if item.get_closest_marker("server"):
            continue
        info = getattr(item, "_fixtureinfo", None)
        defs = [d for ds in (info.name2fixturedefs.values() if info else ()) for d in ds]
        if item.get_closest_marker("e2e") or any(
                "_fixture.<locals>" in getattr(d.func, "__qualname__", "")
                and getattr(d.func, "__module__", "") == "tests.service_support.fixtures"
                for d in defs):
            item.add_marker(pytest.mark.server)
    # schemathesis (4.x on pytest 9) gives the items of one test, one per API operation, the
    # same node id; pytest-xdist schedules by node id and would run only one of them. The
    # item's name still says which operation: make it part of the id.
    counts = Counter(item.nodeid for item in items)
    for item in items:
        if counts[item.nodeid] > 1 and not item.nodeid.endswith("::" + item.name):
            _set_nodeid(item, f"{item.parent.nodeid}::{item.name}")
    duplicates = [n for n, k in Counter(item.nodeid for item in items).items() if k > 1]
    if duplicates:
        raise pytest.UsageError(f"tests with the same node id (pytest-xdist would run one of "
                                f"each): {duplicates[:5]}")


def pytest_report_header(config):
    lines = [f"machine speed factor {timing.speed_factor()} (wait bounds are scaled by it; "
             f"{timing.ENV} to set it)",
             f"BLAS threads per process: OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}"
             + (" (numpy was imported before tests/conftest.py: this process keeps its default)"
                if BLAS_SET_TOO_LATE else "")]
    if ci_enabled():
        lines.append("CI=true: a skip fails the run unless tests/skip_allowlist.txt lists it")
    return lines


def shared_mesh_paths():
    """Paths of ../shared/meshes/*.stl, or an empty list when the folder is absent."""
    return sorted(SHARED_MESHES.glob("*.stl")) if SHARED_MESHES.is_dir() else []


needs_shared = pytest.mark.skipif(
    not SHARED_MESHES.is_dir(),
    reason=f"real workpiece meshes not found at {SHARED_MESHES} (../shared/meshes beside the repo)",
)


def shared_params():
    """Parametrize over the shared meshes, or one skipped case that says why.

    Real parts are large: these cases are ``slow`` (in ``make test``, not ``make test-fast``).
    """
    paths = shared_mesh_paths()
    if not paths:
        return [pytest.param(None, marks=needs_shared, id="shared-meshes-missing")]
    return [pytest.param(p, id=p.name, marks=pytest.mark.slow) for p in paths]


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
