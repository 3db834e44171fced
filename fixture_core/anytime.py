"""The search of :func:`fixture_core.solve`: starts and kicks, under an optional time budget.

One schedule serves both stop rules:

1. ``restarts`` starts: each a seed fixture, then Algorithm 2 from it. Even starts (0, 2,
   ...) are seeded with the best of :data:`SUBSETS` random 7-subsets of the allowed
   candidates scored in closed form (fixed contacts always in, ``min_distance`` respected;
   Q about 0.03 for 10 ms), odd starts with Algorithm 1 (the paper's; Q about 0.002). A
   random draw without a form-closure subset falls back to Algorithm 1.
2. Kicks (iterated local search, :func:`_kick`: :data:`KICK` random contacts replaced, one
   round at a time, climbed first on a wrench-space-distinct sample, :data:`DISTINCT`):
   always on the best run that has not yet failed :data:`PATIENCE` kicks in a row; a kick
   that raises a run's quality resets its count. With :data:`CHAIN` the first kick at each
   new optimum of a run is the deterministic variable-depth move (:func:`_chain_kick`). When every run is stagnant, a new start
   joins them (and gets the kicks while it is the best live one).

Without a budget the schedule stops after ``restarts`` starts and ``kicks`` kicks: a plain
solve is deterministic for a given seed. With ``time_budget_s`` the deadline is the stop
rule: the starts stop early when it comes (at least one start always runs), and kicks (or, with
``kicks=0``, further starts) go on until it. A start's Algorithm 2 then runs in chunks of
:data:`~fixture_core.budget.CHUNK` swaps with the deadline checked between them, so a start stopped by the deadline
keeps the fixture reached so far; a kick is stopped from its progress callback and only
loses itself (its climb is :func:`~fixture_core.optimize.iterated_local_search`'s, first
improvement with the exact method); where it stops depends on the machine's speed, so a
budgeted solve is not reproducible. The deadline of the search is the budget minus an
estimate of what comes after it (ICRs, growth to more contacts), so that the whole solve fits
(:class:`~fixture_core.budget.Budget`). The upper limit, whose cost varies most, is solved under a budget right
after the first start (from its optimum), so that its real cost is known; its SLSQP starts are
cut to 10 % of the budget.
The climbs, kick draws and random-subset seeds run compiled (:mod:`fixture_core.climb`; the
``COMPILED_*``, ``START_FIRST`` and ``FINE_FIRST`` constants switch back to the Python paths).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from . import optimize
from .budget import Budget, timed
from .budget import chain as _chain
from .climb import (
    best_subset,
    chain_swap,
    climb_first_improvement,
    distinct_sample,
    first_climber,
    kick_draw,
)
from .errors import NoFormClosureError
from .optimize import Optimized, optimize_exact
from .problem import Problem, Run
from .quality import simplex, simplex_quality
from .search import InitialFixture

__all__ = ["Budget", "search", "random_seed", "timed"]

#: Random 7-subsets drawn per seeded start (about 10 ms for 2,000 on this machine).
SUBSETS = 2000
#: Failed kicks in a row after which a run is left alone (50 with the compiled kicks, about
#: three times as many per second: at least as good as 25 in each of four equal-time rounds,
#: BENCHMARKS.md "Search policy, round 3"; 25 was best against 12 in round 2).
PATIENCE = 50
#: Candidates of the first (smallest) sample the starts and kicks climb on before the whole
#: set: a step costs in proportion to the candidates, and on 20,000 the optimum of a
#: 4,000-sample is a few steps from the full one.
SAMPLE = 4000
#: Seeds of the starts: "mixed" (random subsets on even starts, Algorithm 1 on odd ones),
#: "once" (Algorithm 1 on start 1 only) or "paper" (Algorithm 1 on every start).
SEEDING = "mixed"
#: Contacts a kick replaces: 1, a random single swap that keeps form closure, then the
#: climb (cheaper climbs back, so more kicks per second; better than 2 or 3 at equal time,
#: BENCHMARKS.md "Search policy experiments, round 2").
KICK = 1
#: Kick sizes drawn from, uniformly, each kick (None: always :data:`KICK`).
KICK_SIZES = None
#: Share of kicks whose first new contact is drawn among the candidates beyond the closest
#: facet (the only ones that can raise the quality), replacing a vertex of that facet.
KICK_BIAS = 0.0
#: Kick draws made and scored at once; of those that keep form closure the kick climbs
#: from the first ("first": a uniform random kick, as one draw at a time gives) or from the
#: best ("best": a greedy kick).
KICK_BATCH = 64
KICK_PICK = "first"
#: A kick's optimum on the sample within this fraction of its run's quality is climbed on
#: every candidate (which may lift it above); 0: only one that beats the run (equal quality
#: per second at 1 s in bench/search_policy.py, and cheaper kicks).
NEAR = 0.0
#: A kick's optimum within this fraction below the fixture it was kicked from becomes the
#: run's next kick start (a walk on the plateau of near-optima; the run keeps its best);
#: 0: kicks always start from the run's best.
WALK = 0.0
#: Kick draws in compiled code (:func:`fixture_core.climb.kick_draw`, a 7x7 solve a draw),
#: the same uniform random kick as :data:`KICK_BATCH` draws scored by ``simplex_quality`` at
#: about 0.8 ms a kick. Only with ``KICK_BIAS == 0`` and ``KICK_PICK == "first"``.
COMPILED_KICK = True
#: Kicks climb first on :data:`SAMPLE` wrench-space-distinct candidates (climb.distinct_sample),
#: not a uniform sample: better at equal time (BENCHMARKS.md "Search policy, round 4").
DISTINCT = True
#: Depth of the variable-depth move (:func:`fixture_core.climb.chain_swap`: the best swap,
#: improving or not, then the best from there) tried once at each new optimum of a run, on
#: the kicks' first sample, before its random kicks; 0: none. Depth 2 against none at equal
#: time: at 1 s median ratio +0.001 / +0.005 / -0.003 / +0.004 and worst seed 0 / +0.009 /
#: +0.014 / +0.004 in four rounds, at 3 s median -0.004 / +0.003, mean -0.003 / 0 in two
#: (nist_ctc05 -0.012 in both): equal within the noise, so off (BENCHMARKS.md "Search
#: policy, round 5"); depth 3 and the move over every candidate were no better.
CHAIN = 0
#: Share of the search left under which no new start is made when every run is stagnant:
#: the best run gets more kicks instead (a new start, at a fraction of the best run's quality,
#: cannot catch up in the time left). 0: always a new start.
LATE = 0.0
#: The random-subset seeds drawn and scored in compiled code, the same rule
#: (:func:`fixture_core.climb.best_subset`: about 2 ms for 2,000, 13 ms batched in numpy).
COMPILED_SEED = True
#: The starts' climbs (START_FIRST) and the climbs of a kick's optimum on the larger samples
#: and every candidate (FINE_FIRST) by first improvement in compiled code instead of the
#: best swap per step (False: best improvement, in pieces of CHUNK swaps). Better at equal
#: time in bench/search_policy.py (BENCHMARKS.md "Search policy, round 3").
START_FIRST = True
FINE_FIRST = True
#: Confirm every kick's climb with the exact ``simplex`` (True), or only those whose own
#: quality ends near or above the run's (False: the others are thrown away unconfirmed).
CONFIRM_ALL = False
#: Swaps of a first-improvement climb between two looks at the deadline.
FIRST_CHUNK = 64
def random_seed(problem: Problem, pool: np.ndarray, rng: np.random.Generator,
                subsets: int | None = None) -> InitialFixture | None:
    """The best of ``subsets`` random fixtures on ``pool``, or None if none has form closure.

    Each draws ``7 - k`` distinct candidates of ``pool`` beside the ``k`` fixed contacts;
    draws closer than ``min_distance`` are dropped; the rest are scored in closed form.

    Returns
    -------
    InitialFixture or None
        ``contacts`` (7,) rows of ``problem.W``; ``alternatives`` counts the form-closure
        subsets of the draw.
    """
    s, k = problem.settings, problem.k
    subsets = subsets or SUBSETS
    free = 7 - k
    if len(pool) < free:
        return None
    if COMPILED_SEED:
        rows, count = best_subset(problem.W, pool, problem.P, problem.fixed_rows, subsets,
                                  s.min_distance, s.tolerances, rng)
        return None if rows is None else InitialFixture(rows, 0, count, 0)
    idx = rng.choice(pool, size=(subsets, free))
    srt = np.sort(idx, axis=1)
    ok = (np.diff(srt, axis=1) > 0).all(axis=1)
    # Fixed contacts first, as Algorithm 1 orders them.
    rows = np.hstack([np.broadcast_to(problem.fixed_rows, (subsets, k)), idx])[ok]
    if s.min_distance > 0 and len(rows):
        p = problem.P[rows]  # (S, 7, 3)
        d2 = ((p[:, :, None] - p[:, None]) ** 2).sum(-1)
        d2[:, np.arange(7), np.arange(7)] = np.inf
        rows = rows[d2.min(axis=(1, 2)) >= s.min_distance**2]
    if not len(rows):
        return None
    q, fc = simplex_quality(problem.W[rows], s.tolerances)
    if not fc.any():
        return None
    return InitialFixture(rows[int(np.argmax(q))].copy(), 0, int(fc.sum()), 0)


def search(problem: Problem):
    """Starts and kicks (module docstring); ``stages.starts`` and ``stages.kick`` in one.

    Returns
    -------
    runs : list of Run
        Every successful start, its optimum after the kicks it got.
    failed : list of dict
        ``{"restart", "stage", "error"}`` per start that raised.
    info : dict
        ``starts``, ``kicks``, ``kicks_improved``, ``optimize_iterations`` (per run, before
        kicks), ``reached`` (the deadline stopped the search).

    Raises
    ------
    SolveCancelled
        At once.
    NoFormClosureError, or the first error
        When every start failed.
    """
    from . import stages

    s = problem.settings
    budget = problem.clock.budget
    optimizer = timed(stages.OPTIMIZERS[s.method], budget)
    runs, fails, failed, errors, steps = [], [], [], [], []
    current = []  # per run, the fixture its kicks start from (its optimum unless WALK)
    chained = []  # per run, CHAIN's move was tried at its optimum

    def expired():
        return budget is not None and budget.expired()

    report = problem.progress()

    def kick_progress(phase, iteration, q):
        report(phase, iteration, q)
        if expired():
            raise _Deadline

    gathered = {}  # W of each pool a first-improvement climb runs on, gathered once
    first = s.method == "exact" and optimize_exact is stages.OPTIMIZERS["exact"]

    def seeded(r: int) -> Run:
        init, levels = _seed(problem, r)
        climb = optimizer
        if first and START_FIRST:
            climb = first_climber(budget, np.random.default_rng([s.seed, r, 2]), gathered,
                                  FIRST_CHUNK)
        return Run(r, init, stages.optimise(problem, init, levels, climb))

    def start(r: int) -> bool:
        run = stages.guarded_start(problem, r, lambda: seeded(r), failed, errors)
        if run is None:
            return False
        opt = run.opt
        runs.append(run)
        chained.append(False)
        current.append(opt)
        fails.append(0)
        steps.append(opt.iterations)
        return True

    r = 0
    while r < s.restarts and not (runs and expired()):
        if start(r) and budget is not None and budget.upper is None and len(runs) == 1 \
                and s.upper_bound and (s.contacts == 7 or s.auto):
            budget.solve_upper(problem, runs[0].opt.contacts)
        r += 1
    if not runs:
        raise next((e for e in errors if isinstance(e, NoFormClosureError)), errors[0])

    rng = np.random.default_rng([s.seed, s.restarts, 1])

    def kick_samples():
        # At the first kick: on 1M candidates this costs 1.5 s a search without kicks spares.
        levels = stages.levels(problem.pool, rng, SAMPLE)
        if DISTINCT and len(levels) > 1:
            levels[0] = distinct_sample(problem.W, problem.pool, rng, SAMPLE)
        if first and FINE_FIRST:
            gathered.update({id(lv): (lv, np.ascontiguousarray(problem.W[lv], np.float64))
                             for lv in levels[1:]})
        return levels, np.ascontiguousarray(problem.W[levels[0]], np.float64)

    levels = Wsample = None
    fine = (first_climber(budget, rng, gathered, FIRST_CHUNK) if first and FINE_FIRST
            else optimizer)
    kicks = improved = 0
    while (not expired()) if budget is not None else kicks < s.kicks:
        # The best run that is not stagnant; a run that was never kicked (a later start, or
        # a weaker early one) is not.
        live = [i for i in range(len(runs)) if fails[i] < PATIENCE]
        pick = max(live, key=lambda i: runs[i].opt.quality) if live and s.kicks else None
        if pick is None and runs and _late(budget, kicks, s.kicks):
            # Too late for a new start to catch up: the best run is kicked on instead.
            pick = max(range(len(runs)), key=lambda i: runs[i].opt.quality)
            fails[pick] = 0
        if pick is None:
            if not start(r):  # a new start when every run is stagnant
                break
            r += 1
            continue
        if levels is None:
            levels, Wsample = kick_samples()
        run = runs[pick]
        movable = run.movable(problem)
        # The kick and its climb on the small sample (several times cheaper), then, when
        # that comes near the run's quality, the climb on every candidate decides.
        q = run.opt.quality
        here = current[pick]
        qc = here.quality
        # The bar the kick's optimum on the sample must pass to be climbed on the rest.
        bar = Optimized(here.contacts, qc * (1 - max(NEAR, WALK)) if len(levels) > 1
                        else qc * (1 - WALK))
        # The method's own optimiser (the kick's climb may then go by first improvement,
        # iterated_local_search's choice), stopped at the deadline through its progress
        # callback: a kick cut short only loses itself, its run keeps its optimum.
        try:
            if CHAIN and not chained[pick]:
                chained[pick] = True
                kicked, up = _chain_kick(problem, stages.OPTIMIZERS[s.method], bar, movable,
                                         levels[0], Wsample, rng, kick_progress)
            else:
                kicked, up = _kick(problem, stages.OPTIMIZERS[s.method], bar, movable,
                                   levels[0], Wsample, rng, kick_progress)
        except _Deadline:
            break
        kicks += 1
        if up and len(levels) > 1:
            for level in levels[1:]:
                kicked = _chain(kicked, fine(
                    problem.W, kicked.contacts, movable, level, problem.P, s.min_distance,
                    tolerances=s.tolerances, progress=problem.progress()))
        if kicked.quality > q * (1 + s.tolerances.improve):
            improved += 1
            fails[pick] = 0
            runs[pick] = replace(run, opt=Optimized(kicked.contacts, kicked.quality,
                                                    run.opt.history + (kicked.quality,),
                                                    run.opt.evaluated + kicked.evaluated))
            current[pick] = runs[pick].opt
            chained[pick] = False
        else:
            fails[pick] += 1
            if WALK and up and kicked.quality >= qc * (1 - WALK):
                # A walk among near-optimal fixtures: the next kick starts from here.
                current[pick] = Optimized(kicked.contacts, kicked.quality)
    problem.clock.lap("optimize")
    info = {"starts": r, "kicks": kicks, "kicks_improved": improved,
            "optimize_iterations": steps, "reached": bool(budget is not None and budget.reached)}
    return runs, failed, info


def _late(budget: Budget | None, kicks: int, planned: int) -> bool:
    """True once less than :data:`LATE` of the search is left: of the budget's search time,
    or without a budget of the ``planned`` kicks."""
    if not LATE:
        return False
    if budget is None:
        return planned - kicks < LATE * planned
    total = budget.search_end - budget.t0
    return budget.search_end - time.perf_counter() < LATE * total


def _seed(problem: Problem, r: int):
    """Start ``r``'s fixture and the nested samples Algorithm 2 climbs through."""
    from . import stages

    if SEEDING == "paper" or (r == 1 if SEEDING == "once" else r % 2):
        return stages.initial(problem, r, SAMPLE)
    problem.report("search", 0)
    rng = np.random.default_rng([problem.settings.seed, r])
    levels = stages.levels(problem.pool, rng, SAMPLE)
    init = random_seed(problem, levels[0], rng)
    problem.clock.lap("search")
    if init is None:
        return stages.initial(problem, r, SAMPLE)
    return init, levels


def _kick(problem: Problem, optimizer, best: Optimized, movable, pool, Wpool, rng, progress):
    """One kick of ``best``, then its climb on ``pool``: (best or the better climb, 1 or 0).

    :func:`~fixture_core.optimize.iterated_local_search`'s round (``KICK`` random movable
    contacts replaced by random candidates of ``pool``; the first draw that is a form-closure
    fixture with distinct contacts ``min_distance`` apart is climbed), with the policy of
    :data:`KICK_SIZES`, :data:`KICK_BIAS` and :data:`KICK_PICK`. The draws are made and
    scored :data:`KICK_BATCH` at a time in closed form: from an optimum most random draws
    lose form closure (about 1 in 20 keeps it), and one at a time cost a fifth of a kick.
    """
    s = problem.settings
    W, P = problem.W, problem.P
    free = np.flatnonzero(np.asarray(movable, bool))
    if not len(free):
        return best, 0
    sizes = KICK_SIZES or (KICK,)
    k = min(int(sizes[rng.integers(len(sizes))]) if len(sizes) > 1 else sizes[0], len(free))
    beyond = on_facet = None
    if KICK_BIAS:
        # Only a candidate beyond the closest facet can raise the quality: one of the new
        # contacts is drawn among them, in place of a vertex of that facet.
        sx = simplex(W[best.contacts], s.tolerances)
        e_q = -sx.a[sx.closest] / np.linalg.norm(sx.a[sx.closest])
        beyond = pool[Wpool @ e_q > sx.quality]
        on_facet = np.flatnonzero(free != sx.closest)  # positions in free
        if not len(beyond) or not len(on_facet):
            beyond = None
    trial = None
    B = KICK_BATCH
    if COMPILED_KICK and beyond is None and KICK_PICK == "first":
        trial = kick_draw(W, best.contacts, free, pool, P, k, s.min_distance, s.tolerances, rng,
                          Wpool=Wpool)
        B = 0  # no batched draws
    for _attempt in range(max(1, 256 // B) if B else 0):
        keys = rng.random((B, len(free)))
        new = rng.choice(pool, (B, k))
        if beyond is not None:
            biased = rng.random(B) < KICK_BIAS
            first = rng.choice(on_facet, B)
            keys[np.flatnonzero(biased), first[biased]] = -1.0  # sorts first: replaced
            new[biased, 0] = rng.choice(beyond, int(biased.sum()))
        out = free[np.argsort(keys, axis=1)[:, :k]]  # (B, k) distinct positions per draw
        trials = np.broadcast_to(best.contacts, (B, len(best.contacts))).copy()
        np.put_along_axis(trials, out, new, axis=1)
        srt = np.sort(trials, axis=1)
        ok = (np.diff(srt, axis=1) > 0).all(axis=1)
        if s.min_distance > 0:
            p = P[trials]  # (B, 7, 3)
            d2 = ((p[:, :, None] - p[:, None]) ** 2).sum(-1)
            d2[:, np.arange(7), np.arange(7)] = np.inf
            ok &= d2.min(axis=(1, 2)) >= s.min_distance**2
        if not ok.any():
            continue
        idx = np.flatnonzero(ok)
        q, fc = simplex_quality(W[trials[idx]], s.tolerances)
        if fc.any():
            j = idx[np.argmax(q)] if KICK_PICK == "best" else idx[np.argmax(fc)]
            trial = trials[j]
            break
    if trial is None:
        return best, 0
    return _climb_trial(problem, optimizer, best, trial, movable, pool, Wpool, rng, progress)


def _climb_trial(problem: Problem, optimizer, best: Optimized, trial, movable, pool, Wpool, rng,
                 progress):
    """The climb of a kicked fixture ``trial`` on ``pool``: (the climb, 1) when it beats
    ``best``, else (``best`` with the climb's evaluations counted, 0)."""
    s = problem.settings
    if optimizer is optimize_exact and optimize.COMPILED_CLIMB and not CONFIRM_ALL:
        # Only a climb above the run is kept: one that ends below it is not confirmed.
        o = climb_first_improvement(problem.W, trial, movable, pool, problem.P, s.min_distance,
                                    10_000, s.tolerances, progress, rng, Wpool,
                                    bar=best.quality)
        if o is None:
            return best, 0
    else:
        first = {"rng": rng, "Wpool": Wpool} if optimizer is optimize_exact else {}
        o = optimizer(problem.W, trial, movable, pool, problem.P, s.min_distance,
                      tolerances=s.tolerances, progress=progress, **first)
    if o.quality > best.quality * (1 + s.tolerances.improve):
        return Optimized(o.contacts, o.quality, best.history + (o.quality,),
                         best.evaluated + o.evaluated), 1
    return Optimized(best.contacts, best.quality, best.history,
                     best.evaluated + o.evaluated), 0


def _chain_kick(problem: Problem, optimizer, best: Optimized, movable, pool, Wpool, rng,
                progress):
    """:data:`CHAIN`'s variable-depth move of ``best`` on ``pool``, then its climb there: as
    :func:`_kick`'s result (best or the better climb, 1 or 0)."""
    s = problem.settings
    W, P = problem.W, problem.P
    trial = chain_swap(W, best.contacts, movable, pool, P, s.min_distance, CHAIN,
                       s.tolerances, Wpool=Wpool)
    if trial is None:
        return best, 0
    return _climb_trial(problem, optimizer, best, trial, movable, pool, Wpool, rng, progress)


class _Deadline(Exception):
    """The search's deadline came during a kick."""
