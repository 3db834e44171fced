"""Compiled pieces of the anytime search beside the swap scoring: a whole first-improvement
climb, the kick draw and the random-subset seed (:mod:`fixture_core.climb` calls them).

Each replaces a Python loop around :mod:`fixture_core.swapkernel`'s scoring whose overhead
(the 7x7 ``simplex`` by SVD and ``inv``, the candidate filter, the permutations) cost several
times the scoring itself (BENCHMARKS.md "Search policy, round 3"). The 7x7 inverse here is
Gauss-Jordan with partial pivoting: its qualities steer the search only; every quality the
search keeps is :func:`fixture_core.quality.simplex`'s, and the reported one is recomputed.
Random orders come from numba's own generator, seeded per call from the search's numpy
``Generator``, so a plain solve stays deterministic for a seed.

Loaded as :mod:`fixture_core.swapkernel` is (on first use by the search; the service's
forkserver imports it ahead of work; numba caches the compiled code).
"""

from __future__ import annotations

import numpy as np

from .swapkernel import _JIT, _cached_njit, coordinates, spacing_slot, swap_quality

__all__ = ["BEST_SUBSET_SIGNATURE", "CLIMB_FIRST_SIGNATURE", "KICK_DRAW_SIGNATURE", "best_subset",
           "climb_first", "kick_draw"]


#: Relative margin of :func:`climb_first`'s ratio test: a vertex whose ratio ``b_m / z_m`` is
#: within it of the least is scored too (rounding cannot move a ratio that far, so no swap
#: the full scoring would take is skipped).
RATIO_MARGIN = 1e-9


@_cached_njit(**_JIT)
def _inverse_rows(Wc, a, b):  # pragma: no cover - compiled
    """``A^-1 = [a | b]`` of ``A = [[Wc^T], [1 .. 1]]`` by Gauss-Jordan with partial pivoting.

    Returns False when a pivot falls below ``1e-13`` of the largest entry (singular for the
    search's purpose; :func:`fixture_core.quality.simplex` decides for the result).
    """
    M = np.empty((7, 14))
    for i in range(7):
        for j in range(7):
            M[i, j] = Wc[j, i] if i < 6 else 1.0
            M[i, 7 + j] = 1.0 if i == j else 0.0
    scale = 0.0
    for i in range(7):
        for j in range(7):
            scale = max(scale, abs(M[i, j]))
    for c in range(7):
        p = c
        for r in range(c + 1, 7):
            if abs(M[r, c]) > abs(M[p, c]):
                p = r
        if not abs(M[p, c]) > 1e-13 * scale:
            return False
        if p != c:
            for j in range(14):
                M[c, j], M[p, j] = M[p, j], M[c, j]
        inv = 1.0 / M[c, c]
        for j in range(14):
            M[c, j] *= inv
        for r in range(7):
            if r != c:
                f = M[r, c]
                if f != 0.0:
                    for j in range(14):
                        M[r, j] -= f * M[c, j]
    for i in range(7):
        for j in range(6):
            a[i, j] = M[i, 7 + j]
        b[i] = M[i, 13]
    return True


@_cached_njit(inline="always", **_JIT)
def contact_points(points, cur):  # pragma: no cover - compiled
    """(7, 3) copy of the points of the contacts ``cur`` (rows of ``points``)."""
    cp = np.empty((7, 3))
    for i in range(7):
        for c in range(3):
            cp[i, c] = points[cur[i], c]
    return cp


@_cached_njit(inline="always", **_JIT)
def gram(a, b, G, dist):  # pragma: no cover - compiled
    """``G = a a^T`` (7, 7) and each facet's distance ``dist_i = b_i / |a_i|``, in place."""
    for i in range(7):
        for k in range(7):
            s = 0.0
            for c in range(6):
                s += a[i, c] * a[k, c]
            G[i, k] = s
    for i in range(7):
        dist[i] = b[i] / np.sqrt(G[i, i])


@_cached_njit(inline="always", **_JIT)
def ratio_test(z, b, ratio):  # pragma: no cover - compiled
    """``ratio_i = b_i / z_i`` where ``z_i > 0`` (inf elsewhere), in place; returns the least
    and its vertex (-1 when no ``z_i > 0``): only that vertex can give way to the candidate
    of coordinates ``z`` with form closure kept (:func:`climb_first`)."""
    rmin, m = np.inf, -1
    for i in range(7):
        if z[i] > 0.0:
            ratio[i] = b[i] / z[i]
            if ratio[i] < rmin:
                rmin, m = ratio[i], i
        else:
            ratio[i] = np.inf
    return rmin, m


@_cached_njit(inline="always", **_JIT)
def scan_state(points, contacts, Wc):  # pragma: no cover - compiled
    """A scan's working copies and scratch, shared by the climb and the chain move.

    Returns the fixture ``contacts`` (7,) and its wrenches ``Wc`` (7, 6) copied, their points
    (7, 3), and empty ``a`` (7, 6), ``b`` (7,), ``G`` (7, 7), ``z``, ``dist`` and ``ratio`` (7,)
    for :func:`_inverse_rows`, :func:`gram` and the ratio test.
    """
    cur = contacts.copy()
    return (cur, Wc.copy(), contact_points(points, cur), np.empty((7, 6)), np.empty(7),
            np.empty((7, 7)), np.empty(7), np.empty(7), np.empty(7))


@_cached_njit(inline="always", **_JIT)
def _apart(points, r, t, md2):  # pragma: no cover - compiled
    """Rows ``r`` and ``t`` are distinct contacts at least ``sqrt(md2)`` apart (md2 <= 0:
    distinct only)."""
    if r == t:
        return False
    if md2 > 0:
        d2 = 0.0
        for c in range(3):
            d2 += (points[r, c] - points[t, c]) ** 2
        if d2 < md2:
            return False
    return True


#: The one signature of :func:`climb_first` (see :data:`BEST_SWAP_SIGNATURE`).
CLIMB_FIRST_SIGNATURE = (
    "Tuple((int64[::1], float64[::1], int64, int64))(float64[:, ::1], int64[::1], "
    "float64[:, ::1], float64[:, ::1], int64[::1], boolean[::1], float64, float64, float64, "
    "int64, int64)"
)


@_cached_njit(CLIMB_FIRST_SIGNATURE, **_JIT)
def climb_first(Wp, pool, points, Wc, contacts, movable, eps, improve, min_distance,
                max_steps, seed):  # pragma: no cover - compiled
    """Algorithm 2 by first improvement in random order, every step in compiled code.

    Each step is :func:`fixture_core.optimize.optimize_exact`'s with an ``rng``: the
    candidates beyond the closest facet (no contact), in a random order, then the movable
    vertices but the closest one, in a random order; the first swap whose exact rank-one
    score beats ``Q (1 + improve)`` is taken, and ``A^-1`` is solved again from the new
    wrenches (not updated: no drift). A step is kept only when the re-solved simplex agrees
    (form closure, quality above the floor); otherwise the climb stops at the sure optimum.

    Parameters
    ----------
    Wp : (P, 6) float64
        Wrenches of the candidates ``pool``.
    pool : (P,) int64
        Their rows of ``W`` (and of ``points``).
    points : (M, 3) float64
    Wc : (7, 6) float64
        Wrenches of the start, a form-closure fixture.
    contacts : (7,) int64
        Its rows of ``W``.
    movable : (7,) bool
    eps, improve, min_distance : float
        ``tolerances.barycentric``, ``tolerances.improve``; spacing as in :func:`first_swap`.
    max_steps : int
    seed : int
        Seeds numba's own generator: the same seed gives the same climb.

    Returns
    -------
    contacts : (7,) int64
    history : (steps + 1,) float64
        The quality (of this module's inverse) before the first and after every step.
    steps : int
    evaluated : int
        Candidate swaps scanned (candidates times vertices looked at).
    """
    np.random.seed(seed)  # noqa: NPY002 - numba's generator
    P = Wp.shape[0]
    cur, wc, cp, a, b, G, z, dist, ratio = scan_state(points, contacts, Wc)
    buf = np.empty(P, np.int64)
    verts = np.empty(7, np.int64)
    history = np.empty(max_steps + 1)
    md2 = min_distance * min_distance
    evaluated = 0
    steps = 0
    ok = _inverse_rows(wc, a, b)
    if not ok:
        history[0] = 0.0
        return cur, history[:1], 0, 0
    q, qi = np.inf, -1
    for i in range(7):
        n = 0.0
        for c in range(6):
            n += a[i, c] * a[i, c]
        d = b[i] / np.sqrt(n)
        if not b[i] > eps:
            ok = False
        if d < q:
            q, qi = d, i
    if not np.isfinite(q):
        history[0] = 0.0
        return cur, history[:1], 0, 0
    if not ok:  # regular but the origin outside: quality 0, climbed as the Python loop does
        q = 0.0
    history[0] = q
    while steps < max_steps:
        floor = q * (1 + improve)
        n = 0.0
        for c in range(6):
            n += a[qi, c] * a[qi, c]
        n = np.sqrt(n)
        e = np.empty(6)
        for c in range(6):
            e[c] = -a[qi, c] / n
        count = 0
        e0, e1, e2, e3, e4, e5 = e[0], e[1], e[2], e[3], e[4], e[5]
        for j in range(P):
            s = (Wp[j, 0] * e0 + Wp[j, 1] * e1 + Wp[j, 2] * e2 + Wp[j, 3] * e3
                 + Wp[j, 4] * e4 + Wp[j, 5] * e5)
            if s > floor:
                r = pool[j]
                taken = False
                for i in range(7):
                    if cur[i] == r:
                        taken = True
                if not taken:
                    buf[count] = j
                    count += 1
        if count == 0:
            break
        nv = 0
        for i in range(7):
            if movable[i] and i != qi:
                verts[nv] = i
                nv += 1
        for k in range(nv - 1, 0, -1):
            t = np.random.randint(0, k + 1)  # noqa: NPY002 - numba's generator
            verts[k], verts[t] = verts[t], verts[k]
        gram(a, b, G, dist)
        # Facets by distance, the closest (opposite qi) last: as in best_swap, the next
        # closest rule out most swaps at once (the order changes only the work).
        order = np.argsort(dist)
        order = np.concatenate((order[1:], order[:1]))
        found_j, found_m = -1, -1
        scanned = 0
        for idx in range(count):
            # A random order drawn as it is scanned (Fisher-Yates, one swap per candidate
            # looked at): a step that finds a swap early pays for no more.
            t = np.random.randint(idx, count)  # noqa: NPY002 - numba's generator
            buf[idx], buf[t] = buf[t], buf[idx]
            j = buf[idx]
            scanned += 1
            coordinates(a, b, Wp, j, z)
            allowed = -1
            if min_distance > 0:
                allowed = spacing_slot(cp, points[pool[j]], md2)
                if allowed == -2:
                    continue
            # The ratio test of the simplex method: swapping out m keeps every b'_i =
            # b_i - z_i b_m / z_m > eps > 0 only if b_m / z_m is the least b_i / z_i over
            # z_i > 0, so one vertex (up to ties) can take this candidate; the others
            # are skipped unscored. The margin keeps any vertex rounding could admit.
            rmin, _m = ratio_test(z, b, ratio)
            rcut = rmin + RATIO_MARGIN * abs(rmin)
            for vi in range(nv):
                m = verts[vi]
                zm = z[m]
                if not zm > eps or (allowed != -1 and allowed != m) or ratio[m] > rcut:
                    continue
                qq = swap_quality(z, b, G, m, order, eps, floor)
                if qq > floor:
                    found_j, found_m = j, m
                    break
            if found_j >= 0:
                break
        evaluated += scanned * nv
        if found_j < 0:
            break
        # The swap, with A^-1 solved again; kept only if the new simplex agrees.
        old_w = wc[found_m].copy()
        old_r = cur[found_m]
        for c in range(6):
            wc[found_m, c] = Wp[found_j, c]
        cur[found_m] = pool[found_j]
        a2 = np.empty((7, 6))
        b2 = np.empty(7)
        good = _inverse_rows(wc, a2, b2)
        q2, qi2 = np.inf, -1
        if good:
            for i in range(7):
                n = 0.0
                for c in range(6):
                    n += a2[i, c] * a2[i, c]
                d = b2[i] / np.sqrt(n)
                if not b2[i] > eps:
                    good = False
                if d < q2:
                    q2, qi2 = d, i
        if not (good and q2 > floor):
            wc[found_m] = old_w
            cur[found_m] = old_r
            break
        a[:, :] = a2
        b[:] = b2
        q, qi = q2, qi2
        for c in range(3):
            cp[found_m, c] = points[cur[found_m], c]
        steps += 1
        history[steps] = q
    return cur, history[:steps + 1], steps, evaluated


#: The one signature of :func:`kick_draw` (see :data:`BEST_SWAP_SIGNATURE`).
KICK_DRAW_SIGNATURE = (
    "Tuple((int64[::1], boolean))(float64[:, ::1], int64[::1], float64[:, ::1], float64[:, ::1], "
    "int64[::1], int64[::1], int64, float64, float64, int64, int64)"
)


@_cached_njit(KICK_DRAW_SIGNATURE, **_JIT)
def kick_draw(Wp, pool, points, Wc, contacts, free, k, eps, min_distance, tries,
              seed):  # pragma: no cover - compiled
    """A random kick that keeps form closure: ``k`` distinct positions of ``free`` replaced
    by random candidates of ``pool``, drawn again (up to ``tries`` times) until the seven
    contacts are distinct, ``min_distance`` apart and hold the origin strictly inside.

    Parameters
    ----------
    Wp : (P, 6) float64
    pool : (P,) int64
    points : (M, 3) float64
    Wc : (7, 6) float64
    contacts : (7,) int64
    free : (F,) int64
        Positions that may be replaced.
    k, tries, seed : int
    eps, min_distance : float

    Returns
    -------
    contacts : (7,) int64
        The kicked fixture (the start when none was found).
    found : bool
    """
    np.random.seed(seed)  # noqa: NPY002 - numba's generator
    P, F = Wp.shape[0], free.shape[0]
    trial = contacts.copy()
    wt = Wc.copy()
    pos = free.copy()
    a = np.empty((7, 6))
    b = np.empty(7)
    md2 = min_distance * min_distance
    for _ in range(tries):
        trial[:] = contacts
        wt[:, :] = Wc
        for i in range(k):  # k distinct positions: a partial Fisher-Yates
            t = np.random.randint(i, F)  # noqa: NPY002 - numba's generator
            pos[i], pos[t] = pos[t], pos[i]
            j = np.random.randint(0, P)  # noqa: NPY002 - numba's generator
            trial[pos[i]] = pool[j]
            for c in range(6):
                wt[pos[i], c] = Wp[j, c]
        good = True
        for i in range(7):
            for j in range(i + 1, 7):
                if not _apart(points, trial[i], trial[j], md2):
                    good = False
        if not good or not _inverse_rows(wt, a, b):
            continue
        for i in range(7):
            if not b[i] > eps:
                good = False
        if good:
            return trial, True
    return contacts.copy(), False


#: The one signature of :func:`best_subset` (see :data:`BEST_SWAP_SIGNATURE`).
BEST_SUBSET_SIGNATURE = (
    "Tuple((int64[::1], int64))(float64[:, ::1], int64[::1], float64[:, ::1], float64[:, ::1], "
    "int64[::1], int64, float64, float64, int64)"
)


@_cached_njit(BEST_SUBSET_SIGNATURE, **_JIT)
def best_subset(Wp, pool, points, Wfixed, fixed, subsets, eps, min_distance,
                seed):  # pragma: no cover - compiled
    """The best of ``subsets`` random fixtures: the ``k`` fixed contacts and ``7 - k`` random
    candidates of ``pool`` (distinct, ``min_distance`` apart), scored in closed form.

    Parameters
    ----------
    Wp : (P, 6) float64
    pool : (P,) int64
    points : (M, 3) float64
    Wfixed : (k, 6) float64
    fixed : (k,) int64
        Rows of the fixed contacts (first in the fixture, as Algorithm 1 orders them).
    subsets, seed : int
    eps, min_distance : float

    Returns
    -------
    contacts : (7,) int64
        The best form-closure draw (undefined when there is none).
    count : int
        Form-closure draws.
    """
    np.random.seed(seed)  # noqa: NPY002 - numba's generator
    P, k = Wp.shape[0], fixed.shape[0]
    trial = np.empty(7, np.int64)
    wt = np.empty((7, 6))
    best = np.full(7, -1, np.int64)
    a = np.empty((7, 6))
    b = np.empty(7)
    md2 = min_distance * min_distance
    best_q, count = -1.0, 0
    for i in range(k):
        trial[i] = fixed[i]
        for c in range(6):
            wt[i, c] = Wfixed[i, c]
    for _ in range(subsets):
        for i in range(k, 7):
            j = np.random.randint(0, P)  # noqa: NPY002 - numba's generator
            trial[i] = pool[j]
            for c in range(6):
                wt[i, c] = Wp[j, c]
        good = True
        for i in range(k, 7):
            for j in range(7):
                if j == i or (j > i and j >= k):
                    continue  # each pair once, free-free pairs with j < i
                if not _apart(points, trial[i], trial[j], md2):
                    good = False
        if not good or not _inverse_rows(wt, a, b):
            continue
        q = np.inf
        for i in range(7):
            if not b[i] > eps:
                good = False
                break
            n = 0.0
            for c in range(6):
                n += a[i, c] * a[i, c]
            q = min(q, b[i] / np.sqrt(n))
        if good:
            count += 1
            if q > best_q:
                best_q = q
                best[:] = trial
    return best, count

