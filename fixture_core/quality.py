"""Form-closure test and Ferrari-Canny quality.

For 7 contacts the hull of the wrenches is a 6-simplex and everything has a closed form (see
``shared/notes/geometry.md``): with ``A = [[w_1 .. w_7], [1 .. 1]]``, row ``i`` of ``A^-1`` is
``(a_i, b_i)``, the barycentric coordinate ``lambda_i(x) = a_i . x + b_i``. The origin is
strictly inside iff every ``b_i > 0``, and its distance to the facet opposite ``w_i`` is
``b_i / ||a_i||``. More contacts go through Qhull.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from .tolerances import DEFAULT_TOLERANCES, Tolerances

__all__ = ["Simplex", "simplex", "simplex_quality", "hull_quality", "quality", "unit_hyperplane",
           "unit_hyperplane_roots"]


@dataclass(frozen=True)
class Simplex:
    """Closed-form description of a 7-contact fixture.

    Attributes
    ----------
    a : (7, 6) float64
        Gradients of the barycentric coordinates.
    b : (7,) float64
        Barycentric coordinates of the origin.
    distance : (7,) float64
        Signed distance from the origin to the facet opposite each vertex.
    quality : float
        ``min(distance)`` if form closure, else 0.
    form_closure : bool
    """

    a: np.ndarray
    b: np.ndarray
    distance: np.ndarray
    quality: float
    form_closure: bool

    @property
    def closest(self) -> int:
        """Index of the vertex opposite the closest facet (the paper's ``H_Q``)."""
        return int(np.argmin(self.distance))

    def outward_normals(self) -> np.ndarray:
        """(7, 6) unit outward normals ``e_l`` of the facets (facet ``l`` opposite vertex ``l``)."""
        return -self.a / np.linalg.norm(self.a, axis=1, keepdims=True)


def _matrix(W: np.ndarray) -> np.ndarray:
    W = np.asarray(W, np.float64)
    A = np.ones(W.shape[:-2] + (7, 7))
    A[..., :6, :] = np.swapaxes(W, -1, -2)
    return A


def simplex(W: np.ndarray, tolerances: Tolerances = DEFAULT_TOLERANCES) -> Simplex:
    """Closed form for one fixture of 7 contacts.

    Parameters
    ----------
    W : (7, 6) float64

    Returns
    -------
    Simplex
        For an affinely dependent set, ``form_closure`` is False and ``a``, ``b`` are NaN.
    """
    A = _matrix(W)
    s = np.linalg.svd(A, compute_uv=False)
    if not s[-1] > tolerances.singular * s[0]:
        nan = np.full(7, np.nan)
        return Simplex(np.full((7, 6), np.nan), nan, nan, 0.0, False)
    inv = np.linalg.inv(A)
    a, b = inv[:, :6], inv[:, 6]
    dist = b / np.linalg.norm(a, axis=1)
    fc = bool(np.all(b > tolerances.barycentric))
    return Simplex(a, b, dist, float(dist.min()) if fc else 0.0, fc)


def simplex_quality(W: np.ndarray, tolerances: Tolerances = DEFAULT_TOLERANCES):
    """Quality of many 7-contact fixtures at once.

    Parameters
    ----------
    W : (K, 7, 6) float64

    Returns
    -------
    quality : (K,) float64
        0 where not form closure.
    form_closure : (K,) bool
    """
    A = _matrix(W)
    s = np.linalg.svd(A, compute_uv=False)
    regular = s[:, -1] > tolerances.singular * s[:, 0]
    quality = np.zeros(len(A))
    fc = np.zeros(len(A), bool)
    if regular.any():
        inv = np.linalg.inv(A[regular])
        a, b = inv[:, :, :6], inv[:, :, 6]
        dist = b / np.linalg.norm(a, axis=2)
        ok = np.all(b > tolerances.barycentric, axis=1)
        q = np.where(ok, dist.min(axis=1), 0.0)
        quality[regular], fc[regular] = q, ok
    return quality, fc


def hull_quality(W: np.ndarray, tolerances: Tolerances = DEFAULT_TOLERANCES):
    """Quality of one fixture of any number of contacts, through Qhull.

    Parameters
    ----------
    W : (n, 6) float64, n >= 7

    Returns
    -------
    quality : float
        Distance from the origin to the closest facet, 0 if not form closure.
    form_closure : bool
    """
    W = np.asarray(W, np.float64)
    if len(W) < 7:
        return 0.0, False
    try:
        hull = ConvexHull(W)
    except (QhullError, ValueError):
        return 0.0, False  # flat or degenerate: the hull has no interior
    # Qhull's equations are unit outward normals n with n.x + offset <= 0 inside.
    distance = -hull.equations[:, -1]
    q = float(distance.min())
    if q > tolerances.barycentric:
        return q, True
    return 0.0, False


def quality(W: np.ndarray, tolerances: Tolerances = DEFAULT_TOLERANCES):
    """Quality and form closure of one fixture, by the fastest exact method.

    Parameters
    ----------
    W : (n, 6) float64

    Returns
    -------
    quality : float
    form_closure : bool
    """
    W = np.asarray(W, np.float64)
    if len(W) == 7:
        s = simplex(W, tolerances)
        return s.quality, s.form_closure
    return hull_quality(W, tolerances)


def unit_hyperplane_roots(A: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Both unit normals ``g`` with ``A g = rhs``, five equations in R^6.

    The solutions form a line ``g0 + s k`` (``g0`` the minimum-norm one, ``k`` the null
    direction of ``A``), which meets the unit sphere twice.

    Parameters
    ----------
    A : (5, 6) float64
    rhs : (5,) float64

    Returns
    -------
    tuple of two (6,) float64, or None
        None when ``A`` is rank-deficient or no unit solution exists.
    """
    _, sv, vt = np.linalg.svd(A)
    if sv[-1] <= 1e-12 * sv[0]:
        return None
    k = vt[-1]
    g0 = np.linalg.lstsq(A, rhs, rcond=None)[0]
    g0 -= (g0 @ k) * k  # the minimum-norm solution is orthogonal to the null space
    r2 = 1.0 - g0 @ g0
    if r2 < 0:
        return None
    return g0 + np.sqrt(r2) * k, g0 - np.sqrt(r2) * k


def unit_hyperplane(A: np.ndarray, rhs: np.ndarray, reference: np.ndarray) -> np.ndarray | None:
    """The root of :func:`unit_hyperplane_roots` nearer ``reference``.

    Used for section 3.2's ``H'_l`` through five wrenches at a given distance from the origin
    (:func:`fixture_core.optimize.optimize_paper`).

    Parameters
    ----------
    A : (5, 6) float64
    rhs : (5,) float64
    reference : (6,) float64

    Returns
    -------
    (6,) float64 or None
    """
    roots = unit_hyperplane_roots(A, rhs)
    if roots is None:
        return None
    g1, g2 = roots
    return g1 if g1 @ reference >= g2 @ reference else g2
