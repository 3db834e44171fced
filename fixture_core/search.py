"""Algorithm 1 of the paper: search of an initial form-closure fixture.

Six wrenches ``S`` and the origin span a simplex. Writing a candidate as ``x = S^T mu``, the
origin is strictly inside ``conv(S + {x})`` iff every ``mu_i < 0`` (the set ``C_1``); if every
``mu_i >= 0`` (``C_2``) the candidate lies in the cone of ``S`` and can never close it with
these six. The paper's hyperplanes through the origin are exactly the coordinate planes
``mu_i = 0``, so one ``(N, 6)`` product classifies every candidate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import NoFormClosureError, SolveCancelled
from .quality import simplex
from .tolerances import DEFAULT_TOLERANCES, Tolerances

__all__ = ["InitialFixture", "initial_fixture", "far_enough", "pairwise_ok"]


@dataclass(frozen=True)
class InitialFixture:
    """Result of Algorithm 1.

    Attributes
    ----------
    contacts : (7,) int64
        Rows of the wrench array.
    iterations : int
    alternatives : int
        How many form-closure fixtures the last ``C_1`` offered (the paper's "18 other").
    restarts : int
        Fresh random sets drawn after the labels exhausted a set.
    """

    contacts: np.ndarray
    iterations: int
    alternatives: int
    restarts: int


#: With ``min_distance``, times the exploration labels may be cleared when they run out.
MAX_SWEEPS = 8


def far_enough(points: np.ndarray, chosen: np.ndarray, candidates: np.ndarray, min_distance: float) -> np.ndarray:
    """Mask of ``candidates`` at least ``min_distance`` from every point in ``chosen``.

    Parameters
    ----------
    points : (M, 3) float64
    chosen, candidates : (k,), (P,) int64
        Rows of ``points``.

    Returns
    -------
    (P,) bool
    """
    if min_distance <= 0 or len(chosen) == 0:
        return np.ones(len(candidates), bool)
    d2 = ((points[candidates, None, :] - points[None, chosen, :]) ** 2).sum(-1)
    return np.all(d2 >= min_distance**2, axis=1)


def initial_fixture(
    W: np.ndarray,
    pool: np.ndarray,
    fixed: np.ndarray,
    rng: np.random.Generator,
    points: np.ndarray,
    min_distance: float = 0.0,
    max_iterations: int = 20_000,
    tolerances: Tolerances = DEFAULT_TOLERANCES,
    progress=None,
) -> InitialFixture:
    """Algorithm 1 with the paper's exploration labels.

    Parameters
    ----------
    W : (M, 6) float64
        Wrenches of all candidates and fixed contacts.
    pool : (P,) int64
        Rows of ``W`` that may be chosen (allowed candidates).
    fixed : (k,) int64
        Rows of ``W`` that are in every fixture and never replaced, ``k <= 6``.
    rng : numpy.random.Generator
    points : (M, 3) float64
        Contact points, for ``min_distance``.

    Returns
    -------
    InitialFixture

    Raises
    ------
    NoFormClosureError
        When every candidate has been explored without finding a fixture.
    """
    fixed = np.asarray(fixed, np.int64)
    pool = np.asarray(pool, np.int64)
    free = 6 - len(fixed)
    if len(pool) < free + 1:
        raise NoFormClosureError(
            f"only {len(pool)} allowed candidates for {free + 1} free contacts",
            kind="too_few_candidates",
        )
    Wp = W[pool]
    explored = np.zeros(len(pool), bool)
    eps = tolerances.barycentric
    restarts = 0

    def fresh_set():
        avail = np.flatnonzero(~explored)
        if len(avail) < free:
            return None
        for _ in range(50):
            pick = rng.choice(avail, free, replace=False)
            S = np.r_[fixed, pool[pick]]
            if pairwise_ok(points, S, min_distance):
                return S
        # Crowded by min_distance: pick one at a time among those far enough from the chosen
        # (never a set that breaks it: no later step would repair it).
        ok = far_enough(points, fixed, pool[avail], min_distance)
        S = list(fixed)
        while len(S) < 6:
            choices = np.flatnonzero(ok)
            if not len(choices):
                return None
            c = int(pool[avail[rng.choice(choices)]])
            S.append(c)
            ok &= far_enough(points, np.array([c]), pool[avail], min_distance)
        return np.array(S, np.int64)

    S = fresh_set()
    sweeps = 0
    for it in range(1, max_iterations + 1):
        if progress is not None and it % 16 == 0 and progress("search", it, None):
            raise SolveCancelled("stopped during the search of an initial fixture")
        if S is None and min_distance > 0 and sweeps < MAX_SWEEPS:
            # The labels say which sets cannot close, not which can be spaced: with
            # min_distance they can run out before a spaced fixture is found. Start over.
            sweeps += 1
            explored[:] = False
            S = fresh_set()
        if S is None:
            break
        M = W[S]
        sv = np.linalg.svd(M, compute_uv=False)
        if not sv[-1] > tolerances.singular * sv[0]:
            # Linearly dependent set: no seventh wrench can close it; swap a random free one.
            if free == 0:
                break
            avail = np.flatnonzero(~explored & ~np.isin(pool, S))
            if not len(avail):
                break
            S = S.copy()
            pick = pool[rng.choice(avail)]
            slot = len(fixed) + rng.integers(free)
            rest = np.delete(S, slot)
            if not far_enough(points, rest, np.array([pick]), min_distance)[0]:
                far = np.flatnonzero(far_enough(points, rest, pool[avail], min_distance))
                if not len(far):
                    restarts += 1
                    S = fresh_set()
                    continue
                pick = pool[avail[rng.choice(far)]]
            S[slot] = pick
            continue
        mu = Wp @ np.linalg.inv(M)  # (P, 6): x = S^T mu
        in_s = np.isin(pool, S)
        c1 = np.all(mu < -eps, axis=1) & ~in_s
        if c1.any():
            c1[c1] = far_enough(points, S, pool[c1], min_distance)
        if c1.any():
            choices = np.flatnonzero(c1)
            rng.shuffle(choices)
            for choice in choices[:64]:
                contacts = np.r_[S, pool[choice]]
                if simplex(W[contacts], tolerances).form_closure:
                    return InitialFixture(contacts, it, int(c1.sum()), restarts)
        c2 = np.all(mu >= -eps, axis=1)
        explored |= c2
        mixed = np.flatnonzero(~c1 & ~c2 & ~explored & ~in_s)
        if free == 0:
            break  # six fixed contacts: C_1 was the only chance
        replaced = False
        if len(mixed):
            rng.shuffle(mixed)
            for j in mixed[:16]:
                wj = Wp[j]
                movable = np.arange(len(fixed), 6)
                order = movable[np.argsort(np.linalg.norm(M[movable] - wj, axis=1))]
                for i in order:
                    T = S.copy()
                    T[i] = pool[j]
                    if pairwise_ok(points, T, min_distance):
                        S, replaced = T, True
                        break
                if replaced:
                    break
        if not replaced:
            restarts += 1
            S = fresh_set()
    raise NoFormClosureError(
        "no form-closure fixture found: Algorithm 1 explored every allowed candidate"
        + ("" if free else " (six contacts are fixed and no seventh closes them)"),
        kind="search_exhausted",
    )


def pairwise_ok(points: np.ndarray, idx: np.ndarray, min_distance: float) -> bool:
    """True when the points ``points[idx]`` are pairwise at least ``min_distance`` apart."""
    if min_distance <= 0:
        return True
    p = points[idx]
    d2 = ((p[:, None] - p[None]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    return bool(d2.min() >= min_distance**2)
