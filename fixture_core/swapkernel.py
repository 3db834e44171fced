"""Compiled kernels of the exact swap scoring of :func:`fixture_core.optimize.optimize_exact`.

The formulas are those of ``shared/notes/geometry.md`` ("Scoring every single swap at
once"): with ``z`` the barycentric coordinates of a candidate in the current simplex and
``t_i = z_i / z_m``, swapping vertex ``m`` for it gives ``b'_i = b_i - t_i b_m`` and
``||a'_i||^2 = G_ii - 2 t_i G_im + t_i^2 G_mm`` (``b'_m = b_m / z_m``,
``||a'_m||^2 = G_mm / z_m^2``), and the new quality is ``min_i b'_i / ||a'_i||`` when every
``b'_i > eps``.

Compiled with numba (``cache=True``, no fastmath, so every operation rounds as numpy's
does) because the numpy form needs seven (7, P) temporaries per vertex and a Python loop
over vertices and screening facets: a loop per candidate stops at the first facet that
rules it out and allocates nothing (BENCHMARKS.md, "Swap scoring kernel (issue 13)").

Only :mod:`fixture_core.optimize` imports this module, inside the search, so importing
:mod:`fixture_core` (the service's API process) loads neither numba nor compiled code. The
service's forkserver imports it ahead of work, so each job's process starts with the kernel
loaded. Numba caches the compiled code beside this file (``__pycache__``) or, where that is
read-only (an installed package), in its per-user cache: a fresh install compiles once (a
few seconds), every later process loads it (tenths of a second).
"""

from __future__ import annotations

import numpy as np
from numba import njit as _njit

__all__ = ["BEST_SWAP_SIGNATURE", "FIRST_SWAP_SIGNATURE", "best_swap", "first_swap", "swap_scores"]


#: numba options: no fastmath (every operation rounds as numpy's does), numpy's error model
#: (x / 0 gives inf, not an exception, so that the first pass vectorises).
_JIT = dict(nogil=True, error_model="numpy")


def _cached_njit(*args, **options):
    """numba's ``njit`` with ``cache=True``, or without a cache where numba finds no
    writable place for one (it refuses ``cache=True`` then): compiled in each process."""
    def wrap(fn):
        try:
            return _njit(*args, cache=True, **options)(fn)
        except RuntimeError:  # "cannot cache function ...: no locator available"
            return _njit(*args, cache=False, **options)(fn)

    return wrap


@_cached_njit(inline="always", **_JIT)
def _facet(Z, k, i, m, zm, b, G):  # pragma: no cover - compiled
    """(b'_i, distance of facet i) after swapping vertex m for candidate column k."""
    if i == m:
        bp = b[m] / zm
        n2 = G[m, m] / (zm * zm)
    else:
        t = Z[i, k] / zm
        bp = b[i] - t * b[m]
        n2 = G[i, i] - t * (2 * G[i, m] - t * G[m, m])
    return bp, bp / np.sqrt(max(n2, 1e-300))


@_cached_njit(inline="always", **_JIT)
def coordinates(a, b, Wp, j, z):  # pragma: no cover - compiled
    """``z = a @ Wp[j] + b``: candidate ``j``'s barycentric coordinates, in place."""
    for i in range(7):
        s = 0.0
        for c in range(6):
            s += a[i, c] * Wp[j, c]
        z[i] = s + b[i]


@_cached_njit(inline="always", **_JIT)
def spacing_slot(cp, p, md2):  # pragma: no cover - compiled
    """Which contact a candidate at ``p`` (3,) may replace under the spacing rule, given the
    contacts' points ``cp`` (7, 3): -1 any, ``c`` only the one closer than ``sqrt(md2)``,
    -2 none (two or more are closer)."""
    allowed, close = -1, 0
    for c in range(7):
        d2 = (cp[c, 0] - p[0]) ** 2 + (cp[c, 1] - p[1]) ** 2
        if d2 + (cp[c, 2] - p[2]) ** 2 < md2:
            close += 1
            allowed = c
    return -2 if close > 1 else allowed


@_cached_njit(inline="always", **_JIT)
def swap_quality(z, b, G, m, order, eps, floor):  # pragma: no cover - compiled
    """Quality after swapping vertex ``m`` for the candidate whose coordinates are ``z``,
    or ``-inf`` as soon as a facet (in ``order``, (7,) int64) is not beyond ``eps`` and
    ``floor``; the result does not depend on the order, only the work does."""
    zm = z[m]
    q = np.inf
    for o in range(7):
        i = order[o]
        if i == m:
            bp = b[m] / zm
            n2 = G[m, m] / (zm * zm)
        else:
            t = z[i] / zm
            bp = b[i] - t * b[m]
            n2 = G[i, i] - t * (2 * G[i, m] - t * G[m, m])
        d = bp / np.sqrt(max(n2, 1e-300))
        if not (bp > eps and d > floor):
            return -np.inf
        q = min(q, d)
    return q


@_cached_njit(**_JIT)
def _first_facet(zi, zm, bi, bm, gii, gim, gmm, eps, out):  # pragma: no cover - compiled
    """New distance of one facet ``i != m`` for every candidate, ``-inf`` where ``z_m <= eps``
    or ``b'_i <= eps``: the same operations as :func:`_facet`, in a loop without branches
    that the compiler vectorises."""
    for k in range(zm.shape[0]):
        z = zm[k]
        t = zi[k] / z
        bp = bi - t * bm
        n2 = gii - t * (2 * gim - t * gmm)
        d = bp / np.sqrt(max(n2, 1e-300))
        out[k] = d if (z > eps) & (bp > eps) else -np.inf


#: The one signature of :func:`best_swap`, compiled (or loaded from the cache) on import, so
#: that a process that imports this module ahead of work (the service's forkserver) hands
#: its workers a ready kernel. The callers pass exactly these types.
BEST_SWAP_SIGNATURE = (
    "Tuple((float64, int64, int64))(float64[:, ::1], float64[::1], float64[:, ::1], "
    "boolean[::1], float64, float64, int64[::1], float64[:, ::1], float64[:, ::1], float64)"
)


@_cached_njit(BEST_SWAP_SIGNATURE, **_JIT)
def best_swap(ZT, b, G, movable, eps, floor, cand, points, contact_points,
              min_distance):  # pragma: no cover - compiled
    """Best single swap among the candidates of one block whose quality beats ``floor``.

    Taken vertex by vertex, then candidate by candidate, a swap replaces the best only when
    strictly better, so the first maximum in that order wins (as ``np.argmax`` over the
    (7, P) scores). The facet closest to the origin is scored for every candidate in one
    pass; a swap that survives it is dropped at the first other facet whose new distance
    cannot beat the best so far (the quality is the least facet distance). The order of the
    facets changes only the work, not the result: a score is the minimum over all seven.

    Parameters
    ----------
    ZT : (7, P) float64
        Barycentric coordinates of the candidates in the current simplex.
    b : (7,) float64
    G : (7, 7) float64
        ``a @ a.T`` of the current ``A^-1 = [a | b]``.
    movable : (7,) bool
    eps, floor : float
    cand : (P,) int64
        Row of ``points`` of each candidate.
    points : (M, 3) float64
    contact_points : (7, 3) float64
    min_distance : float
        Vertex ``m`` may be swapped for a candidate only if no *other* contact is closer
        than this to it (0: no check).

    Returns
    -------
    quality : float
        ``floor`` if no swap beats it.
    column : int
        Candidate (``-1`` if none).
    vertex : int
        (``-1`` if none).
    """
    # Facets in order of distance, the closest last: a candidate beyond the closest facet
    # H_Q (the only ones optimize_exact scores) moves the facet opposite q, which holds the
    # new vertex, away from the origin in almost every case, while the next closest facets
    # rule out about 70 % of the swaps each.
    order = np.argsort(b / np.sqrt(np.diag(G)))
    order = np.concatenate((order[1:], order[:1]))
    n = ZT.shape[1]
    allowed = np.full(n, -1)  # -1: every vertex, j: only j, -2: none
    if min_distance > 0:
        md2 = min_distance * min_distance
        for k in range(n):
            p = points[cand[k]]
            close, last = 0, -1
            for j in range(7):
                d2 = (contact_points[j, 0] - p[0]) ** 2 + (contact_points[j, 1] - p[1]) ** 2
                if d2 + (contact_points[j, 2] - p[2]) ** 2 < md2:
                    close += 1
                    last = j
            allowed[k] = -1 if close == 0 else (last if close == 1 else -2)
    first = np.empty(n)
    best_q, best_k, best_m = floor, -1, -1
    for m in range(7):
        if not movable[m]:
            continue
        f = order[0] if order[0] != m else order[1]  # the first facet, for all candidates
        _first_facet(ZT[f], ZT[m], b[f], b[m], G[f, f], G[f, m], G[m, m], eps, first)
        for k in range(n):
            if not first[k] > best_q:
                continue  # also z_m <= 0 (the origin leaves the simplex) or b'_f <= eps
            if allowed[k] != -1 and allowed[k] != m:
                continue
            zm = ZT[m, k]
            q = first[k]
            for o in range(7):
                i = order[o]
                if i == f:
                    continue
                bp, d = _facet(ZT, k, i, m, zm, b, G)
                if not (bp > eps and d > best_q):
                    q = -np.inf
                    break
                q = min(q, d)
            if q > best_q:
                best_q, best_k, best_m = q, k, m
    return best_q, best_k, best_m


#: The one signature of :func:`first_swap` (see :data:`BEST_SWAP_SIGNATURE`).
FIRST_SWAP_SIGNATURE = (
    "Tuple((float64, int64, int64, int64))(float64[:, ::1], int64[::1], float64[:, ::1], "
    "float64[::1], float64[:, ::1], int64[::1], float64, float64, int64[::1], "
    "float64[:, ::1], float64[:, ::1], float64)"
)


@_cached_njit(FIRST_SWAP_SIGNATURE, **_JIT)
def first_swap(Wp, rows, a, b, G, vertices, eps, floor, pool, points, contact_points,
               min_distance):  # pragma: no cover - compiled
    """First swap, in the order of ``rows`` and then of ``vertices``, that beats ``floor``.

    Parameters
    ----------
    Wp : (P, 6) float64
    rows : (R,) int64
        Rows of ``Wp`` in the order to try them.
    a : (7, 6), b : (7,), G : (7, 7) float64
        Current ``A^-1 = [a | b]`` and ``a @ a.T``.
    vertices : (V,) int64
        Vertices that may be replaced, in the order to try them.
    eps, floor : float
    pool : (P,) int64
        Row of ``points`` of each row of ``Wp``.
    points : (M, 3) float64
    contact_points : (7, 3) float64
    min_distance : float
        As in :func:`best_swap`.

    Returns
    -------
    quality : float
        ``floor`` if no swap beats it.
    row : int
        Row of ``Wp`` (``-1`` if none).
    vertex : int
        (``-1`` if none).
    scanned : int
        Candidates looked at.
    """
    z = np.empty(7)
    identity = np.arange(7)
    md2 = min_distance * min_distance
    for idx in range(rows.shape[0]):
        j = rows[idx]
        coordinates(a, b, Wp, j, z)
        allowed = -1
        if min_distance > 0:
            allowed = spacing_slot(contact_points, points[pool[j]], md2)
            if allowed == -2:
                continue
        for m in vertices:
            zm = z[m]
            if not zm > eps or (allowed != -1 and allowed != m):
                continue
            q = swap_quality(z, b, G, m, identity, eps, floor)
            if q > floor:
                return q, j, m, idx + 1
    return floor, -1, -1, rows.shape[0]


@_cached_njit(**_JIT)
def swap_scores(ZT, b, G, movable, eps, floor):  # pragma: no cover - compiled
    """Quality of every single swap (see :func:`fixture_core.optimize._swap_scores`).

    Parameters
    ----------
    ZT : (7, P) float64
    b : (7,) float64
    G : (7, 7) float64
        ``a @ a.T`` of the current ``A^-1 = [a | b]``.
    movable : (7,) bool
    eps, floor : float

    Returns
    -------
    (7, P) float64
        ``-inf`` where the swap loses form closure, ``m`` is fixed, or it cannot beat
        ``floor``.
    """
    order = np.argsort(b / np.sqrt(np.diag(G)))
    out = np.full(ZT.shape, -np.inf)
    for m in range(7):
        if not movable[m]:
            continue
        for k in range(ZT.shape[1]):
            zm = ZT[m, k]
            if not zm > eps:
                continue
            q = np.inf
            for o in range(7):
                bp, d = _facet(ZT, k, order[o], m, zm, b, G)
                if not (bp > eps and d > floor):
                    q = -np.inf
                    break
                q = min(q, d)
            out[m, k] = q
    return out
