"""Section 2.3's upper quality limit against values computed another way (issue 10, item 6).

## What is checked, and how (notes in shared/notes style)

The problem: seven wrenches ``w_i = (n_i, tau_i)`` with ``|n_i| = 1`` and ``tau_i`` in the
torque box ``[lo, hi]``; maximise the radius ``r`` of the origin-centred ball inside their
simplex. ``upper_quality_bound`` returns a local optimum ``v`` and the configuration that
attains it, so three things can be tested without the library's code:

1. **Attained.** The returned wrenches satisfy the constraints, and Qhull on them gives ``v``.
   So ``v <= r*``, the true maximum.
2. **Not weak.** An independent multi-start optimisation written here (spherical angles for
   the unit forces, so (5) holds by construction; its own closed-form facet distances and
   gradient; its own form-closure starts found by rejection) finds ``v_ind <= r*``. The
   library must reach ``v >= v_ind - 1e-4``.
3. **Below a proven ceiling**, derived in closed form:

   - *Inscribed against enclosing ball.* Let facet ``i`` lie at distance ``r_i >= r`` from
     the origin, and let ``H_i`` be the height of vertex ``w_i`` above it. The origin's
     barycentric coordinates are ``lambda_i = r_i / H_i`` and sum to 1. As ``w_i`` is at
     most ``R = max |w|`` from the origin, ``H_i <= r_i + R``, and ``x / (x + R)``
     increases, so ``1 = sum r_i / H_i >= 7 r / (r + R)``: ``r <= R / 6``, with
     ``R^2 = 1 + sum_k max(lo_k^2, hi_k^2)``. (Equality needs a regular simplex with every
     vertex at a farthest corner of the box; seven corners of a cube cannot sum to zero, so
     for a cube the bound is not reached: 0.2815 against 1/3 for ``[-1, 1]^3``.)
   - *Support along a torque axis.* The ball is in the hull, so some vertex reaches ``r``
     along ``+e_k`` and some along ``-e_k`` (torque axes): ``r <= min(hi_k, -lo_k)``.

   Both hold for every configuration, so ``v <= r* <= min(R / 6, min_k min(hi_k, -lo_k))``.

4. **Exact values in closed form**: a torque box that excludes zero along an axis, or is
   flat along one (``lo_k = hi_k``), or is a point: every wrench then lies in a half-space
   through the origin or in a subspace of dimension at most 5 (3 for the point ``tau = 0``),
   so no simplex contains a ball and ``r* = 0`` exactly.

Measured while writing this (independent optimisation with 60 starts against the library's
6 starts, before the fix): ``[-1, 1]^3`` 0.28152 / 0.28152; ``[-0.3, 0.8] x [-1, 0.6] x
[-0.2, 0.2]`` 0.15100 / 0.14887 (the library was 1.4 % low: 26 of 30 of its random starts
began outside form closure and ended at 0); ``[-0.1, 0.1]^3`` 0.05274 / 0.05257. With starts
taken from the best form-closure configurations of a random sample the library matches all
three.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial import ConvexHull

import fixture_core as fc
from fixture_core.upper import upper_quality_bound

BOXES = {
    "cube-1": (-np.ones(3), np.ones(3)),
    "asymmetric": (np.array([-0.3, -1.0, -0.2]), np.array([0.8, 0.6, 0.2])),
    "small-0.1": (-0.1 * np.ones(3), 0.1 * np.ones(3)),
}


def _facets(W):
    """Barycentric rows of the simplex of ``W`` (7, 6): ``a`` (7, 6), ``b`` (7,), or None."""
    A = np.vstack([W.T, np.ones(7)])
    if np.linalg.cond(A) > 1e12:
        return None
    inv = np.linalg.inv(A)
    return inv[:, :6], inv[:, 6]


def _unit(x):
    th, ph = x[:7], x[7:14]
    st, ct, sp, cp = np.sin(th), np.cos(th), np.sin(ph), np.cos(ph)
    return np.c_[st * cp, st * sp, ct], np.c_[ct * cp, ct * sp, -st], np.c_[-st * sp, st * cp,
                                                                            np.zeros(7)]


def _constraint(x):
    """``d_i - t`` and its Jacobian; x = (theta (7), phi (7), tau (21), t)."""
    n, dth, dph = _unit(x)
    W = np.hstack([n, x[14:35].reshape(7, 3)])
    J = np.zeros((7, 36))
    J[:, 35] = -1.0
    f = _facets(W)
    if f is None:
        return np.full(7, -1.0) - x[35], J
    a, b = f
    na = np.linalg.norm(a, axis=1)
    # Moving vertex j by delta changes row i of A^-1 by -(a_i . delta) (row j): so
    # d(b_i / |a_i|) / d w_j = -a_i (b_j / |a_i| - b_i (a_i . a_j) / |a_i|^3).
    c = -(b[None, :] / na[:, None] - b[:, None] * (a @ a.T) / na[:, None] ** 3)
    g = c[:, :, None] * a[:, None, :]  # (i, j, 6)
    J[:, :7] = np.einsum("ijk,jk->ij", g[:, :, :3], dth)
    J[:, 7:14] = np.einsum("ijk,jk->ij", g[:, :, :3], dph)
    J[:, 14:35] = g[:, :, 3:].reshape(7, 21)
    return b / na - x[35], J


def _qhull_quality(W):
    hull = ConvexHull(W)
    off = hull.equations[:, -1]  # n . x + off <= 0 inside, |n| = 1
    return float(np.min(-off)) if np.all(off < 0) else 0.0


def independent_limit(lo, hi, starts=40, seed=7):
    """Best radius found by SLSQP from ``starts`` random form-closure configurations."""
    rng = np.random.default_rng(seed)
    found = []
    while len(found) < starts:  # rejection: origin strictly inside (all barycentrics > 0)
        n = rng.normal(size=(7, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        W = np.hstack([n, rng.uniform(lo, hi, size=(7, 3))])
        f = _facets(W)
        if f is not None and np.all(f[1] > 1e-9):
            found.append(W)
    bounds = [(None, None)] * 14 + [(lo[k % 3], hi[k % 3]) for k in range(21)] + [(0, None)]
    cons = [{"type": "ineq", "fun": lambda x: _constraint(x)[0],
             "jac": lambda x: _constraint(x)[1]}]
    grad = np.r_[np.zeros(35), -1.0]
    best = 0.0
    for W0 in found:
        th = np.arccos(np.clip(W0[:, 2], -1, 1))
        ph = np.arctan2(W0[:, 1], W0[:, 0])
        x0 = np.r_[th, ph, W0[:, 3:].ravel(), 0.0]
        res = minimize(lambda x: -x[35], x0, jac=lambda x: grad, method="SLSQP", bounds=bounds,
                       constraints=cons, options={"maxiter": 1000, "ftol": 1e-12})
        n, _, _ = _unit(res.x)
        W = np.hstack([n, np.clip(res.x[14:35].reshape(7, 3), lo, hi)])
        best = max(best, _qhull_quality(W))
    return best


def closed_form_ceiling(lo, hi):
    R = np.sqrt(1.0 + np.sum(np.maximum(lo**2, hi**2)))
    return max(0.0, min(R / 6.0, float(np.min(np.minimum(hi, -lo)))))


@pytest.mark.slow  # about a minute per box: make test, not make test-fast
@pytest.mark.parametrize("box", list(BOXES), ids=list(BOXES))
def test_library_limit_is_attained_not_weak_and_below_the_proven_ceiling(box):
    lo, hi = BOXES[box]
    u = upper_quality_bound(lo, hi)
    W = u.wrenches
    # 1. attained: a feasible configuration whose Qhull quality is the value.
    np.testing.assert_allclose(np.linalg.norm(W[:, :3], axis=1), 1.0, atol=1e-12)
    assert np.all(W[:, 3:] >= lo - 1e-12) and np.all(W[:, 3:] <= hi + 1e-12)
    assert _qhull_quality(W) == pytest.approx(u.value, abs=1e-9)
    # 2. not weak against an independent high-effort optimisation.
    v_ind = independent_limit(lo, hi)
    assert u.value >= v_ind - 1e-4, (u.value, v_ind)
    # 3. below the closed-form ceiling (and so is the independent value).
    ceiling = closed_form_ceiling(lo, hi)
    assert u.value <= ceiling + 1e-12 and v_ind <= ceiling + 1e-12
    assert fc_ceiling(lo, hi) == pytest.approx(ceiling, abs=1e-15)


def fc_ceiling(lo, hi):
    from fixture_core.upper import quality_ceiling

    return quality_ceiling(lo, hi)


@pytest.mark.parametrize(("lo", "hi"), [
    pytest.param(np.zeros(3), np.zeros(3), id="point-at-zero"),
    pytest.param(np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 0.0]), id="flat-in-z"),
    pytest.param(np.array([0.1, -1.0, -1.0]), np.array([1.0, 1.0, 1.0]), id="excludes-zero-in-x"),
    pytest.param(np.full(3, 0.3), np.full(3, 0.3), id="point-off-zero"),
])
def test_degenerate_torque_boxes_have_limit_exactly_zero(lo, hi):
    u = upper_quality_bound(lo, hi)
    assert u.value == 0.0
    assert closed_form_ceiling(lo, hi) == 0.0 and fc_ceiling(lo, hi) == 0.0


@pytest.mark.slow
def test_solver_reports_its_computed_limit(box_part):
    r = fc.solve(box_part, restarts=2, kicks=5, target_candidates=3000)
    d = r.to_dict()
    info = d["stats"]["upper_bound"]
    lo, hi = np.asarray(info["torque_box"]["min"]), np.asarray(info["torque_box"]["max"])
    # The reported limit is the optimiser's own value: never raised to the quality here.
    assert info["raised_to_quality"] is False
    assert d["upper_bound"] == info["value"] >= d["fixture"]["quality"]
    assert d["upper_bound"] <= closed_form_ceiling(lo, hi) + 1e-12
    assert info["ceiling"] == pytest.approx(closed_form_ceiling(lo, hi), abs=1e-15)
    # Not weak on the part's own torque box either.
    assert d["upper_bound"] >= independent_limit(lo, hi, starts=20) - 1e-4
