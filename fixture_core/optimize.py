"""Algorithm 2 of the paper: local optimisation of a form-closure fixture.

Two variants share one loop contract (quality strictly increases at every accepted step,
so both terminate):

* ``paper``: the six hyperplanes ``H'_l`` at distance ``Q`` through five-point subsets of
  the fixture without ``w_m``, the candidates beyond all six, and the one with the largest
  product of distances, exactly as section 3.2 states it; each proposal is then checked with
  the closed form, because the hyperplane rule is a heuristic and may propose a swap that
  does not raise the quality.
* ``exact``: the true quality of every single-contact swap at once, from the barycentric
  coordinates ``Z`` of the candidates in the current simplex (Sherman-Morrison, see
  ``shared/notes/geometry.md``). Only candidates beyond the closest facet can improve it, so
  the per-step cost is O(candidates beyond ``H_Q``). The scoring is the compiled kernel of
  :mod:`fixture_core.swapkernel`, imported on first use. Each step takes the best swap
  (steepest ascent) or, given an ``rng``, the first improving one in a random order, which
  :func:`iterated_local_search` uses for its climbs after a kick.

``optimize_hull`` extends the fixture to ``n > 7`` contacts with Qhull scoring.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import SolveCancelled
from .quality import hull_quality, simplex, unit_hyperplane
from .search import far_enough, pairwise_ok
from .tolerances import DEFAULT_TOLERANCES, Tolerances

__all__ = ["Optimized", "optimize_exact", "optimize_paper", "optimize_hull", "iterated_local_search", "METHODS"]

METHODS = ("exact", "paper")


@dataclass(frozen=True)
class Optimized:
    """Result of a local optimisation.

    Attributes
    ----------
    contacts : (n,) int64
        Rows of the wrench array.
    quality : float
    history : tuple of float
        Quality after every accepted step, starting with the initial one.
    evaluated : int
        Number of candidate swaps scored.
    """

    contacts: np.ndarray
    quality: float
    history: tuple = field(default_factory=tuple)
    evaluated: int = 0

    @property
    def iterations(self) -> int:
        return len(self.history) - 1


def _kernels():
    """The compiled swap kernels (:mod:`fixture_core.swapkernel`), imported on first use.

    Lazily, so that importing :mod:`fixture_core` (as the service's API process does) loads
    neither numba nor any compiled code; a search loads them from numba's cache.
    """
    from . import swapkernel

    return swapkernel


def _swap_scores(ZT, a, b, movable, eps, floor=-np.inf):
    """Exact quality of the simplex with vertex ``m`` replaced by each candidate, for all ``m``.

    Parameters
    ----------
    ZT : (7, P) float64
        Barycentric coordinates of the candidates in the current simplex, one column each.
    a : (7, 6), b : (7,)
        Rows of the current ``A^-1``.
    movable : (7,) bool
        Vertices that may be replaced.
    floor : float
        Swaps whose quality cannot exceed this are left at ``-inf``: a swap's quality is at
        most the new distance of any single facet, so the facets now closest to the origin
        rule out almost every candidate near an optimum, before the other facets are scored.

    Returns
    -------
    (7, P) float64
        Quality after swapping vertex ``m`` (row) for the candidate (column); ``-inf`` where
        the swap loses form closure, ``m`` may not be replaced, or it cannot beat ``floor``.
    """
    a = np.asarray(a, np.float64)
    return _kernels().swap_scores(np.ascontiguousarray(ZT, np.float64), np.asarray(b, np.float64),
                                  a @ a.T, np.asarray(movable, bool), float(eps), float(floor))


def _best_swap(W, Wp, pool, rows, s, mask, contacts, points, min_distance, eps, floor=-np.inf):
    """Best single swap among candidates ``pool[rows]`` beating ``floor``: (quality, row of W, vertex).

    Ties go to the first in the order of blocks of ``_BLOCK`` rows, then vertices, then
    candidates (``np.argmax`` over each block's (7, block) scores).
    """
    kernel = _kernels().best_swap
    b, G = np.ascontiguousarray(s.b), s.a @ s.a.T
    mask = np.ascontiguousarray(mask, bool)
    points = np.ascontiguousarray(points, np.float64)
    cp = np.ascontiguousarray(points[contacts])
    best = (floor, -1, -1)
    # Blocks keep the (7, block) coordinates in cache and the memory bounded.
    for start in range(0, len(rows), _BLOCK):
        block = rows[start:start + _BLOCK]
        # numpy's product, not the kernel's own sums: the same roundings as before, so the
        # same swap wins among those whose scores differ only by rounding.
        ZT = s.a @ Wp[block].T + s.b[:, None]  # (7, P)
        cand = np.ascontiguousarray(pool[block], np.int64)
        q, k, m = kernel(ZT, b, G, mask, float(eps), float(best[0]), cand, points, cp,
                         float(min_distance))
        if k >= 0 and q > best[0]:
            best = (float(q), int(cand[k]), int(m))
    return best


def _first_swap(Wp, pool, rows, s, mask, contacts, points, min_distance, eps, floor, rng):
    """First swap beating ``floor`` in a random order of the candidates ``rows`` (then of the
    vertices): ((quality, row of W, vertex), candidates scanned)."""
    c = np.ascontiguousarray  # the kernel's one signature: C-ordered float64 and int64
    a, pool, points = c(s.a, np.float64), c(pool, np.int64), c(points, np.float64)
    q, j, m, scanned = _kernels().first_swap(
        c(Wp, np.float64), c(rng.permutation(rows), np.int64), a, c(s.b, np.float64), a @ a.T,
        c(rng.permutation(np.flatnonzero(mask)), np.int64), float(eps), float(floor), pool,
        points, c(points[contacts]), float(min_distance))
    return (float(q), int(pool[j]) if j >= 0 else -1, int(m)), int(scanned)


def _candidates(Wp, e_q, floor, pool, contacts, taken):
    """Rows of ``Wp`` beyond ``floor`` in direction ``e_q`` that are no contact.

    Parameters
    ----------
    Wp : (P, 6) float64
        ``W[pool]``.
    e_q : (6,) float64
    floor : float
    pool : (P,) int64
    contacts : (7,) int64
    taken : (M,) bool
        All False: scratch space over the rows of ``W`` (False again on return).

    Returns
    -------
    (R,) int64, ascending
    """
    rows = np.flatnonzero(Wp @ e_q > floor)
    taken[contacts] = True  # a look-up table: np.isin cost as much as the product
    rows = rows[~taken[pool[rows]]]
    taken[contacts] = False
    return rows


#: Candidates per block of the kernel's (7, block) barycentric coordinates (kept in cache).
_BLOCK = 8192


def optimize_exact(
    W: np.ndarray,
    contacts: np.ndarray,
    movable: np.ndarray,
    pool: np.ndarray,
    points: np.ndarray,
    min_distance: float = 0.0,
    max_iterations: int = 10_000,
    tolerances: Tolerances = DEFAULT_TOLERANCES,
    progress=None,
    rng: np.random.Generator | None = None,
    Wpool: np.ndarray | None = None,
) -> Optimized:
    """Steepest ascent (or first improvement) over single-contact swaps, scored exactly.

    Parameters
    ----------
    W : (M, 6) float64
    contacts : (7,) int64
        Initial form-closure fixture (rows of ``W``).
    movable : (7,) bool
        False for fixed contacts.
    pool : (P,) int64
        Rows of ``W`` allowed as contacts.
    points : (M, 3) float64
    rng : numpy.random.Generator, optional
        First improvement instead of the best swap: each step takes the first swap that
        raises the quality, trying the candidates (and the vertices) in a new random order.
        It ends at a local optimum just the same (a step that finds nothing has tried every
        swap), and reached more quality per second of climbs and kicks on the shared meshes
        (BENCHMARKS.md, "First vs best improvement").
    Wpool : (P, 6) float64, optional
        ``W[pool]``, C-ordered (a search climbs many times on one sample): not gathered again.

    Returns
    -------
    Optimized
    """
    contacts = np.array(contacts, np.int64)
    movable = np.asarray(movable, bool)
    if rng is not None and COMPILED_CLIMB:
        from .climb import climb_first_improvement
        return climb_first_improvement(W, contacts, movable, pool, points, min_distance,
                                       max_iterations, tolerances, progress, rng, Wpool)
    s = simplex(W[contacts], tolerances)
    history = [s.quality]
    evaluated = 0
    eps = tolerances.barycentric
    pool = np.ascontiguousarray(pool, np.int64)
    Wp = np.ascontiguousarray(W[pool], np.float64)
    points = np.ascontiguousarray(points, np.float64)
    taken = np.zeros(len(W), bool)
    for it in range(1, max_iterations + 1):
        if progress is not None and progress("optimize", it, s.quality):
            raise SolveCancelled("stopped during the optimisation")
        q_idx = s.closest
        e_q = -s.a[q_idx] / np.linalg.norm(s.a[q_idx])
        # Only a candidate beyond the closest facet can raise the quality (every other vertex
        # lies on or below it, and the new hull must reach past it in direction e_q).
        floor = s.quality * (1 + tolerances.improve)
        rows = _candidates(Wp, e_q, floor, pool, contacts, taken)
        if not len(rows):
            break
        mask = movable.copy()
        mask[q_idx] = False  # the facet opposite q survives a swap of q: no gain possible
        if rng is None:
            best = _best_swap(W, Wp, pool, rows, s, mask, contacts, points, min_distance, eps,
                              floor)
            evaluated += len(rows) * int(mask.sum())
        else:
            best, scanned = _first_swap(Wp, pool, rows, s, mask, contacts, points, min_distance,
                                        eps, floor, rng)
            evaluated += scanned * int(mask.sum())
        q_new, k, m = best
        if not q_new > floor:
            break
        trial = contacts.copy()
        trial[m] = k
        t = simplex(W[trial], tolerances)
        if not (t.form_closure and t.quality > s.quality * (1 + tolerances.improve)):
            break  # rounding disagreed with the rank-one score: stop at the sure optimum
        contacts, s = trial, t
        history.append(s.quality)
    return Optimized(contacts, s.quality, tuple(history), evaluated)


#: First improvement by whole compiled climbs (:func:`fixture_core.climb.climb_first_improvement`);
#: False: the Python loop around :func:`_first_swap` (BENCHMARKS.md "Search policy, round 3").
COMPILED_CLIMB = True


def optimize_paper(
    W: np.ndarray,
    contacts: np.ndarray,
    movable: np.ndarray,
    pool: np.ndarray,
    points: np.ndarray,
    min_distance: float = 0.0,
    max_iterations: int = 10_000,
    tolerances: Tolerances = DEFAULT_TOLERANCES,
    progress=None,
    verify: int = 8,
) -> Optimized:
    """Algorithm 2 as section 3.2 states it.

    For each vertex ``w_m`` of the closest facet ``H_Q`` (shortest first), the six tangent
    hyperplanes ``H'_l`` through the 5-subsets of ``F - {w_m}`` at distance ``Q`` bound the
    set ``P`` of candidates beyond all of them; the candidate with the largest product of
    distances is proposed. Of the two tangent hyperplanes through a 5-subset, the one kept is
    the rotation of the current facet through that subset and ``w_m`` (for the subset that
    lies on ``H_Q`` this is ``H_Q`` itself). The ``verify`` best proposals are scored with the
    closed form and the first that raises the quality is taken.

    Parameters and returns as :func:`optimize_exact`.
    """
    contacts = np.array(contacts, np.int64)
    s = simplex(W[contacts], tolerances)
    history = [s.quality]
    evaluated = 0
    for it in range(1, max_iterations + 1):
        if progress is not None and progress("optimize", it, s.quality):
            raise SolveCancelled("stopped during the optimisation")
        Q = s.quality
        q_idx = s.closest
        normals = s.outward_normals()
        on_hq = [m for m in range(7) if m != q_idx and movable[m]]
        on_hq.sort(key=lambda m: np.linalg.norm(W[contacts[m]]))
        cand = pool[~np.isin(pool, contacts)]
        Wc = W[cand]
        accepted = False
        for m in on_hq:
            rest = [i for i in range(7) if i != m]
            G = []
            for omit in rest:
                subset = [i for i in rest if i != omit]
                # The current facet through subset + w_m is the one opposite `omit`.
                g = unit_hyperplane(W[contacts[subset]], np.full(5, Q), normals[omit])
                if g is None:
                    break
                G.append(g)
            if len(G) != 6:
                continue
            D = Wc @ np.array(G).T - Q  # (P, 6) distances beyond each H'_l
            inside = np.all(D > 0, axis=1)
            if min_distance > 0 and inside.any():
                keep = np.delete(contacts, m)
                inside[inside] = far_enough(points, keep, cand[inside], min_distance)
            evaluated += len(cand)
            if not inside.any():
                continue
            rows = np.flatnonzero(inside)
            score = np.prod(D[rows], axis=1)
            for r in rows[np.argsort(-score)[:verify]]:
                trial = contacts.copy()
                trial[m] = cand[r]
                t = simplex(W[trial], tolerances)
                if t.form_closure and t.quality > Q * (1 + tolerances.improve):
                    contacts, s, accepted = trial, t, True
                    break
            if accepted:
                break
        if not accepted:
            break
        history.append(s.quality)
    return Optimized(contacts, s.quality, tuple(history), evaluated)


def optimize_hull(
    W: np.ndarray,
    contacts: np.ndarray,
    movable: np.ndarray,
    pool: np.ndarray,
    points: np.ndarray,
    n: int,
    min_distance: float = 0.0,
    shortlist: int = 24,
    max_iterations: int = 200,
    tolerances: Tolerances = DEFAULT_TOLERANCES,
    progress=None,
) -> Optimized:
    """Grow a 7-contact fixture to ``n`` contacts, then improve it by swaps, with Qhull.

    Adding a wrench never shrinks the hull, so each added contact is the shortlisted
    candidate (farthest beyond the closest facet) that raises the quality most. Swaps then
    replace a movable vertex of the closest facet while that raises the quality.

    Parameters
    ----------
    contacts : (7,) int64
        An optimised 7-contact fixture (rows of ``W``); fixed contacts included.
    movable : (7,) bool
    n : int
        Total number of contacts, ``> 7``.

    Returns
    -------
    Optimized
    """
    from scipy.spatial import ConvexHull

    contacts = list(np.asarray(contacts, np.int64))
    movable = list(np.asarray(movable, bool))
    q, _ = hull_quality(W[contacts], tolerances)
    history = [q]
    evaluated = 0

    def closest_facet():
        hull = ConvexHull(W[contacts])
        k = int(np.argmin(-hull.equations[:, -1]))
        return hull.equations[k, :6], hull.simplices[k]

    def shortlisted(direction, exclude):
        cand = pool[~np.isin(pool, exclude)]
        if min_distance > 0:
            cand = cand[far_enough(points, np.asarray(exclude), cand, min_distance)]
        score = W[cand] @ direction
        return cand[np.argsort(-score)[:shortlist]]

    while len(contacts) < n:
        e, _ = closest_facet()
        best = (q, None)
        for c in shortlisted(e, contacts):
            qq, ok = hull_quality(W[contacts + [c]], tolerances)
            evaluated += 1
            if ok and qq > best[0]:
                best = (qq, c)
        if best[1] is None:  # nothing raises it: add the farthest candidate anyway
            best = (q, shortlisted(e, contacts)[0])
        contacts.append(int(best[1]))
        movable.append(True)
        q = best[0]
        history.append(q)
    for it in range(max_iterations):
        if progress is not None and progress("optimize", it, q):
            raise SolveCancelled("stopped during the optimisation")
        e, verts = closest_facet()
        improved = False
        for v in verts:
            if not movable[v]:
                continue
            for c in shortlisted(e, contacts):
                trial = contacts.copy()
                trial[v] = int(c)
                if min_distance > 0 and not far_enough(
                    points, np.delete(np.asarray(trial), v), np.array([c]), min_distance
                )[0]:
                    continue
                qq, ok = hull_quality(W[trial], tolerances)
                evaluated += 1
                if ok and qq > q * (1 + tolerances.improve):
                    contacts, q, improved = trial, qq, True
                    break
            if improved:
                break
        if not improved:
            break
        history.append(q)
    return Optimized(np.asarray(contacts, np.int64), q, tuple(history), evaluated)


def iterated_local_search(
    optimizer,
    W: np.ndarray,
    best: Optimized,
    movable: np.ndarray,
    pool: np.ndarray,
    points: np.ndarray,
    rng: np.random.Generator,
    rounds: int,
    min_distance: float = 0.0,
    kick: int = 2,
    tolerances: Tolerances = DEFAULT_TOLERANCES,
    progress=None,
    first_improvement: bool = True,
) -> tuple[Optimized, int]:
    """Kicks from a local optimum: replace ``kick`` random movable contacts, optimise again.

    A local optimum of single swaps is left by changing two contacts at once (no single swap
    can), then Algorithm 2 climbs again; the result is kept only if it is better, so quality
    still never decreases. On the shared meshes this finds better fixtures per second than
    independent starts (BENCHMARKS.md), because it restarts from a good fixture.

    With :func:`optimize_exact` and ``first_improvement``, the climbs after a kick take the
    first swap that raises the quality, in a random order (``rng``), instead of the best:
    from a kicked optimum that reached as much quality or more in the same CPU time on four
    shared meshes (after 2 s, +0 to +7 % in the median of 8 seeds; BENCHMARKS.md, "First vs
    best improvement"). Every climb still ends at a local optimum of all single swaps.

    Parameters
    ----------
    optimizer : callable
        :func:`optimize_exact` or :func:`optimize_paper`.
    best : Optimized
        The local optimum to start from (rows of ``W``).
    movable : (7,) bool
    pool : (P,) int64
    rng : numpy.random.Generator
    rounds : int
    first_improvement : bool
        First improvement in random order for the climbs (``optimize_exact`` only).

    Returns
    -------
    best : Optimized
    improved : int
        Rounds that raised the quality.
    """
    movable = np.asarray(movable, bool)
    free = np.flatnonzero(movable)
    improved = 0
    if not len(free):
        return best, 0
    k = min(kick, len(free))
    first = {"rng": rng} if first_improvement and optimizer is optimize_exact else {}
    for _ in range(rounds):
        for _attempt in range(50):
            trial = best.contacts.copy()
            trial[rng.choice(free, k, replace=False)] = rng.choice(pool, k)
            if (len(np.unique(trial)) == len(trial) and pairwise_ok(points, trial, min_distance)
                    and simplex(W[trial], tolerances).form_closure):
                break
        else:
            continue
        o = optimizer(W, trial, movable, pool, points, min_distance, tolerances=tolerances,
                      progress=progress, **first)
        if o.quality > best.quality * (1 + tolerances.improve):
            best = Optimized(o.contacts, o.quality, best.history + (o.quality,),
                             best.evaluated + o.evaluated)
            improved += 1
        else:
            best = Optimized(best.contacts, best.quality, best.history,
                             best.evaluated + o.evaluated)
    return best, improved
