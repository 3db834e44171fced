"""What follows the search of :func:`fixture_core.solve`: regions, upper limit, the result.

``regions`` (Algorithm 3, with its local refinement of the triangles around contacts whose
own triangle exceeds its zone) -> ``upper_limit`` (section 2.3, from the per-mesh cache when it
has the value) -> ``assemble`` (the :class:`FixtureResult`). Each takes the
:class:`~fixture_core.problem.Problem` of :mod:`fixture_core.stages` and the chosen fixture.
"""

from __future__ import annotations

import numpy as np

from .contacts import refine_around
from .icr import RegionBasis, icr_from
from .partcache import cached_upper, store_upper, surface_torque_box
from .problem import Chosen, Problem
from .quality import quality as exact_quality
from .regions import Regions
from .result import ICR, Contact, Fixture, FixtureResult, Frame
from .upper import quality_ceiling, upper_quality_bound

__all__ = ["REGION_REFINE_ROUNDS", "UPPER_STARTS", "assemble", "body_stats", "fixture_of",
           "icr_of", "regions", "upper_limit", "upper_of"]

#: SLSQP starts of the upper limit without a time budget (upper_quality_bound's default).
UPPER_STARTS = 6
#: Most rounds of splitting the triangles around contacts whose own triangle exceeds its zone.
REGION_REFINE_ROUNDS = 3


def regions(problem: Problem, chosen: Chosen):
    """Algorithm 3 on the best fixture, refining the contact mesh where a seed is too big.

    Contacts whose own triangle is larger than its zone get the triangles around them split
    (and every reported contact's, so that each stays a candidate: a split triangle's medial
    child has its centroid), then the regions are judged again. The contacts, and so every
    quality, stay exactly as they were.

    Returns
    -------
    problem : Problem
        On the final contact set.
    chosen : Chosen
        The same contacts, as rows of the final problem.
    regions : Regions
    rounds : int
        Refinement rounds done.
    """
    problem.report("regions", 0, chosen.history[-1])
    found = _regions_of(problem, chosen.best)
    rounds = 0
    # An explicit max_edge=inf asks for the input triangles themselves as the candidates.
    me = problem.settings.max_edge
    keep_input = me is not None and not np.isfinite(me)
    while len(found.to_refine) and rounds < REGION_REFINE_ROUNDS and not keep_input:
        keep = chosen.rows()
        keep = np.unique(keep[keep < problem.N])
        new_cs, origin = refine_around(problem.cs, np.union1d(found.to_refine, keep))
        child = _medial_children(problem.cs, new_cs, origin, keep, problem.part.size)
        chosen = chosen.remap(child, problem.N, len(new_cs))
        problem = problem.on(new_cs)
        found = _regions_of(problem, chosen.best)
        rounds += 1
    problem.clock.lap("regions")
    return problem, chosen, found, rounds


def upper_limit(problem: Problem, rows: np.ndarray, quality: float, cache=None):
    """Section 2.3's limit for 7 contacts: ``(value or None, stats dict or None)``.

    ``rows`` are the best fixture's rows of ``problem.W`` (the optimiser's start). With a
    ``cache`` (:mod:`fixture_core.partcache`) whose torque box contains this one, its value
    is reused (``stats["source"] == "cache"``); otherwise the limit is solved and stored.
    Under a time budget it was solved after the first start (:mod:`fixture_core.anytime`),
    from that start's optimum, and is taken from there.
    """
    if not problem.settings.upper_bound:
        return None, None
    if len(rows) != 7:
        return None, {"method": "not computed: section 2.3 states the limit for 7 contacts"}
    problem.report("upper_bound", 0, quality)
    budget = problem.clock.budget
    early = budget.upper if budget is not None else None
    u = early or upper_of(problem, rows, quality, cache,
                          budget.starts_for_upper() if budget else None)
    value = u["value"]
    if early is not None and value < quality and u["full"]:
        # Solved before the search ended: the final fixture is a feasible point above it.
        store_upper(cache, quality, u["lo"], u["hi"], u["method"], u["starts"], u["ceiling"])
    # The fixture is itself a feasible point of section 2.3's problem and one of the
    # starts, so the optimiser's value is below its quality only by rounding, or by a
    # bug (or, under a budget, because the search went on after the limit was solved);
    # either way the maximum is at least the quality. stats say when it happened.
    info = {"method": u["method"], "starts": u["starts"], "value": value,
            "raised_to_quality": bool(value < quality), "ceiling": u["ceiling"],
            "torque_box": {"min": _list(u["lo"]), "max": _list(u["hi"])},
            "source": u["source"],
            "torque_box_of": "candidates" if cache is None else "allowed surface",
            **({"solved": "after the first start (time budget)"} if early else {})}
    problem.clock.lap("upper_bound")
    return max(value, quality), info


def upper_of(problem: Problem, rows: np.ndarray, quality: float, cache=None,
             starts: int | None = None) -> dict:
    """Section 2.3's limit from the fixture ``rows`` (of quality ``quality``), or the cache's.

    Returns
    -------
    dict
        ``value``, ``method``, ``starts``, ``source`` ("computed" or "cache"), ``ceiling``
        and the torque box ``lo``, ``hi`` (3,) it was solved over; stored in ``cache``.
    """
    torques = problem.W[problem.usable, 3:]
    lo, hi = torques.min(0), torques.max(0)
    if cache is not None:
        # The box of every point of the allowed surface: the same for every search, and a
        # relaxation of the candidates' box (mod:`fixture_core.partcache`).
        cs = problem.cs
        slo, shi = surface_torque_box(cs.vertices, cs.faces, cs.normals, problem.pool,
                                      problem.W[problem.fixed_rows, 3:], problem.center,
                                      problem.L)
        lo, hi = np.minimum(lo, slo), np.maximum(hi, shi)
    ceiling = quality_ceiling(lo, hi)
    hit = cached_upper(cache, lo, hi)
    if hit is not None:
        # A relaxation of this solve's problem (its box contains this one): its value is a
        # limit here too. This fixture is a feasible point, hence the max with its quality.
        value, method, n, source = float(hit["value"]), hit["method"], hit["starts"], "cache"
    else:
        u = upper_quality_bound(lo, hi, start=problem.W[rows], seed=problem.settings.seed,
                                tolerances=problem.settings.tolerances,
                                **({"starts": starts} if starts else {}))
        value, method, n, source = u.value, u.method, u.starts, "computed"
    # A limit from fewer starts than the default (a short time budget) is a weaker estimate:
    # it is not kept for the solves that follow.
    full = hit is not None or not starts or starts >= UPPER_STARTS
    if full and (hit is None or value < quality):
        keep_lo, keep_hi = (lo, hi) if hit is None else (  # keep the cached box: it contains this one
            hit["torque_box"]["min"], hit["torque_box"]["max"])
        store_upper(cache, max(value, quality), keep_lo, keep_hi, method, n,
                    ceiling if hit is None else hit.get("ceiling"))
    return {"value": value, "method": method, "starts": n, "source": source,
            "ceiling": ceiling, "lo": lo, "hi": hi, "full": full}


def fixture_of(problem: Problem, idx) -> Fixture:
    """The :class:`Fixture` of rows ``idx``, its quality recomputed from the contacts."""
    cs, fx, N, part = problem.cs, problem.fx, problem.N, problem.part
    items = []
    for row in np.asarray(idx):
        if row >= N:
            j = row - N
            face = int(fx.faces[j])
            items.append(Contact(int(fx.candidates[j]), face, tuple(fx.points[j]),
                                 tuple(fx.normals[j]), True, part.brep_of([face])[0]))
        else:
            face = int(cs.source_face[row])
            items.append(Contact(int(row), face, tuple(cs.points[row]),
                                 tuple(cs.normals[row]), False, part.brep_of([face])[0]))
    q, ok = exact_quality(problem.W[np.asarray(idx)], problem.settings.tolerances)
    return Fixture(tuple(items), float(q), bool(ok))


def icr_of(problem: Problem, found: Regions, rows=None) -> ICR:
    """The result's :class:`ICR` from Algorithm 3's regions (:func:`fixture_core.icr.icr_from`).

    ``rows`` are the fixture's rows of ``problem.W`` (for each region's ``max_move`` from its
    contact point); without them each movable contact is taken at its region's seed centroid,
    which is where a candidate contact is.
    """
    if rows is None:
        seeds = [int(m[0]) if m is not None else -1 for m in found.members]
        rows = np.asarray([s if s >= 0 else problem.N for s in seeds], np.int64)
    return icr_from(found, RegionBasis.of_rows(problem, rows))


def assemble(problem: Problem, chosen: Chosen, icr: ICR, upper, twist: dict, warnings,
             stats: dict, contacts_tried=()) -> FixtureResult:
    """The :class:`FixtureResult` on the problem's (final) contact set."""
    cs, part = problem.cs, problem.part
    choice = problem.choice
    watertight = part.watertight if choice is None else choice.watertight
    frame = Frame(tuple(problem.center), float(problem.L), problem.N, cs.max_edge,
                  "center_of_mass" if watertight else "surface_centroid", part.units)
    return FixtureResult(
        fixture_of(problem, chosen.best), fixture_of(problem, chosen.initial),
        tuple(fixture_of(problem, a) for a in chosen.alternatives), icr, upper, frame,
        tuple(warnings), stats, twist, part, cs, tuple(contacts_tried),
        RegionBasis.of_rows(problem, chosen.best))


def body_stats(problem: Problem) -> dict:
    """``stats["body"]``: how many bodies the file has, the mode, and the one solved."""
    part, choice = problem.part, problem.choice
    return {"bodies": part.bodies, "mode": problem.settings.bodies,
            "index": choice.index if choice is not None else 0 if part.bodies == 1 else None}


def _regions_of(problem: Problem, contacts: np.ndarray) -> Regions:
    return RegionBasis.of_rows(problem, contacts).regions(problem.settings.alpha)


def _medial_children(cs, new_cs, origin, keep, size) -> dict:
    """For each candidate ``keep`` of ``cs`` that was split, its child with the same centroid."""
    out = {}
    order = np.argsort(origin, kind="stable")
    starts_ = np.searchsorted(origin[order], keep)
    ends = np.searchsorted(origin[order], keep, side="right")
    for c, a, b in zip(keep.tolist(), starts_, ends, strict=True):
        kids = order[a:b]
        d = np.linalg.norm(new_cs.points[kids] - cs.points[c], axis=1)
        best = int(np.argmin(d))
        if d[best] > 1e-9 * size:  # a marked triangle is always split 1 -> 4
            raise AssertionError(f"candidate {c} lost its centroid in refinement ({d[best]:.3g})")
        out[c] = int(kids[best])
    return out


def _list(a):
    return [float(x) for x in np.asarray(a).ravel()]
