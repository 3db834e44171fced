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

__all__ = ["BEST_SUBSET_SIGNATURE", "BEST_SWAP_SIGNATURE", "CLIMB_FIRST_SIGNATURE", "FIRST_SWAP_SIGNATURE",
           "KICK_DRAW_SIGNATURE", "best_subset", "best_swap", "climb_first", "first_swap", "kick_draw",
           "swap_scores"]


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
    md2 = min_distance * min_distance
    for idx in range(rows.shape[0]):
        j = rows[idx]
        for i in range(7):
            s = 0.0
            for c in range(6):
                s += a[i, c] * Wp[j, c]
            z[i] = s + b[i]
        allowed = -1
        if min_distance > 0:
            p = points[pool[j]]
            close = 0
            for c in range(7):
                d2 = (contact_points[c, 0] - p[0]) ** 2 + (contact_points[c, 1] - p[1]) ** 2
                if d2 + (contact_points[c, 2] - p[2]) ** 2 < md2:
                    close += 1
                    allowed = c
            if close > 1:
                continue
        for m in vertices:
            zm = z[m]
            if not zm > eps or (allowed != -1 and allowed != m):
                continue
            q = np.inf
            for i in range(7):
                if i == m:
                    bp = b[m] / zm
                    n2 = G[m, m] / (zm * zm)
                else:
                    t = z[i] / zm
                    bp = b[i] - t * b[m]
                    n2 = G[i, i] - t * (2 * G[i, m] - t * G[m, m])
                d = bp / np.sqrt(max(n2, 1e-300))
                if not (bp > eps and d > floor):
                    q = -np.inf
                    break
                q = min(q, d)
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
    cur = contacts.copy()
    wc = Wc.copy()
    cp = np.empty((7, 3))
    for i in range(7):
        for c in range(3):
            cp[i, c] = points[cur[i], c]
    a = np.empty((7, 6))
    b = np.empty(7)
    G = np.empty((7, 7))
    z = np.empty(7)
    buf = np.empty(P, np.int64)
    verts = np.empty(7, np.int64)
    dist = np.empty(7)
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
        for i in range(7):
            for k in range(7):
                s = 0.0
                for c in range(6):
                    s += a[i, c] * a[k, c]
                G[i, k] = s
        # Facets by distance, the closest (opposite qi) last: as in best_swap, the next
        # closest rule out most swaps at once (the order changes only the work).
        for i in range(7):
            dist[i] = b[i] / np.sqrt(G[i, i])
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
            for i in range(7):
                s = 0.0
                for c in range(6):
                    s += a[i, c] * Wp[j, c]
                z[i] = s + b[i]
            allowed = -1
            if min_distance > 0:
                r = pool[j]
                close = 0
                for c in range(7):
                    d2 = (cp[c, 0] - points[r, 0]) ** 2 + (cp[c, 1] - points[r, 1]) ** 2
                    if d2 + (cp[c, 2] - points[r, 2]) ** 2 < md2:
                        close += 1
                        allowed = c
                if close > 1:
                    continue
            for vi in range(nv):
                m = verts[vi]
                zm = z[m]
                if not zm > eps or (allowed != -1 and allowed != m):
                    continue
                qq = np.inf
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
                        qq = -np.inf
                        break
                    qq = min(qq, d)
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
                if trial[i] == trial[j]:
                    good = False
                elif md2 > 0:
                    d2 = 0.0
                    for c in range(3):
                        d2 += (points[trial[i], c] - points[trial[j], c]) ** 2
                    if d2 < md2:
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
                if trial[i] == trial[j]:
                    good = False
                elif md2 > 0:
                    d2 = 0.0
                    for c in range(3):
                        d2 += (points[trial[i], c] - points[trial[j], c]) ** 2
                    if d2 < md2:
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
