"""One entry point: :func:`solve` runs the whole pipeline on a part.

Contact set -> infeasibility certificate -> ``restarts`` x (Algorithm 1 -> Algorithm 2)
-> kicks -> growth to n contacts -> ICRs of the best fixture (Algorithm 3) -> upper limit
-> warnings with their causes. Each step is a stage of :mod:`fixture_core.stages` over one
:class:`fixture_core.problem.Problem`.
"""

from __future__ import annotations

from . import outcome, stages
from .anytime import SAMPLE, Budget, search
from .brep import flatten_fixed
from .diagnosis import choose_count, low_quality_warnings, solve_warnings
from .params import DEFAULT_KICKS, DEFAULT_RESTARTS, MAX_CONTACTS, validate_params
from .problem import Clock, Reporter, Settings
from .result import FixtureResult
from .tolerances import DEFAULT_TOLERANCES, Tolerances

__all__ = ["solve", "validate_params", "MAX_CONTACTS"]


def solve(
    source,
    *,
    contacts: int | str = 7,
    fixed=(),
    forbidden: dict | None = None,
    min_distance: float = 0.0,
    alpha: float = 0.75,
    restarts: int = DEFAULT_RESTARTS,
    kicks: int = DEFAULT_KICKS,
    alternatives: int = 0,
    seed: int = 0,
    method: str = "exact",
    torque_scale: float | None = None,
    target_candidates: int = 20_000,
    max_edge: float | None = None,
    upper_bound: bool = True,
    min_quality: float = 0.05,
    zones: str = "paper",
    body: int | None = None,
    bodies: str = "one",
    progress=None,
    tolerances: Tolerances = DEFAULT_TOLERANCES,
    max_triangles: int | None = None,
    time_budget_s: float | None = None,
    cache=None,
    linear_deflection: float | None = None,
) -> FixtureResult:
    """Find a high-quality form-closure fixture of a part and its ICRs.

    Parameters
    ----------
    source : bytes, path, trimesh.Trimesh or Part
        Files and bytes may be STL, STEP, OBJ, PLY, 3MF or GLB
        (:mod:`fixture_core.formats`).
    contacts : int or "auto"
        Number of contacts, at least 7. ``"auto"``: the smallest count from 7 to 12 whose
        quality reaches ``min_quality`` (or the best count); ``contacts_tried`` lists each.
    fixed : sequence
        Contacts fixed beforehand: face indices, ``{"face": f}``, ``{"point": [x, y, z]}``,
        or for STEP parts ``{"brep_face": k}`` / ``{"brep_faces": [...]}``
        (:mod:`fixture_core.brep`).
    forbidden : dict, optional
        See :func:`fixture_core.constraints.allowed_candidates`; STEP parts also take
        ``brep_faces`` (:mod:`fixture_core.brep`).
    min_distance : float
        Least distance between any two contacts (also across regions), in model units.
    alpha : float
        ICR quality ratio, in (0, 1).
    restarts : int
        Seeded starts before the kicks: a seed fixture (the best of 2,000 random subsets, or
        Algorithm 1 on every other start), then Algorithm 2. A start that raises is recorded
        in ``stats["failed_restarts"]`` (and a ``restart_failed`` warning); the others go on.
    kicks : int
        Rounds of iterated local search: one contact of the best run that is not stagnant
        replaced at random, Algorithm 2 again, kept if better; a new start when every run
        is stagnant (:mod:`fixture_core.anytime`). 0: the paper's plain multi-start.
    alternatives : int
        Distinct runners-up to return.
    seed : int
    method : {"exact", "paper"}
        Algorithm 2 variant.
    torque_scale : float, optional
        ``L``; default the largest distance from the reference point to the surface (a
        vertex of the contact mesh), so that every candidate lies within it.
    target_candidates : int
    max_edge : float, optional
        ``h`` of the contact mesh; overrides ``target_candidates``.
    upper_bound : bool
        Solve section 2.3's upper limit.
    min_quality : float
        Below this best quality the solver looks for the cause and warns
        (``nearly_symmetric``, ``constrained``, ``too_few_contacts`` or ``low_quality``).
    zones : {"paper", "proven"}
        ICR zones with fixed contacts: section 3.4's (checked at run time, the proven ones as
        the fallback) or the proven ones (see :mod:`fixture_core.regions`). ``icr.zones``
        says which were used.
    body : int, optional
        Solve this body of a file with several (index in ``part.body_table``, largest
        first): its faces keep their file indices, the other bodies' faces are forbidden,
        and the wrenches are about its own centre of mass (:mod:`fixture_core.bodies`).
    bodies : {"one", "rigid"}
        ``"one"`` refuses a file with several bodies (:class:`MultipleBodiesError`, listing
        them) unless ``body`` is given; ``"rigid"`` solves them as one rigid assembly.
    linear_deflection : float, optional
        STEP files: the tessellation tolerance, in the file's length unit (default 0.001
        times the part size; see :func:`fixture_core.step.read_step`).
    progress : callable, optional
        ``progress(phase, iteration, best_quality)``; returning True stops the solver with
        :class:`SolveCancelled`.
    time_budget_s : float, optional
        Wall-clock seconds for the whole solve. The search (starts, Algorithm 2, kicks) is
        then stopped by the deadline instead of by ``restarts`` and ``kicks``: it may stop
        before ``restarts`` starts (at least one always runs) and kicks on until the deadline,
        which is the budget minus an estimate of the ICRs', the upper limit's and the
        growth's cost, so that the whole solve fits. ``stats["budget"]`` says whether the
        deadline came and how many starts and kicks ran. A budgeted solve depends on the
        machine's speed: unlike a plain one, it is not reproducible from ``seed``. Loading
        and building the contact set are not cut: a budget shorter than them is overrun.
        The first solve in a fresh process also pays, inside its budget, for importing numba
        and loading the compiled search kernels from numba's cache (about 0.2 s quiet, 0.5 s
        at load 6; the compilation itself, a few seconds, once per checkout); the
        service's workers have them loaded ahead of work (forkserver), and a library user
        can do the same with one small solve before the timed ones.
    cache : MutableMapping, optional
        What this part and contact set computed before (the default torque scale and the
        upper limit), read and filled in place; key it by the part and
        :func:`fixture_core.partcache.contact_set_key` of the parameters. See
        :mod:`fixture_core.partcache` for why a reused limit stays correct.

    Notes
    -----
    Without a budget the defaults (4 starts, 400 kicks) take about 1 s on a 20,000-candidate
    part on the 2-core reference machine (BENCHMARKS.md), and the result is deterministic
    for a given ``seed``.

    Returns
    -------
    FixtureResult
    """
    fixed = flatten_fixed(fixed)
    params = validate_params(
        contacts=contacts, alpha=alpha, restarts=restarts, kicks=kicks, alternatives=alternatives,
        seed=seed, method=method, min_distance=min_distance, torque_scale=torque_scale,
        target_candidates=target_candidates, max_edge=max_edge, min_quality=min_quality,
        zones=zones, fixed=fixed, body=body, bodies=bodies, time_budget_s=time_budget_s,
    )
    auto = params["contacts"] == "auto"
    settings = Settings.from_params(params, contacts=7 if auto else params["contacts"],
                                    auto=auto, upper_bound=bool(upper_bound),
                                    tolerances=tolerances)
    clock = Clock()
    budget = params["time_budget_s"]
    if budget is not None:
        clock.budget = Budget(budget, clock._t0, cache)
    problem = stages.prepare(source, settings, fixed, forbidden, max_triangles,
                             Reporter(progress), clock, cache=cache,
                             linear_deflection=linear_deflection)
    twist = stages.feasibility(problem)
    if clock.budget is not None:
        clock.budget.plan(problem)
    runs7, failed, info = search(problem)
    optimize_iterations = info["optimize_iterations"]  # before the kicks
    improved = info["kicks_improved"]
    # Growth to n > 7 costs Qhull work per run: only the best runs (the starts a plain
    # solve makes; a budgeted search may make many more).
    keep = max(settings.restarts, settings.alternatives + 1)
    best_runs = sorted(runs7, key=lambda r: -r.opt.quality)[:keep]
    if auto:
        n, runs, tried = choose_count(problem, best_runs, failed)
    else:
        n = settings.contacts
        runs = stages.grow(problem, best_runs if n > 7 else runs7, n, failed)
        tried = [{"contacts": n, "quality": float(max(r.opt.quality for r in runs))}]
    chosen = stages.choose(runs, settings.alternatives)
    low = low_quality_warnings(problem, best_runs, n, chosen.history[-1])
    problem, chosen, found, rounds = outcome.regions(problem, chosen)
    fixture = outcome.fixture_of(problem, chosen.best)
    ub, ub_info = outcome.upper_limit(problem, chosen.best, fixture.quality, cache=cache)
    icr = outcome.icr_of(problem, found, chosen.best)
    stats = {
        "iterations": {
            "search": [r.init.iterations for r in runs7],
            "optimize": optimize_iterations,
            "search_restarts": [r.init.restarts for r in runs7],
            "search_alternatives": [r.init.alternatives for r in runs7],
            **({"kicks": info["kicks"], "kicks_improved": improved} if info["kicks"] else {}),
            "region_refinement_rounds": rounds,
        },
        "seconds": clock.total(),
        "method": settings.method,
        "restarts": settings.restarts,
        "kicks": settings.kicks,
        "seed": settings.seed,
        "candidates_allowed": int(len(problem.pool)),
        "fixed_snap_distance": [float(d) for d in problem.fx.snap_distance],
        "upper_bound": ub_info,
        "coarse_to_fine": bool(len(problem.pool) > 2 * SAMPLE),
        "quality_history": [float(q) for q in chosen.history],
        "failed_restarts": failed,
        "body": outcome.body_stats(problem),
        "budget": {"seconds": budget, "reached": info["reached"], "starts": info["starts"],
                   "kicks": info["kicks"],
                   "reserve_seconds": clock.budget.reserve if clock.budget else None},
    }
    warnings = solve_warnings(problem, found, failed, low)
    return outcome.assemble(problem, chosen, icr, ub, twist, warnings, stats, tried)
