"""The variable-depth move of the anytime search in compiled code (an ejection chain).

At a local optimum no single swap raises the quality; :func:`chain_swap` takes the best swap
anyway (often one that keeps the quality exactly: swapping the vertex opposite the closest
facet leaves that facet where it is), then the best swap from there, and keeps the chain if
it ends above the start. It is deterministic, unlike a random kick, so the search tries it
once per new optimum (:data:`fixture_core.anytime.CHAIN`). Its qualities steer the search
only: :func:`fixture_core.climb.chain_swap` confirms the result with
:func:`fixture_core.quality.simplex`, and the reported quality is recomputed.

Loaded as :mod:`fixture_core.searchkernel` is (on first use by the search; the service's
forkserver imports it ahead of work; numba caches the compiled code).
"""

from __future__ import annotations

import numpy as np

from .searchkernel import _inverse_rows, gram, ratio_test, scan_state
from .swapkernel import _JIT, _cached_njit, coordinates, spacing_slot, swap_quality

__all__ = ["CHAIN_SWAP_SIGNATURE", "chain_swap"]


#: The one signature of :func:`chain_swap` (see :data:`BEST_SWAP_SIGNATURE`).
CHAIN_SWAP_SIGNATURE = (
    "Tuple((int64[::1], float64, int64))(float64[:, ::1], int64[::1], float64[:, ::1], "
    "float64[:, ::1], int64[::1], boolean[::1], float64, float64, float64, int64)"
)


@_cached_njit(CHAIN_SWAP_SIGNATURE, **_JIT)
def chain_swap(Wp, pool, points, Wc, contacts, movable, eps, improve, min_distance,
               depth):  # pragma: no cover - compiled
    """A variable-depth move (an ejection chain) from a local optimum, deterministic.

    Up to ``depth`` times: the best single swap of the current fixture (highest quality with
    form closure, improving or not), where a position changed earlier in the chain is not
    changed again and a contact the chain took out does not come back. The chain stops at
    the first fixture better than the start by ``improve``.

    Parameters
    ----------
    As :func:`climb_first` (``depth`` in place of ``max_steps`` and ``seed``).

    Returns
    -------
    contacts : (7,) int64
        The first better fixture of the chain, or the start.
    quality : float
        Its quality (of this module's inverse; 0 when none).
    steps : int
        Chain steps made (0 when the start is not a regular form-closure fixture).
    """
    P = Wp.shape[0]
    cur, wc, cp, a, b, G, z, dist, ratio = scan_state(points, contacts, Wc)
    locked = np.zeros(7, np.bool_)
    out = np.empty(depth, np.int64)  # rows the chain took out
    md2 = min_distance * min_distance
    if not _inverse_rows(wc, a, b):
        return contacts.copy(), 0.0, 0
    q0 = np.inf
    for i in range(7):
        if not b[i] > eps:
            return contacts.copy(), 0.0, 0
        n = 0.0
        for c in range(6):
            n += a[i, c] * a[i, c]
        q0 = min(q0, b[i] / np.sqrt(n))
    goal = q0 * (1 + improve)
    for step in range(depth):
        gram(a, b, G, dist)
        order = np.argsort(dist)
        best_q, best_j, best_m = 0.0, -1, -1
        for j in range(P):
            r = pool[j]
            skip = False
            for i in range(7):
                if cur[i] == r:
                    skip = True
            for t in range(step):
                if out[t] == r:
                    skip = True
            if skip:
                continue
            coordinates(a, b, Wp, j, z)
            # The ratio test (climb_first): only the vertex of least b_i / z_i over z_i > 0
            # can leave with form closure kept.
            _rmin, m = ratio_test(z, b, ratio)
            if m < 0 or not movable[m] or locked[m] or not z[m] > eps:
                continue
            if min_distance > 0:
                allowed = spacing_slot(cp, points[r], md2)
                if allowed == -2 or (allowed != -1 and allowed != m):
                    continue
            qq = swap_quality(z, b, G, m, order, eps, best_q)
            if qq > best_q:
                best_q, best_j, best_m = qq, j, m
        if best_j < 0:
            break
        out[step] = cur[best_m]
        locked[best_m] = True
        for c in range(6):
            wc[best_m, c] = Wp[best_j, c]
        cur[best_m] = pool[best_j]
        for c in range(3):
            cp[best_m, c] = points[cur[best_m], c]
        if not _inverse_rows(wc, a, b):
            break
        q = np.inf
        good = True
        for i in range(7):
            if not b[i] > eps:
                good = False
            n = 0.0
            for c in range(6):
                n += a[i, c] * a[i, c]
            q = min(q, b[i] / np.sqrt(n))
        if not good:
            break
        if q > goal:
            return cur, q, step + 1
    return contacts.copy(), 0.0, depth
