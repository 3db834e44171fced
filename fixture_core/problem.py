"""The problem object that :mod:`fixture_core.stages` pass along, and its settings.

A :class:`Problem` holds everything that depends on the contact set: the wrenches, which
candidates are allowed, the fixed contacts' rows. The local refinement of the regions stage is
the one step that makes a new one (:meth:`Problem.on`), and the rows chosen so far are mapped
onto it (:meth:`Chosen.remap`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from .constraints import allowed_candidates, resolve_fixed
from .contacts import ContactSet
from .errors import SolveCancelled
from .optimize import Optimized
from .part import Part
from .search import InitialFixture
from .tolerances import DEFAULT_TOLERANCES, Tolerances
from .wrench import wrenches

__all__ = ["Chosen", "Clock", "Problem", "Reporter", "Run", "Settings"]


@dataclass(frozen=True)
class Settings:
    """The validated parameters of one solve (see :func:`fixture_core.solve`).

    ``contacts`` is the count being solved for; ``auto`` is true for ``contacts="auto"``.
    """

    contacts: int = 7
    alpha: float = 0.75
    restarts: int = 4
    kicks: int = 400
    alternatives: int = 0
    seed: int = 0
    method: str = "exact"
    min_distance: float = 0.0
    torque_scale: float | None = None
    target_candidates: int = 20_000
    max_edge: float | None = None
    min_quality: float = 0.05
    zones: str = "paper"
    body: int | None = None
    bodies: str = "one"
    upper_bound: bool = True
    time_budget_s: float | None = None
    auto: bool = False
    tolerances: Tolerances = DEFAULT_TOLERANCES

    @classmethod
    def from_params(cls, params: dict, **extra) -> Settings:
        names = cls.__dataclass_fields__
        return cls(**{k: v for k, v in {**params, **extra}.items() if k in names})


class Clock:
    """Seconds per phase, summed over the stages that report to it.

    ``budget`` is the solve's time budget (:class:`fixture_core.budget.Budget`), or None;
    side solves (the diagnosis) get a clock of their own, without one.
    """

    def __init__(self, budget=None):
        self.seconds: dict = {}
        self._t0 = self._last = time.perf_counter()
        self.budget = budget

    def elapsed(self) -> float:
        """Seconds since the clock started."""
        return time.perf_counter() - self._t0

    def lap(self, phase: str) -> None:
        now = time.perf_counter()
        self.seconds[phase] = self.seconds.get(phase, 0.0) + now - self._last
        self._last = now

    def total(self) -> dict:
        self.seconds["total"] = time.perf_counter() - self._t0
        return self.seconds


class Reporter:
    """``progress(phase, iteration, best_quality)`` with the best quality seen so far."""

    def __init__(self, progress=None):
        self.progress, self.best = progress, None

    def __call__(self, phase: str, iteration: int, q: float | None = None) -> bool:
        if q is not None and (self.best is None or q > self.best):
            self.best = q
        if self.progress is not None and self.progress(phase, iteration, self.best):
            raise SolveCancelled(f"stopped by request during {phase}")
        return False

    def quiet(self, phase: str):
        """A reporter for side solves: reports ``phase``, may cancel, never moves the best."""
        return lambda _ph, it, _q=None: self(phase, it)


@dataclass(frozen=True)
class Problem:
    """A part, its contact set, the user's constraints and every wrench the search uses.

    Attributes
    ----------
    part : Part
    cs : ContactSet
    center : (3,) float64
    L : float
        Torque scale.
    fixed, forbidden
        The user's constraints, as given to :func:`fixture_core.solve`.
    settings : Settings
    choice : BodyChoice or None
        The body solved, when the file has several (:func:`fixture_core.bodies.select_body`);
        candidates on the other bodies are never allowed.
    Wc : (N, 6) float64
        Candidate wrenches.
    allowed : (N,) bool
    fx : FixedContacts
    W : (N + k, 6) float64
        ``Wc``, then the ``k`` fixed contacts' wrenches (row ``N + j`` is fixed contact ``j``).
    """

    part: Part
    cs: ContactSet
    center: np.ndarray
    L: float
    fixed: tuple
    forbidden: dict | None
    settings: Settings
    Wc: np.ndarray
    allowed: np.ndarray
    fx: object
    W: np.ndarray
    choice: object = None
    report: Reporter = field(default_factory=Reporter, repr=False, compare=False)
    clock: Clock = field(default_factory=Clock, repr=False, compare=False)

    @classmethod
    def build(cls, part, cs, center, L, fixed, forbidden, settings, report=None, clock=None,
              choice=None):
        """The problem on contact set ``cs``: wrenches, allowed candidates, fixed rows."""
        tol = settings.tolerances
        Wc = wrenches(cs.points, cs.normals, center, L)
        allowed = allowed_candidates(cs, part, forbidden, tol)
        if choice is not None:
            allowed &= choice.keep[cs.source_face]
        fx = resolve_fixed(fixed or (), part, cs, tol)
        W = np.vstack([Wc, wrenches(fx.points, fx.normals, center, L)]) if len(fx) else Wc
        return cls(part, cs, center, L, tuple(fixed or ()), forbidden, settings, Wc, allowed,
                   fx, W, choice, report or Reporter(), clock or Clock())

    def on(self, cs: ContactSet) -> Problem:
        """The same problem on another contact set (after a local refinement)."""
        return Problem.build(self.part, cs, self.center, self.L, self.fixed, self.forbidden,
                             self.settings, self.report, self.clock, self.choice)

    def relaxed(self, fixed: bool = False, forbidden=(), report=None, clock=None,
                **settings) -> Problem:
        """The problem without the fixed contacts and/or some kinds of forbidden region.

        ``forbidden`` names kinds (``"faces"``, ``"boxes"``, ...) to drop; ``settings``
        replace fields of :class:`Settings`; ``report`` and ``clock`` default to this one's.
        """
        kept = {k: v for k, v in (self.forbidden or {}).items() if k not in forbidden}
        return Problem.build(self.part, self.cs, self.center, self.L,
                             () if fixed else self.fixed, kept or None,
                             replace(self.settings, **settings), report or self.report,
                             clock or self.clock, self.choice)

    @property
    def N(self) -> int:
        return len(self.cs)

    @property
    def k(self) -> int:
        return len(self.fx)

    @cached_property
    def pool(self) -> np.ndarray:
        """Allowed candidate rows."""
        return np.flatnonzero(self.allowed)

    @cached_property
    def fixed_rows(self) -> np.ndarray:
        return self.N + np.arange(self.k)

    @cached_property
    def P(self) -> np.ndarray:
        """(N + k, 3) contact points of the rows of ``W``."""
        return np.vstack([self.cs.points, self.fx.points]) if self.k else self.cs.points

    @cached_property
    def usable(self) -> np.ndarray:
        return np.r_[self.pool, self.fixed_rows]

    def progress(self, with_quality: bool = True):
        """The callback the algorithms get: ``(phase, iteration, quality)``."""
        if with_quality:
            return lambda ph, it, q: self.report(ph, it, q)
        return lambda ph, it, q: self.report(ph, it)


@dataclass(frozen=True)
class Run:
    """One restart: its Algorithm 1 fixture and its optimum (rows of ``W``)."""

    restart: int
    init: InitialFixture
    opt: Optimized

    def movable(self, problem: Problem) -> np.ndarray:
        return self.init.contacts < problem.N


@dataclass(frozen=True)
class Chosen:
    """The rows that the result reports: best, its start, runners-up, the best's history."""

    best: np.ndarray
    initial: np.ndarray
    alternatives: tuple
    history: tuple

    def remap(self, child: dict, old_n: int, new_n: int) -> Chosen:
        """The same contacts after a refinement: candidates to their medial children."""
        def one(idx):
            idx = np.asarray(idx, np.int64)
            out = idx - old_n + new_n
            movable = idx < old_n
            out[movable] = [child[int(i)] for i in idx[movable]]
            return out
        return Chosen(one(self.best), one(self.initial),
                      tuple(one(a) for a in self.alternatives), self.history)

    def rows(self) -> np.ndarray:
        return np.concatenate([self.best, self.initial, *self.alternatives])
