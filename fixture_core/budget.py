"""A solve's time budget: the search's deadline, and Algorithm 2 cut at it.

:class:`Budget` reserves the estimated cost of what follows the search (ICRs, growth to more
contacts) and solves section 2.3's upper limit early, from the first start's optimum, so that
its real cost is known and the search gets exactly what is left. :func:`timed` runs an
optimiser in pieces of :data:`CHUNK` swaps with the deadline looked at between them.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .optimize import Optimized
from .problem import Problem
from .quality import simplex
from .tolerances import DEFAULT_TOLERANCES

__all__ = ["Budget", "chain", "timed"]

#: Swaps of Algorithm 2 between two looks at the deadline.
CHUNK = 4
#: The estimate of what follows the search, measured on the 2-core reference machine: one
#: SLSQP start of the upper limit (0.03-0.06 s quiet, up to 0.17 s at load 8: the
#: pessimistic side, since it only sets how many starts the limit gets); the regions per
#: candidate and their fixed cost; one grown run per extra contact.
UPPER_SECONDS_PER_START = 0.12
REGIONS_SECONDS = 0.02
REGIONS_SECONDS_PER_CANDIDATE = 2e-6
GROW_SECONDS_PER_CONTACT = 0.05
#: Upper-limit starts without a budget (upper_quality_bound's default).
UPPER_STARTS = 6
#: Share of the budget the upper limit may take at most (its starts are cut to fit).
UPPER_SHARE = 0.1


class Budget:
    """A solve's time budget: when the search must stop so that the rest fits.

    Parameters
    ----------
    seconds : float
        The whole solve's budget, from the start of :func:`fixture_core.solve`.
    t0 : float
        ``time.perf_counter()`` at that start.
    cache : MutableMapping, optional
        The solve's per-part cache (:mod:`fixture_core.partcache`), for the upper limit.
    """

    def __init__(self, seconds: float, t0: float, cache=None):
        self.seconds, self.t0, self.cache = float(seconds), t0, cache
        self.search_end = t0 + self.seconds
        self.reserve = 0.0
        self.reached = False
        self.upper_starts = UPPER_STARTS
        self.upper = None  # outcome.upper_of's dict, solved early (see search)
        self._after = 0.0

    def plan(self, problem: Problem) -> None:
        """Set the search's deadline: the budget minus the estimated cost of what follows."""
        s = problem.settings
        # contacts="auto" stops at the first count reaching min_quality, mostly 7 or 8:
        # reserved as 8 (a budget is overrun when it goes on to more).
        n = 8 if s.auto else s.contacts
        self.upper_starts = max(1, min(UPPER_STARTS, math.floor(
            UPPER_SHARE * self.seconds / UPPER_SECONDS_PER_START)))
        upper = (UPPER_SECONDS_PER_START * self.upper_starts
                 if s.upper_bound and (n == 7 or s.auto) else 0.0)
        regions = REGIONS_SECONDS + REGIONS_SECONDS_PER_CANDIDATE * problem.N
        grown = max(s.restarts, s.alternatives + 1)
        grow = GROW_SECONDS_PER_CONTACT * grown * sum(range(1, n - 6)) if n > 7 else 0.0
        self._after = regions + grow
        self.reserve = upper + self._after
        self.search_end = self.t0 + self.seconds - self.reserve

    def solve_upper(self, problem: Problem, rows: np.ndarray) -> None:
        """Section 2.3's limit now, from ``rows`` (the first start's optimum).

        Its cost is then measured, not estimated: the search gets exactly what is left. The
        limit depends only on the contact set's torque box; the start from a fixture only
        keeps the optimiser's value at or above that fixture's quality.
        """
        from . import outcome

        problem.clock.lap("search")
        self.upper = outcome.upper_of(problem, rows, float(simplex(problem.W[rows]).quality),
                                      self.cache, self.upper_starts)
        problem.clock.lap("upper_bound")
        self.reserve = self._after
        self.search_end = self.t0 + self.seconds - self.reserve

    def expired(self) -> bool:
        """True once the search's deadline has passed (and remembers it)."""
        if time.perf_counter() >= self.search_end:
            self.reached = True
        return self.reached

    def starts_for_upper(self) -> int:
        """SLSQP starts of the upper limit that fit in what is left (at least 1)."""
        left = self.t0 + self.seconds - time.perf_counter()
        return max(1, min(self.upper_starts, math.floor(left / UPPER_SECONDS_PER_START)))


def timed(optimizer, budget: Budget | None):
    """``optimizer`` (Algorithm 2) stopped at the budget's deadline, or itself without one.

    The optimisers' whole state is the fixture, so running them :data:`CHUNK` swaps at a
    time and chaining the pieces gives the same path as one call; the deadline is looked at
    between pieces.
    """
    if budget is None:
        return optimizer

    def run(W, contacts, movable, pool, points, min_distance=0.0, tolerances=DEFAULT_TOLERANCES,
            progress=None):
        opt = None
        while True:
            done = 0 if opt is None else opt.iterations
            # Iterations count on across the pieces, as one call would report them.
            step = optimizer(W, contacts if opt is None else opt.contacts, movable, pool, points,
                             min_distance, max_iterations=CHUNK, tolerances=tolerances,
                             progress=None if progress is None else
                             (lambda ph, it, q, d=done: progress(ph, it + d, q)))
            opt = step if opt is None else chain(opt, step)
            if step.iterations < CHUNK or budget.expired():
                return opt
    return run


def chain(first: Optimized, then: Optimized) -> Optimized:
    """``then`` continuing ``first``: one climb's result from two pieces of it."""
    return Optimized(then.contacts, then.quality, first.history + then.history[1:],
                     first.evaluated + then.evaluated)
