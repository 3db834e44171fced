"""The stages of :func:`fixture_core.solve`, each over one small :class:`Problem`.

``prepare`` (part, contact set, wrenches) -> ``feasibility`` (the infeasibility certificate)
-> ``starts``: per restart ``initial`` (Algorithm 1) and ``optimise`` (Algorithm 2) -> ``kick``
(iterated local search on the best start) -> ``grow`` (to ``n > 7`` contacts) -> ``choose``
(best and runners-up); what follows the search (``regions``, ``upper_limit``, ``assemble``) is in
:mod:`fixture_core.outcome`.

The problem object and its settings are in :mod:`fixture_core.problem`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .bodies import select_body
from .brep import resolve_brep
from .constraints import points_in_shapes, refine_for_forbidden
from .contacts import build_contact_set
from .errors import InvalidParameterError, NoFormClosureError, SolveCancelled
from .feasibility import infeasibility_certificate, weakest_twist
from .optimize import (
    Optimized,
    iterated_local_search,
    optimize_exact,
    optimize_hull,
    optimize_paper,
)
from .part import load_part
from .partcache import check_signature
from .problem import Chosen, Clock, Problem, Reporter, Run, Settings
from .search import InitialFixture, initial_fixture
from .wrench import face_torque_scale, twist_of_singular_vector

__all__ = ["choose", "feasibility", "grow", "guarded_start", "initial", "kick", "levels",
           "optimise", "prepare", "starts"]

#: Above twice this many allowed candidates, each start first works on a random sample.
COARSE_CANDIDATES = 50_000
#: Candidates tried per step when growing to n > 7 contacts. 24 leaves a 100 x 100 x 0.5
#: plate at Q = 0.035 with 8 contacts, 96 reaches 0.19 (about 3x the time of 24).
GROW_SHORTLIST = 96
OPTIMIZERS = {"exact": optimize_exact, "paper": optimize_paper}
_OPTIMIZERS = OPTIMIZERS


def prepare(source, settings: Settings, fixed=(), forbidden=None, max_triangles=None,
            report: Reporter | None = None, clock: Clock | None = None,
            cache=None, linear_deflection: float | None = None) -> Problem:
    """Load the part, build its contact set and the problem on it.

    B-rep constraints (``{"brep_face": k}``, ``forbidden.brep_faces``) become file-face ones
    first (:func:`fixture_core.brep.resolve_brep`).

    The default torque scale is the largest distance from the reference point to a *vertex*
    of the contact mesh (of the chosen body), i.e. to any point of its surface: every
    candidate of any later refinement (a point of a triangle) stays within it. It is read
    from ``cache["torque_scale"]`` when there, and stored there otherwise
    (:mod:`fixture_core.partcache`).
    """
    report, clock = report or Reporter(), clock or Clock()
    report("load", 0)
    part = load_part(source, settings.tolerances, max_triangles,
                     linear_deflection=linear_deflection)
    fixed, forbidden = resolve_brep(fixed, forbidden, part)
    choice = select_body(part, settings.body, settings.bodies)
    clock.lap("load")
    report("contact_set", 0)
    cs = build_contact_set(part, settings.max_edge, settings.target_candidates,
                           settings.tolerances)
    if settings.max_edge is None or np.isfinite(settings.max_edge):
        # Triangles across a forbidden box or sphere are split, so contacts can come close.
        cs = refine_for_forbidden(cs, part, forbidden, settings.tolerances)
    center = part.center_of_mass if choice is None else choice.center_of_mass
    mine = cs.faces if choice is None else cs.faces[choice.keep[cs.source_face]]
    check_signature(cache, len(cs), center)
    L = settings.torque_scale
    if not L and cache is not None and cache.get("torque_scale"):
        L = float(cache["torque_scale"])
    if not L:
        L = face_torque_scale(cs.vertices, mine, center)
        if cache is not None and settings.torque_scale is None:
            cache["torque_scale"] = L
    problem = Problem.build(part, cs, center, L, fixed, forbidden, settings, report, clock,
                            choice)
    fx = problem.fx
    gaps = np.linalg.norm(fx.points[:, None] - fx.points[None], axis=2)
    gaps[np.eye(len(fx), dtype=bool)] = np.inf
    if len(fx) > 1 and gaps.min() < settings.min_distance:
        i, j = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
        raise InvalidParameterError(
            f"fixed contacts {int(min(i, j))} and {int(max(i, j))} are {gaps[i, j]:.6g} apart, "
            f"less than min_distance {settings.min_distance:.6g}", parameter="fixed")
    if choice is not None and not choice.keep[fx.faces].all():
        elsewhere = sorted(int(f) for f in fx.faces if not choice.keep[int(f)])
        raise InvalidParameterError(
            f"fixed contacts on faces {elsewhere} of another body than body={choice.index}",
            parameter="fixed", faces=elsewhere)
    forbidden_faces = set((forbidden or {}).get("faces") or [])
    clash = sorted(int(f) for f in problem.fx.faces if int(f) in forbidden_faces)
    if clash:
        raise InvalidParameterError(
            f"fixed contacts on forbidden faces {clash}", parameter="fixed", faces=clash)
    inside = points_in_shapes(problem.fx.points, forbidden)
    if inside:
        raise InvalidParameterError(
            f"fixed contacts {inside} lie inside a forbidden box or sphere",
            parameter="fixed", fixed=inside)
    clock.lap("contact_set")
    return problem


def feasibility(problem: Problem) -> dict:
    """The weakest twist of the usable wrenches; raises when no fixture can exist."""
    problem.report("feasibility", 0)
    pool, n, k = problem.pool, problem.settings.contacts, problem.k
    if len(pool) < n - k:
        raise NoFormClosureError(
            f"no form-closure fixture exists: only {len(pool)} candidates are allowed for "
            f"{n - k} free contacts", kind="too_few_candidates", allowed=int(len(pool)),
        )
    usable = problem.usable
    # Every row, in order (no forbidden zone, no fixed contact): W itself, not a copy.
    every = len(usable) == len(problem.W) and bool(np.all(usable == np.arange(len(usable))))
    Wu = problem.W if every else problem.W[usable]
    t_vec, strength, relative = weakest_twist(Wu)
    cert = infeasibility_certificate(Wu, problem.settings.tolerances,
                                     twist=(t_vec, strength, relative))
    twist = twist_of_singular_vector(t_vec, problem.center, problem.L)
    twist.update(strength=strength, relative_strength=relative)
    if cert is not None:
        what = ("the allowed wrenches leave a free twist (a body of revolution, or every "
                "allowed face parallel to an axis)" if cert.kind == "free_twist" else
                "a hyperplane through the origin has every allowed wrench on one side")
        raise NoFormClosureError(
            f"no form-closure fixture exists: {what}", certificate=cert.vector,
            kind=cert.kind, margin=cert.margin,
            twist=twist_of_singular_vector(cert.vector, problem.center, problem.L),
        )
    problem.clock.lap("feasibility")
    return twist


def initial(problem: Problem, restart: int, first: int | None = None):
    """Algorithm 1 for one restart, on the coarsest sample first (all candidates if it fails).

    Returns
    -------
    init : InitialFixture
    levels : list of (P_i,) int64
        The nested samples Algorithm 2 climbs through, the last one every allowed candidate.
    """
    s = problem.settings
    rng = np.random.default_rng([s.seed, restart])
    # Coarse to fine on large candidate sets: Algorithms 1 and 2 on a random sample, then
    # Algorithm 2 again on samples four times larger, ending on every candidate. The end
    # point is still a local optimum over all single swaps of the full set.
    levels = _levels(problem.pool, rng, first or COARSE_CANDIDATES)

    def search(pool):
        return initial_fixture(problem.W, pool, problem.fixed_rows, rng, problem.P,
                               s.min_distance, tolerances=s.tolerances,
                               progress=problem.progress(with_quality=False))

    try:
        init = search(levels[0])
    except NoFormClosureError:
        if len(levels) == 1:
            raise
        init = search(problem.pool)
    problem.clock.lap("search")
    return init, levels


def optimise(problem: Problem, init: InitialFixture, levels: list, optimizer=None) -> Optimized:
    """Algorithm 2 from ``init``, climbing through ``levels`` (coarse to fine).

    ``optimizer`` defaults to the method's (:data:`OPTIMIZERS`); the anytime search passes it
    wrapped with its deadline (:func:`fixture_core.budget.timed`).
    """
    s = problem.settings
    optimizer = optimizer or OPTIMIZERS[s.method]
    movable = init.contacts < problem.N
    opt = None
    for level in levels:
        step = optimizer(problem.W, init.contacts if opt is None else opt.contacts, movable,
                         level, problem.P, s.min_distance, tolerances=s.tolerances,
                         progress=problem.progress())
        opt = step if opt is None else _chain(opt, step)
    problem.report("optimize", opt.iterations, opt.quality)
    problem.clock.lap("optimize")
    return opt


def starts(problem: Problem):
    """Algorithms 1 and 2 for every restart; a restart that fails is recorded, not fatal.

    Returns
    -------
    runs : list of Run
        Successful restarts, in order.
    failed : list of dict
        ``{"restart", "stage", "error"}`` for each restart that raised.

    Raises
    ------
    SolveCancelled
        At once.
    NoFormClosureError, or the first error
        When every restart failed.
    """
    runs, failed, errors = [], [], []
    for r in range(problem.settings.restarts):
        run = guarded_start(problem, r, lambda r=r: _start(problem, r), failed, errors)
        if run is not None:
            runs.append(run)
    if not runs:
        raise next((e for e in errors if isinstance(e, NoFormClosureError)), errors[0])
    return runs, failed


def _start(problem: Problem, r: int) -> Run:
    init, levels = initial(problem, r)
    return Run(r, init, optimise(problem, init, levels))


def guarded_start(problem: Problem, r: int, run, failed: list, errors: list):
    """``run()`` (one start), or ``None`` with the failure recorded in ``failed`` (and the
    exception in ``errors``): one unlucky start must not end the solve. A cancel or a
    MemoryError still ends it at once."""
    try:
        return run()
    except (SolveCancelled, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001 - see above
        problem.clock.lap("search")
        failed.append({"restart": r, "stage": "search",
                       "error": f"{type(exc).__name__}: {exc}"})
        errors.append(exc)
        return None


def kick(problem: Problem, runs: list):
    """Iterated local search on the best run (coarse sample first on large sets).

    Returns
    -------
    runs : list of Run
        With the best run's optimum replaced.
    improved : int
        Kicks that raised the quality.
    """
    s = problem.settings
    if not s.kicks:
        return runs, 0
    optimizer = _OPTIMIZERS[s.method]
    rng = np.random.default_rng([s.seed, s.restarts, 1])
    levels = _levels(problem.pool, rng)
    b = max(range(len(runs)), key=lambda i: runs[i].opt.quality)
    best = runs[b]
    movable = best.movable(problem)
    kicked, improved = iterated_local_search(
        optimizer, problem.W, best.opt, movable, levels[0], problem.P, rng, s.kicks,
        s.min_distance, tolerances=s.tolerances, progress=problem.progress())
    if len(levels) > 1 and improved:
        fine = optimizer(problem.W, kicked.contacts, movable, problem.pool, problem.P,
                         s.min_distance, tolerances=s.tolerances, progress=problem.progress())
        kicked = _chain(kicked, fine)
    runs = list(runs)
    runs[b] = replace(best, opt=kicked)
    problem.clock.lap("optimize")
    return runs, improved


def grow(problem: Problem, runs: list, n: int, failed: list | None = None) -> list:
    """Every run's 7-contact optimum grown to ``n`` contacts (unchanged for ``n == 7``).

    A run whose growth raises is left out and recorded in ``failed``
    (``{"restart", "stage": "grow", "error"}``); when every run fails the first error is
    raised.
    """
    if n <= 7:
        return list(runs)
    s = problem.settings
    out, errors = [], []
    for run in runs:
        try:
            opt = optimize_hull(problem.W, run.opt.contacts, run.movable(problem), problem.pool,
                                problem.P, n, s.min_distance, shortlist=GROW_SHORTLIST,
                                tolerances=s.tolerances, progress=problem.progress())
        except (SolveCancelled, MemoryError):
            raise
        except Exception as exc:  # noqa: BLE001 - e.g. Qhull on a degenerate hull
            errors.append(exc)
            if failed is not None:
                failed.append({"restart": run.restart, "stage": "grow",
                               "error": f"{type(exc).__name__}: {exc}"})
            continue
        out.append(replace(run, opt=opt))
    if not out:
        raise errors[0]
    problem.clock.lap("optimize")
    return out


def choose(runs: list, alternatives: int) -> Chosen:
    """The best run and up to ``alternatives`` distinct runners-up, best first."""
    order = sorted(range(len(runs)), key=lambda i: -runs[i].opt.quality)
    best = runs[order[0]]
    seen = {tuple(sorted(best.opt.contacts.tolist()))}
    alt = []
    for i in order[1:]:
        key = tuple(sorted(runs[i].opt.contacts.tolist()))
        if key in seen or len(alt) >= alternatives:
            continue
        seen.add(key)
        alt.append(runs[i].opt.contacts.copy())
    return Chosen(best.opt.contacts.copy(), best.init.contacts.copy(), tuple(alt),
                  tuple(best.opt.history))


def _chain(first: Optimized, then: Optimized) -> Optimized:
    """``then`` continued from ``first``: one history, the evaluations summed."""
    return Optimized(then.contacts, then.quality, first.history + then.history[1:],
                     first.evaluated + then.evaluated)


def levels(pool: np.ndarray, rng: np.random.Generator, first: int = COARSE_CANDIDATES) -> list:
    """Nested random samples of ``pool``, each four times larger, the last one ``pool`` itself.

    The first has ``first`` candidates; there is none below twice that many.
    """
    sizes = []
    size = first
    while 2 * size < len(pool):
        sizes.append(size)
        size *= 4
    order = rng.permutation(len(pool))
    return [np.sort(pool[order[:k]]) for k in sizes] + [pool]


_levels = levels
