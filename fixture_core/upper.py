"""Upper quality limit of section 2.3, equations (1)-(8).

Seven wrenches are free in the set the part allows: unit forces (5) and torques inside the
box spanned by the part's own candidate torques (6)-(8); maximise the smallest facet
distance (1) subject to the origin being a convex combination with positive weights (2)-(4).
Equation (3) as printed says the weights sum to 0, which contradicts (4); the intended
normalisation (sum 1) is what the closed-form barycentric coordinates already satisfy.

The problem is not convex. It is solved by SLSQP in the epigraph form
``max t  s.t.  b_i / ||a_i|| >= t`` from several seeded starts, one of them the best fixture
found on the part (so the bound is never below the achieved quality). The other starts are
the best form-closure configurations of a large random sample (scored all at once in closed
form): SLSQP started from a configuration whose simplex does not contain the origin rarely
finds its way into form closure (26 of 30 such starts ended at 0 on an asymmetric torque
box), and then the start is wasted.

What the value is. SLSQP finds local optima, so the value is a lower estimate of the true
maximum of (1); it is an upper limit of the part's fixtures only in the sense that every
fixture of the part is a feasible point of (1)-(8). :func:`quality_ceiling` gives a proven
upper bound of that maximum in closed form, which the result reports beside it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from .quality import simplex, simplex_quality
from .tolerances import DEFAULT_TOLERANCES, Tolerances

__all__ = ["UpperBound", "quality_ceiling", "upper_quality_bound"]

#: Random configurations scored in closed form to pick the starts from.
START_POOL = 4096


@dataclass(frozen=True)
class UpperBound:
    """Result of the upper-limit problem.

    Attributes
    ----------
    value : float
        Best objective found (a lower estimate of the true maximum, from local optima).
    wrenches : (7, 6) float64
        The maximiser found.
    method : str
        How it was obtained, for the result.
    starts : int
    """

    value: float
    wrenches: np.ndarray
    method: str
    starts: int


def _unpack(x):
    W = x[:42].reshape(7, 6)
    return W, x[42]


def _distances(W, tolerances):
    s = simplex(W, tolerances)
    if not np.isfinite(s.distance).all():
        return np.full(7, -1.0)
    return s.distance


def _constraint(x, tolerances, memo):
    """``(d_i - t, (7, 43) Jacobian)`` for SLSQP, one closed form for both.

    SLSQP asks for the value and the Jacobian at the same point; ``memo`` keeps the last
    point's answer so that the 7x7 simplex is solved once per point, not twice.

    With ``B = A^-1``, ``dB = -B dA B`` and wrench ``j`` in column ``j`` of ``A``:
    ``d b_i / d w_j = -a_i b_j`` and ``d a_i / d w_j = -a_i (x) a_j``, hence
    ``d d_i / d w_j = a_i (-b_j / |a_i| + b_i (a_i . a_j) / |a_i|^3)``.
    """
    key = x.tobytes()
    if memo.get("key") == key:
        return memo["value"]
    W, t = _unpack(x)
    s = simplex(W, tolerances)
    J = np.zeros((7, 43))
    J[:, 42] = -1.0
    if not np.isfinite(s.a).all():
        out = (np.full(7, -1.0) - t, J)
        memo.update(key=key, value=out)
        return out
    a, b = s.a, s.b
    na = np.linalg.norm(a, axis=1)
    G = a @ a.T
    c = -b[None, :] / na[:, None] + b[:, None] * G / na[:, None] ** 3  # (7 i, 7 j)
    J[:, :42] = (c[:, :, None] * a[:, None, :]).reshape(7, 42)
    out = (s.distance - t, J)
    memo.update(key=key, value=out)
    return out


def _norm_jacobian(x):
    J = np.zeros((7, 43))
    n = x[:42].reshape(7, 6)[:, :3]
    for j in range(7):
        J[j, 6 * j: 6 * j + 3] = 2 * n[j]
    return J


_OBJECTIVE_GRAD = np.r_[np.zeros(42), -1.0]


def upper_quality_bound(
    torque_low: np.ndarray,
    torque_high: np.ndarray,
    start: np.ndarray | None = None,
    starts: int = 6,
    seed: int = 0,
    tolerances: Tolerances = DEFAULT_TOLERANCES,
    max_iterations: int = 200,
) -> UpperBound:
    """Solve section 2.3's max-min problem by seeded multi-start SLSQP.

    Parameters
    ----------
    torque_low, torque_high : (3,) float64
        Bounds (6)-(8) of each torque component.
    start : (7, 6) float64, optional
        A feasible fixture to start from (the best one found on the part).
    starts : int
        Number of starts in total (random ones fill up to it).
    seed : int

    Returns
    -------
    UpperBound
    """
    rng = np.random.default_rng(seed)
    lo = np.r_[[-1.0] * 3, torque_low]
    hi = np.r_[[1.0] * 3, torque_high]
    bounds = [(lo[k % 6], hi[k % 6]) for k in range(42)] + [(0.0, None)]
    memo: dict = {}
    cons = [
        {"type": "eq", "fun": lambda x: np.sum(x[:42].reshape(7, 6)[:, :3] ** 2, axis=1) - 1.0,
         "jac": _norm_jacobian},
        {"type": "ineq", "fun": lambda x: _constraint(x, tolerances, memo)[0],
         "jac": lambda x: _constraint(x, tolerances, memo)[1]},
    ]
    initial = []
    if start is not None:
        initial.append(np.asarray(start, np.float64))
    if starts > len(initial):
        # Scoring the pool costs about 20 ms: not done when the given start is the only one
        # (the time budget's single start), which leaves the result as it was.
        pool = _random_configurations(rng, torque_low, torque_high, START_POOL)
        q, _ = simplex_quality(pool, tolerances)
        order = np.argsort(-q, kind="stable")
        for i in order[: max(starts - len(initial), 0)]:
            if q[i] > 0:
                initial.append(pool[i])
    while len(initial) < starts:
        initial.append(_random_configurations(rng, torque_low, torque_high, 1)[0])
    best_v, best_W = -np.inf, initial[0]
    for W0 in initial:
        d0 = _distances(W0, tolerances)
        x0 = np.r_[W0.ravel(), max(float(d0.min()), 0.0)]
        res = minimize(
            lambda x: -x[42],
            x0,
            jac=lambda x: _OBJECTIVE_GRAD,
            method="SLSQP",
            bounds=bounds,
            constraints=cons,
            options={"maxiter": max_iterations, "ftol": 1e-8},
        )
        for cand in (res.x, x0):
            W, _ = _unpack(cand)
            # Re-score on the exact constraints: SLSQP may end slightly infeasible.
            W = W.copy()
            W[:, :3] /= np.linalg.norm(W[:, :3], axis=1, keepdims=True)
            W[:, 3:] = np.clip(W[:, 3:], torque_low, torque_high)
            s = simplex(W, tolerances)
            if s.form_closure and s.quality > best_v:
                best_v, best_W = s.quality, W
    method = (
        f"SLSQP on the epigraph of eq. (1), constraints (2)-(8) with sum(lambda)=1, "
        f"{len(initial)} starts (seed {seed}"
        + (", one from the best fixture found" if start is not None else "")
        + f", the others the best of {START_POOL} random configurations); a local optimum, "
        "so a lower estimate of the true limit"
    )
    return UpperBound(float(max(best_v, 0.0)), best_W, method, len(initial))


def _random_configurations(rng, lo, hi, count):
    """(count, 7, 6): unit forces uniform on the sphere, torques uniform in the box."""
    n = rng.normal(size=(count, 7, 3))
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    return np.concatenate([n, rng.uniform(lo, hi, size=(count, 7, 3))], axis=2)


def quality_ceiling(torque_low: np.ndarray, torque_high: np.ndarray) -> float:
    """A proven upper bound of the maximum of section 2.3's problem, in closed form.

    Let the simplex of 7 wrenches in ``S = {(n, tau) : |n| = 1, lo <= tau <= hi}`` contain
    the ball ``B(0, r)``.

    - Inscribed and enclosing balls. Let facet ``i`` lie at distance ``r_i >= r`` from the
      origin and at height ``H_i`` below vertex ``w_i``. The origin's barycentric
      coordinates are ``r_i / H_i`` and sum to 1, and ``H_i <= r_i + |w_i| <= r_i + R``
      with ``R = max |w|`` over ``S``. Since ``x / (x + R)`` increases, ``1 >= 7 r / (r + R)``,
      so ``r <= R / 6``. Here ``R^2 = 1 + sum_k max(lo_k^2, hi_k^2)``.
    - Support along a torque axis. The ball lies in the hull, so along the unit direction
      of torque axis ``k`` some vertex reaches ``r``: ``r <= hi_k``, and likewise
      ``r <= -lo_k``. (A box with ``lo_k >= 0`` or ``hi_k <= 0`` gives 0: no form closure.)
    - Along a force direction no vertex reaches beyond 1: ``r <= 1``.

    Parameters
    ----------
    torque_low, torque_high : (3,) float64

    Returns
    -------
    float
        ``min(R / 6, min_k min(hi_k, -lo_k), 1)``, at least 0.
    """
    lo = np.asarray(torque_low, np.float64)
    hi = np.asarray(torque_high, np.float64)
    R = float(np.sqrt(1.0 + np.sum(np.maximum(lo**2, hi**2))))
    axis = float(np.min(np.minimum(hi, -lo)))
    return max(0.0, min(R / 6.0, axis, 1.0))
