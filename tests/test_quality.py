"""Form-closure test and quality: closed form against Qhull, degenerate sets, invariances."""

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

import fixture_core as fc
from fixture_core.quality import simplex, simplex_quality
from fixture_core.shapes import grid_box
from fixture_core.wrench import default_torque_scale, wrenches

from . import independent as ind


def random_fixtures(rng, k, spread=0.6):
    n = rng.normal(size=(k, 7, 3))
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    t = rng.normal(size=(k, 7, 3)) * spread
    return np.concatenate([n, t], axis=2)


def test_closed_form_agrees_with_qhull_on_thousands():
    rng = np.random.default_rng(7)
    W = random_fixtures(rng, 4000)
    # Also fixtures around a known form-closure set, so both outcomes are well represented.
    base = np.vstack([np.eye(6), -np.ones((1, 6)) / np.sqrt(6)])
    W = np.concatenate([W, base + rng.normal(size=(3000, 7, 6)) * 0.15])
    q, ok = simplex_quality(W)
    hq = np.array([fc.hull_quality(w)[0] for w in W])
    hok = np.array([fc.hull_quality(w)[1] for w in W])
    # The truth: the tests' own Qhull call (tests/independent.py), not the library's wrapper.
    truth = np.array([ind.hull_quality(w) for w in W])
    assert ok.sum() > 1000 and (~ok).sum() > 1000, (ok.sum(), (~ok).sum())
    np.testing.assert_array_equal(ok, truth > 0)
    np.testing.assert_array_equal(hok, truth > 0)
    np.testing.assert_allclose(q, truth, atol=1e-9, rtol=0)
    np.testing.assert_allclose(hq, truth, atol=1e-9, rtol=0)


def test_affinely_dependent_is_not_form_closure():
    # Four contacts on one flat face plus three others: affinely dependent wrenches.
    W = np.zeros((7, 6))
    W[:4, 2] = 1.0
    W[:4, 3:] = np.array([[0.1, 0.2, 0], [0.3, 0.1, 0], [0.5, 0.5, 0], [0.7, 0.9, 0]])
    W[4:, :3] = [[-1, 0, 0], [0, -1, 0], [0, 0, -1]]
    assert fc.quality(W) == (0.0, False)
    assert fc.hull_quality(W) == (0.0, False)
    assert simplex_quality(W[None])[1][0] == False  # noqa: E712
    W_flat = np.zeros((9, 6))
    W_flat[:, 0] = np.arange(9)
    assert fc.hull_quality(W_flat) == (0.0, False)


def test_quality_is_distance_to_closest_facet():
    base = np.vstack([np.eye(6), -np.ones((1, 6)) / np.sqrt(6)])
    s = simplex(base)
    assert s.form_closure
    # The facet opposite the last vertex is the coordinate simplex x1+..+x6 = 1.
    assert np.isclose(s.distance[6], 1 / np.sqrt(6))
    assert np.isclose(s.quality, s.distance.min())
    normals, offsets = ind.hull_facets(base)  # Qhull's facets: the same seven distances
    np.testing.assert_allclose(np.sort(-offsets), np.sort(s.distance), atol=1e-12)


def _fixture_quality(tri, idx):
    part = fc.load_part(tri)
    cs = fc.build_contact_set(part, max_edge=np.inf)
    L = default_torque_scale(cs.points, part.center_of_mass)
    W = wrenches(cs.points, cs.normals, part.center_of_mass, L)
    return fc.quality(W[idx])[0]


@pytest.fixture(scope="module")
def grid_fixture():
    """A grid box, the candidates of a fixture solved on it, and that fixture's quality.

    A fixture, not module-level code: solving at import time would run at collection,
    for every run that collects this file (make test-fast, -k, --collect-only).
    """
    grid = grid_box((3, 2, 1), (4, 3, 2))
    result = fc.solve(grid, max_edge=np.inf, restarts=2, upper_bound=False)
    idx = np.array([c["candidate"] for c in result.to_dict()["fixture"]["contacts"]])
    return grid, idx, _fixture_quality(grid, idx)


@settings(max_examples=25, deadline=None)
@given(
    angles=st.tuples(*[st.floats(-np.pi, np.pi)] * 3),
    shift=st.tuples(*[st.floats(-100, 100)] * 3),
    scale=st.floats(1e-3, 1e3),
)
def test_quality_invariant_under_rigid_motion_and_scaling(grid_fixture, angles, shift, scale):
    grid, idx, q0 = grid_fixture
    T = trimesh.transformations.euler_matrix(*angles)
    moved = (grid @ T[:3, :3].T + np.asarray(shift)) * scale
    assert q0 > 0.05
    assert _fixture_quality(moved, idx) == pytest.approx(q0, rel=1e-6)
