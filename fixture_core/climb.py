"""First-improvement climbs, kick draws and random-subset seeds in compiled code.

The Python side of :mod:`fixture_core.searchkernel` and :mod:`fixture_core.chainkernel`
(imported on first use, so that importing :mod:`fixture_core` loads no numba):
:func:`climb_first_improvement` is :func:`fixture_core.optimize.optimize_exact` with an
``rng`` (its rule, whole climbs compiled); :func:`kick_draw`, :func:`chain_swap` and
:func:`best_subset` serve the kicks, the variable-depth move and the seeds of
:mod:`fixture_core.anytime`; :func:`distinct_sample` is the sample its kicks climb on first.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import SolveCancelled
from .optimize import Optimized, optimize_exact
from .quality import simplex
from .tolerances import DEFAULT_TOLERANCES

__all__ = ["BAR_MARGIN", "CLIMB_CHUNK", "best_subset", "chain_swap", "climb_first_improvement", "distinct_sample", "first_climber",
           "kick_draw"]


def _kernels():
    """:mod:`fixture_core.searchkernel`, imported on first use (see the module docstring)."""
    from . import searchkernel

    return searchkernel


#: Steps of a compiled climb between two calls of ``progress`` (cancel, deadline).
CLIMB_CHUNK = 64
#: Relative margin below ``bar`` under which :func:`climb_first_improvement` skips the exact
#: confirmation of a climb.
BAR_MARGIN = 1e-7


def climb_first_improvement(W, contacts, movable, pool, points, min_distance, max_iterations,
                            tolerances, progress, rng, Wpool=None,
                            bar=None) -> Optimized | None:
    """:func:`optimize_exact` by first improvement, :data:`CLIMB_CHUNK` compiled steps at a
    time. Each step's choice is the same rule as the Python loop's; the random order comes
    from numba's generator seeded from ``rng``. The qualities the climb compares are from its
    own 7x7 inverse; the one returned is :func:`~fixture_core.quality.simplex`'s, and a climb
    that it does not confirm (form closure, strictly higher) returns its start. With ``bar``:
    None, unconfirmed, when the climb's own quality ends below ``bar`` by more than
    :data:`BAR_MARGIN` (relative; the kernel's inverse agrees with ``simplex`` far closer),
    for a caller that keeps only climbs above ``bar`` (a kick: its two ``simplex``
    confirmations are about a sixth of a failed kick)."""
    c = np.ascontiguousarray
    kernel = _kernels().climb_first
    pool = c(pool, np.int64)
    Wp = c(W[pool], np.float64) if Wpool is None else Wpool
    points = c(points, np.float64)
    history, evaluated, cur, done, q0 = [], 0, contacts, 0, None
    while done < max_iterations:
        if progress is not None and progress("optimize", done + 1,
                                             history[-1] if history else 0.0):
            raise SolveCancelled("stopped during the optimisation")
        chunk = min(CLIMB_CHUNK, max_iterations - done)
        cur, hist, steps, ev = kernel(Wp, pool, points, c(W[cur], np.float64), c(cur, np.int64),
                                      c(movable, bool), float(tolerances.barycentric),
                                      float(tolerances.improve), float(min_distance), chunk,
                                      int(rng.integers(2**62)))
        if q0 is None:
            q0 = float(hist[0])
            history.append(q0)
        evaluated += int(ev)
        history.extend(float(h) for h in hist[1:])
        done += int(steps)
        if steps < chunk:
            break
    if bar is not None and history[-1] < bar * (1 - BAR_MARGIN):
        return None
    s = simplex(W[cur], tolerances)
    if done == 0 or not (s.form_closure and s.quality > q0 * (1 + tolerances.improve)):
        # No step, or one the closed form does not confirm: the start, as simplex scores it.
        s = s if done == 0 else simplex(W[contacts], tolerances)
        return Optimized(contacts, s.quality, (s.quality,), evaluated)
    history[-1] = s.quality
    for i in range(len(history) - 2, -1, -1):  # the kernel's own rounding, kept increasing
        history[i] = min(history[i], np.nextafter(history[i + 1], -np.inf))
    return Optimized(np.asarray(cur, np.int64).copy(), s.quality, tuple(history), evaluated)


def kick_draw(W, contacts, free, pool, points, k, min_distance, tolerances, rng,
              tries=256, Wpool=None):
    """A random kick of ``contacts`` that keeps form closure, or None after ``tries`` draws.

    ``k`` distinct positions of ``free`` get random candidates of ``pool``; the seven must be
    distinct, ``min_distance`` apart, and hold the origin strictly inside (compiled,
    :func:`fixture_core.searchkernel.kick_draw`; seeded from ``rng``). ``Wpool`` as in
    :func:`optimize_exact`.

    Returns
    -------
    (7,) int64 or None
    """
    c = np.ascontiguousarray
    pool = c(pool, np.int64)
    trial, found = _kernels().kick_draw(
        c(W[pool], np.float64) if Wpool is None else Wpool, pool, c(points, np.float64),
        c(W[contacts], np.float64),
        c(contacts, np.int64), c(free, np.int64), int(k), float(tolerances.barycentric),
        float(min_distance), int(tries), int(rng.integers(2**62)))
    return trial if found else None


def best_subset(W, pool, points, fixed, subsets, min_distance, tolerances, rng,
                Wpool=None):
    """The best of ``subsets`` random fixtures (the ``fixed`` rows and random candidates of
    ``pool``, distinct and ``min_distance`` apart), scored in closed form in compiled code
    (:func:`fixture_core.searchkernel.best_subset`; seeded from ``rng``).

    Returns
    -------
    contacts : (7,) int64 or None
        None when no draw has form closure.
    count : int
        Form-closure draws.
    """
    c = np.ascontiguousarray
    pool = c(pool, np.int64)
    fixed = c(fixed, np.int64)
    rows, count = _kernels().best_subset(
        c(W[pool], np.float64) if Wpool is None else Wpool, pool, c(points, np.float64),
        c(W[fixed].reshape(len(fixed), 6), np.float64), fixed, int(subsets),
        float(tolerances.barycentric), float(min_distance), int(rng.integers(2**62)))
    return (rows if count else None), int(count)


def chain_swap(W, contacts, movable, pool, points, min_distance, depth, tolerances,
               Wpool=None):
    """A variable-depth move from the local optimum ``contacts`` on ``pool`` (compiled,
    :func:`fixture_core.chainkernel.chain_swap`: up to ``depth`` best swaps, improving or
    not, no position changed twice, no contact taken out brought back), or None when no
    fixture of the chain beats the start (by ``tolerances.improve``, the closed form's
    :func:`~fixture_core.quality.simplex` deciding).

    Returns
    -------
    (7,) int64 or None
    """
    c = np.ascontiguousarray
    pool = c(pool, np.int64)
    from . import chainkernel  # on first use, as _kernels()

    rows, q, _steps = chainkernel.chain_swap(
        c(W[pool], np.float64) if Wpool is None else Wpool, pool, c(points, np.float64),
        c(W[contacts], np.float64), c(contacts, np.int64), c(movable, bool),
        float(tolerances.barycentric), float(tolerances.improve), float(min_distance),
        int(depth))
    if not q > 0:
        return None
    s, s0 = simplex(W[rows], tolerances), simplex(W[contacts], tolerances)
    if not (s.form_closure and s.quality > s0.quality * (1 + tolerances.improve)):
        return None
    return np.asarray(rows, np.int64).copy()


def first_climber(budget, rng: np.random.Generator, gathered: dict, chunk: int = 64):
    """Algorithm 2 by first improvement (compiled, :func:`~fixture_core.optimize.optimize_exact`
    with ``rng``) in the optimisers' signature, stopped at ``budget``'s deadline (an
    :class:`fixture_core.budget.Budget` or None) between pieces of ``chunk`` swaps.
    ``gathered`` maps ``id(pool)`` to ``(pool, W[pool])`` for the pools climbed on again and
    again (kept alive there, so an id is its own)."""

    def run(W, contacts, movable, pool, points, min_distance=0.0, tolerances=DEFAULT_TOLERANCES,
            progress=None):
        kept = gathered.get(id(pool))
        Wpool = kept[1] if kept is not None and kept[0] is pool else np.ascontiguousarray(
            W[pool], np.float64)
        opt = None
        while True:
            step = optimize_exact(W, contacts if opt is None else opt.contacts, movable, pool,
                                  points, min_distance, max_iterations=chunk,
                                  tolerances=tolerances, progress=progress, rng=rng,
                                  Wpool=Wpool)
            opt = step if opt is None else Optimized(
                step.contacts, step.quality, opt.history + step.history[1:],
                opt.evaluated + step.evaluated)
            if step.iterations < chunk or (budget is not None and budget.expired()):
                return opt
    return run


def distinct_sample(W, pool, rng, size):
    """About ``size`` candidates of ``pool`` that are distinct in wrench space.

    One candidate (a random one) per occupied cell of a grid on the wrenches, each coordinate
    scaled to its range, the grid's cells per coordinate bisected (6 tries) to the count
    closest to ``size``. A uniform sample spends most of itself on the large faces, whose
    wrenches lie close together; this one keeps the small features' wrenches too.

    Parameters
    ----------
    W : (M, 6) float64
    pool : (P,) int64
        Rows of ``W`` to sample.
    rng : numpy.random.Generator
    size : int

    Returns
    -------
    (S,) int64
        Sorted rows of ``W``, ``S`` near ``size`` (at most ``P``).
    """
    Wp = W[pool]
    lo = Wp.min(axis=0)
    span = np.maximum(Wp.max(axis=0) - lo, 1e-300)
    order = rng.permutation(len(pool))
    U = (Wp[order] - lo) / span  # (P, 6) in [0, 1]
    best, lo_c, hi_c = None, 1.0, 64.0
    for _ in range(6):  # bisection on the cells per coordinate (occupied cells grow with it)
        cells = math.sqrt(lo_c * hi_c)
        g = np.minimum((U * cells).astype(np.int64), int(cells))
        key = g @ (int(cells) + 1) ** np.arange(6, dtype=np.int64)
        by = np.argsort(key)
        k = key[by]
        first = by[np.r_[True, k[1:] != k[:-1]]]  # one candidate per occupied cell
        if best is None or abs(len(first) - size) < abs(len(best) - size):
            best = first
        lo_c, hi_c = (cells, hi_c) if len(first) < size else (lo_c, cells)
    return np.sort(pool[order[best]])
