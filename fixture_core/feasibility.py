"""Can the part be held at all? An infeasibility certificate and the weakest twist.

The origin is *not* strictly inside the hull of the candidate wrenches ``W`` iff some
``e != 0`` has ``W e >= 0``: a twist that no contact can resist. Two checks find it: a rank
test (a body of revolution has ``W (0, axis) = 0``), then a linear program in 6 unknowns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from .tolerances import DEFAULT_TOLERANCES, Tolerances

__all__ = ["Certificate", "infeasibility_certificate", "weakest_twist"]

#: Smallest over largest singular value of the wrench matrix below which the candidate
#: wrenches count as rank-deficient (a free twist).
#:
#: Why 1e-11. The wrenches are data with rounding in them: each row ``w`` carries an error
#: ``|dw| <= c eps |w|``, with ``c`` at most a few hundred for normals from cross products of
#: rounded coordinates. The error matrix ``E`` then has ``||E||_2 <= ||E||_F <= c eps
#: ||W||_F <= c eps sqrt(6) s_max`` (``W`` has rank at most 6), and by Weyl's inequality
#: ``s_min`` moves by at most ``||E||_2``: below ``1e3 * 2.2e-16 * 2.5 = 6e-13`` of
#: ``s_max``, whatever the number of rows. Householder QR followed by an SVD of ``R`` is
#: backward stable, adding about ``sqrt(N) eps`` (7e-13 for N = 10^7). So an exact free twist
#: shows as at most ~1e-12 (a heptagonal prism with its caps forbidden: 1.2e-16), while parts
#: that can be held, nearly symmetric ones included (faceted spheres and cylinders), have
#: ratios of 1e-4 and more. The Gram matrix's eigenvalues could not separate these: their
#: square roots carry noise of ``sqrt(eps) ~ 1e-8``.
RANK_TOL = 1e-11


@dataclass(frozen=True)
class Certificate:
    """Proof that no form-closure fixture exists.

    Attributes
    ----------
    kind : str
        ``"free_twist"``: ``W e = 0`` (rank-deficient wrenches, e.g. a body of revolution);
        ``"separating_hyperplane"``: ``W e >= 0`` from the linear program.
    vector : (6,) float64
        Unit ``e``.
    margin : float
        ``min(W e)``: at least ``-tolerance`` for a valid certificate.
    """

    kind: str
    vector: np.ndarray
    margin: float


def weakest_twist(W: np.ndarray):
    """Smallest right singular vector of the wrench matrix.

    Parameters
    ----------
    W : (N, 6) float64

    Returns
    -------
    vector : (6,) float64
        Unit twist ``t`` minimising ``||W t||``: the motion the whole surface resists worst.
    strength : float
        ``||W t|| / sqrt(N)``: the RMS normal speed of the candidates under that twist.
    relative : float
        Smallest over largest singular value.
    """
    W = np.asarray(W, np.float64)
    # Singular values of W itself, not eigenvalues of W^T W (which square the condition
    # number, see RANK_TOL). A QR first keeps this O(N) in time and memory: W = Q R with R
    # 6x6 has the same singular values and right singular vectors as W.
    R = np.linalg.qr(W, mode="r") if len(W) > 6 else W
    _, sv, vt = np.linalg.svd(R, full_matrices=True)
    sv = np.r_[sv, np.zeros(6 - len(sv))]  # fewer than 6 rows: the rest are exact zeros
    t = vt[-1]
    strength = float(sv[-1] / np.sqrt(len(W))) if len(W) else 0.0
    relative = float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0
    return t, strength, relative


def infeasibility_certificate(
    W: np.ndarray, tolerances: Tolerances = DEFAULT_TOLERANCES, twist=None
) -> Certificate | None:
    """Prove, when it is so, that the origin is not strictly inside ``conv(W)``.

    Parameters
    ----------
    W : (N, 6) float64
        Every wrench a contact may produce (allowed candidates and fixed contacts).
    twist : tuple, optional
        ``weakest_twist(W)`` if the caller has it already (one QR of ``W`` less).

    Returns
    -------
    Certificate or None
        None when the origin is strictly inside (a fixture may exist).
    """
    W = np.asarray(W, np.float64)
    if len(W) < 7:
        t, _, _ = weakest_twist(W) if len(W) else (np.eye(6)[0], 0, 0)
        return Certificate("free_twist", t, float(np.min(W @ t)) if len(W) else 0.0)
    t, _, relative = weakest_twist(W) if twist is None else twist
    if relative < RANK_TOL:
        return Certificate("free_twist", t, float(np.min(W @ t)))
    # Constraint generation: the LP on a sample of the rows, then on the rows its answer
    # violates, until the answer holds for all of them. If the origin is strictly inside the
    # hull of a subset it is inside the hull of all, so an infeasible sub-LP ends it at once.
    rng = np.random.default_rng(0)
    rows = rng.choice(len(W), min(len(W), _LP_SAMPLE), replace=False)
    for _ in range(50):
        e = _separating(W[rows])
        if e is None:
            return None
        margin_all = W @ e
        violated = np.flatnonzero(margin_all < -tolerances.feasibility * 1e3)
        if not len(violated):
            return Certificate("separating_hyperplane", e, float(margin_all.min()))
        worst = violated[np.argsort(margin_all[violated])[:_LP_SAMPLE]]
        rows = np.union1d(rows, worst)
    e = _separating(W)
    if e is None:
        return None
    return Certificate("separating_hyperplane", e, float(np.min(W @ e)))


_LP_SAMPLE = 5000


def _separating(W: np.ndarray, tol: float = 1e-6) -> np.ndarray | None:
    """Unit ``e`` with ``W e >= -tol``, or None when the LP proves there is none."""
    # Normalising by the mean wrench keeps |e| >= 1/max|w|, so HiGHS's absolute feasibility
    # tolerance is also a relative one; the answer is checked again on the unit vector.
    mean = W.mean(axis=0)
    res = linprog(
        c=np.zeros(6),
        A_ub=-W,
        b_ub=np.zeros(len(W)),
        A_eq=mean[None, :],
        b_eq=[1.0],
        bounds=[(None, None)] * 6,
        method="highs",
    )
    if res.status != 0:
        return None
    e = res.x / np.linalg.norm(res.x)
    if float(np.min(W @ e)) < -tol:
        return None  # only approximately feasible: not a proof, let the search decide
    return e
