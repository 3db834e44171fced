"""The independent check library itself: right on known cases, Qhull and closed form agree."""

import numpy as np
import pytest

from . import independent as ind

BASE = np.vstack([np.eye(6), -np.ones((1, 6)) / np.sqrt(6)])


def test_known_simplex_quality():
    # The facet opposite the last vertex is x1 + ... + x6 = 1, at 1/sqrt(6) from the origin;
    # the facet opposite e_1 passes through e_2..e_6 and -1/sqrt(6) (1, ..., 1).
    y = np.linalg.solve(BASE[1:], np.ones(6))
    expected = min(1 / np.sqrt(6), 1 / np.linalg.norm(y))
    assert ind.hull_quality(BASE) == pytest.approx(expected, abs=1e-12)
    assert ind.simplex_qualities(BASE[None])[0] == pytest.approx(expected, abs=1e-12)


def test_origin_outside_or_on_the_hull_is_zero():
    shifted = BASE + np.array([1.0, 0, 0, 0, 0, 0])  # the origin is now outside
    assert ind.hull_quality(shifted) == 0.0 == ind.simplex_qualities(shifted[None])[0]
    flat = BASE.copy()
    flat[:, 5] = 0.0  # all in a hyperplane: affinely dependent, not form closure
    assert ind.hull_quality(flat) == 0.0 == ind.simplex_qualities(flat[None])[0]


def test_closed_form_agrees_with_qhull_on_random_simplices():
    rng = np.random.default_rng(3)
    W = np.concatenate([rng.normal(size=(1000, 7, 6)),
                        BASE + rng.normal(size=(1000, 7, 6)) * 0.15])
    q = ind.simplex_qualities(W)
    h = np.array([ind.hull_quality(w) for w in W])
    assert (q > 0).sum() > 500 and (q == 0).sum() > 300
    np.testing.assert_allclose(q, h, atol=1e-9, rtol=0)


def test_uniform_points_are_inside_and_uniform():
    rng = np.random.default_rng(0)
    tri = np.array([[[0.0, 0, 0], [4, 0, 0], [0, 1, 0]]])
    p = ind.uniform_points(np.repeat(tri, 200_000, 0), rng)
    assert ind.point_in_triangle(p, np.repeat(tri, len(p), 0), 1e-12).all()
    np.testing.assert_allclose(p.mean(0), tri[0].mean(0), atol=0.01)
    # Uniform: the share of points within the half-size triangle at corner a is 1/4.
    near_a = (p[:, 0] / 4 + p[:, 1]) < 0.5
    assert near_a.mean() == pytest.approx(0.25, abs=0.005)


def test_inward_normals_follow_the_winding_sense():
    import trimesh

    box = trimesh.creation.box((3.0, 2.0, 1.0))
    tri = np.asarray(box.triangles)
    inward = ind.inward_unit_normals(tri)
    centre_side = np.einsum("ij,ij->i", -tri.mean(1), inward)
    assert (centre_side > 0).all()
    np.testing.assert_allclose(ind.inward_unit_normals(tri[:, ::-1]), inward, atol=1e-15)


def _brute_distance(a, b):
    """Distance between two triangles by minimising over both barycentric simplices (SLSQP)."""
    from scipy.optimize import minimize

    def f(x):
        la = np.array([x[0], x[1], 1 - x[0] - x[1]])
        lb = np.array([x[2], x[3], 1 - x[2] - x[3]])
        return float(np.sum((la @ a - lb @ b) ** 2))

    cons = [{"type": "ineq", "fun": lambda x: 1 - x[0] - x[1]},
            {"type": "ineq", "fun": lambda x: 1 - x[2] - x[3]}]
    best = np.inf
    for x0 in ([1 / 3] * 4, [0.8, 0.1, 0.1, 0.8], [0.1, 0.1, 0.8, 0.1]):
        r = minimize(f, x0, bounds=[(0, 1)] * 4, constraints=cons, method="SLSQP",
                     options={"ftol": 1e-16, "maxiter": 500})
        best = min(best, r.fun)
    return np.sqrt(max(best, 0.0))


def test_triangle_distances_against_a_brute_force_minimisation():
    rng = np.random.default_rng(5)
    A = rng.normal(size=(150, 3, 3))
    B = rng.normal(size=(150, 3, 3)) + rng.normal(size=(150, 1, 3)) * 1.5
    exact = ind.triangle_distances(A, B)
    brute = np.array([_brute_distance(a, b) for a, b in zip(A, B, strict=True)])
    assert (exact == 0).sum() > 5 and (exact > 0.1).sum() > 50  # both cases represented
    np.testing.assert_allclose(exact, brute, atol=1e-5)


def test_triangle_distances_known_cases():
    t = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    cases = [
        (t + [0, 0, 2], 2.0),                              # parallel, stacked
        (t + [3, 0, 0], 2.0),                              # coplanar, apart along x
        (np.array([[0.2, 0.2, -1], [0.2, 0.2, 1], [0.3, 0.2, 1]]), 0.0),  # pierces
        (np.array([[2, 2, 0], [3, 2, 0], [2, 3, 0]]), 3 / np.sqrt(2)),  # corner to edge
        (np.array([[0.5, -1, 1], [0.5, 1, 1], [0.6, 0, 3]]), 1.0),  # edge above edge
    ]
    for other, expected in cases:
        got = ind.triangle_distances(t[None], np.asarray(other, float)[None])[0]
        assert got == pytest.approx(expected, abs=1e-12), (other, got, expected)


def test_closest_on_triangles_against_dense_sampling():
    """The closest point of a triangle to a point off it, edges included (a point's closest
    point on an edge is its projection, not the edge's start)."""
    rng = np.random.default_rng(5)
    T = rng.normal(size=(200, 3, 3))
    P = 2 * rng.normal(size=(200, 3))
    d = np.linalg.norm(ind.closest_on_triangles(P, T) - P, axis=1)
    u = rng.random((200, 20_000, 2))
    flip = u.sum(-1) > 1
    u[flip] = 1 - u[flip]
    pts = T[:, None, 0] + u[..., :1] * (T[:, None, 1] - T[:, None, 0]) \
        + u[..., 1:] * (T[:, None, 2] - T[:, None, 0])
    sampled = np.linalg.norm(pts - P[:, None], axis=2).min(axis=1)
    assert (d <= sampled + 1e-12).all()
    assert np.median(sampled - d) < 1e-2
    t = np.array([[[3.125, 11.71875, 10], [2.5, 11.25, 10], [3.75, 11.25, 10]]])
    p = np.array([[4.0, 12.0, 10.0]])
    assert np.linalg.norm(ind.closest_on_triangles(p, t) - p) == pytest.approx(0.75)
