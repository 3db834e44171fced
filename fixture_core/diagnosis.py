"""Why a fixture is weak, ``contacts="auto"``, and the warnings of a solve.

When the best quality is below ``min_quality`` the solver looks for the cause, cheapest
first:

- ``nearly_symmetric``: the whole surface barely resists some twist (relative strength of
  the weakest twist, :func:`fixture_core.feasibility.weakest_twist`, below
  :data:`SYMMETRIC_RELATIVE`), as for a sphere or a cylinder. No number of contacts helps,
  so nothing else is tried.
- ``constrained``: a short solve (:data:`SHORT_RESTARTS` starts, no kicks) without the
  user's fixed contacts or forbidden regions reaches ``min_quality`` and at least
  :data:`FAR_BETTER` times the quality; each kind of constraint is then dropped alone to name
  the ones that matter.
- ``too_few_contacts``: the solve's own optima grown to ``n + 1`` and ``n + 2`` contacts
  reach ``min_quality`` (a thin plate: seven frictionless contacts are too few for it).

The side solves use less effort than the solve itself, so a cause is only named when even a
cheaper solve shows it.
"""

from __future__ import annotations

from dataclasses import replace

from .errors import FixtureError, SolveCancelled
from .feasibility import weakest_twist
from .notices import FixtureWarning, warning
from .params import AUTO_CONTACTS, MAX_CONTACTS
from .problem import Clock, Problem
from .regions import PAPER_ZONES_FALLBACK
from .stages import grow, starts

__all__ = ["AUTO_CONTACTS", "FAR_BETTER", "SHORT_RESTARTS", "SYMMETRIC_RELATIVE",
           "choose_count", "low_quality_warnings", "solve_warnings"]

#: Below this relative strength of the weakest twist over the whole surface, the part is
#: nearly symmetric. Measured: a faceted sphere 0.036, a 48-sided cylinder 0.031; a
#: 100 x 100 x 0.5 plate 0.22, an octagonal prism 0.17, a 3 x 2 x 1 box 0.34.
SYMMETRIC_RELATIVE = 0.1
#: A side solve without constraints must beat the quality by this factor to name them.
FAR_BETTER = 2.0
#: Starts of each side solve (no kicks).
SHORT_RESTARTS = 2


def best_quality(runs) -> float:
    return max(run.opt.quality for run in runs)


def choose_count(problem: Problem, runs: list, failed: list | None = None):
    """``contacts="auto"``: the smallest count in :data:`AUTO_CONTACTS` reaching min_quality.

    The 7-contact ``runs`` are grown to each count in turn (as ``contacts=n`` would grow
    them, so the answer is the same as asking for that count). When no count reaches
    ``min_quality`` the best one is kept, the smaller on a tie.

    Returns
    -------
    n : int
    runs : list of Run
        Grown to ``n``.
    tried : list of dict
        ``{"contacts": n, "quality": q}`` for every count tried, in order.
    """
    s = problem.settings
    tried, best = [], None
    for n in AUTO_CONTACTS:
        grown = grow(problem, runs, n, failed)
        q = best_quality(grown)
        tried.append({"contacts": n, "quality": float(q)})
        if best is None or q > best[1] * (1 + s.tolerances.improve):
            best = (n, q, grown)
        if q >= s.min_quality:
            break
    return best[0], best[2], tried


def _short_solve(problem: Problem, n: int, **relax) -> float:
    """Best quality of a cheap solve of the problem with ``relax`` applied (0 if none)."""
    side = problem.relaxed(report=problem.report.quiet("diagnose"), clock=Clock(),
                           restarts=SHORT_RESTARTS, kicks=0, contacts=n, **relax)
    if len(side.pool) < n - side.k:
        return 0.0
    try:
        runs, _ = starts(side)
        return best_quality(grow(side, runs, n))
    except SolveCancelled:
        raise
    except FixtureError:
        return 0.0


def _constraint_groups(problem: Problem) -> list:
    groups = []
    if problem.k:
        groups.append(("fixed", {"fixed": True}))
    for kind in ("faces", "boxes", "spheres", "cones"):
        if (problem.forbidden or {}).get(kind):
            groups.append((f"forbidden.{kind}", {"forbidden": (kind,)}))
    return groups


def _constrained(problem: Problem, n: int, q: float) -> FixtureWarning | None:
    groups = _constraint_groups(problem)
    if not groups:
        return None
    floor = max(FAR_BETTER * q, problem.settings.min_quality)
    drop_all = {"fixed": any("fixed" in g[1] for g in groups),
                "forbidden": tuple(k for _, g in groups for k in g.get("forbidden", ()))}
    q_free = _short_solve(problem, n, **drop_all)
    if q_free < floor:
        return None
    named, q_named = [g[0] for g in groups], q_free
    if len(groups) > 1:
        alone = [(name, _short_solve(problem, n, **relax)) for name, relax in groups]
        hits = [(name, qa) for name, qa in alone if qa >= floor]
        if hits:
            named, q_named = [h[0] for h in hits], max(h[1] for h in hits)
    what = ", ".join(_describe(problem, name) for name in named)
    return warning(
        "constrained",
        f"the best quality {q:.4g} is below min_quality {problem.settings.min_quality:.4g} "
        f"because of the constraints: without {what} the same solve gives Q = {q_named:.3g}",
        constraints=named, quality=float(q_named), constrained_quality=float(q),
    )


def _describe(problem: Problem, name: str) -> str:
    if name == "fixed":
        faces = [int(f) for f in problem.fx.faces]
        return f"the {problem.k} fixed contacts (faces {faces})"
    kind = name.split(".", 1)[1]
    return f"the forbidden {kind} ({len(problem.forbidden[kind])})"


def _too_few(problem: Problem, runs7: list, n: int, q: float) -> FixtureWarning | None:
    s = problem.settings
    side = replace(problem, report=problem.report.quiet("diagnose"), clock=Clock())
    tried = []
    for m in (n + 1, n + 2):
        if m > MAX_CONTACTS:
            break
        try:
            qm = best_quality(grow(side, runs7, m))
        except SolveCancelled:
            raise
        except Exception:  # noqa: BLE001 - no grown fixture: no evidence for this count
            qm = 0.0
        tried.append({"contacts": m, "quality": float(qm)})
        if qm >= s.min_quality:
            return warning(
                "too_few_contacts",
                f"the best quality {q:.4g} with {n} contacts is below min_quality "
                f"{s.min_quality:.4g}: {n} frictionless contacts are too few for this part; "
                f"{m} contacts give Q = {qm:.3g} (use contacts={m}, or contacts=\"auto\")",
                contacts=m, quality=float(qm), tried=tried,
            )
    return None


def low_quality_warnings(problem: Problem, runs7: list, n: int, q: float) -> list:
    """The causes of a quality ``q`` below min_quality (see the module docstring)."""
    s = problem.settings
    if q >= s.min_quality:
        return []
    cs = problem.cs
    _, strength, relative = weakest_twist(problem.Wc[cs.offerable])
    if relative < SYMMETRIC_RELATIVE:
        problem.clock.lap("diagnose")
        return [warning(
            "nearly_symmetric",
            f"nearly symmetric: the best quality {q:.4g} is below min_quality "
            f"{s.min_quality:.4g}; the part's surface barely resists one twist (strength "
            f"{strength:.3g}, {relative:.3g} of the strongest), so this fixture holds it only "
            f"through small deviations of the surface (e.g. tessellation facets)",
            quality=float(q), relative_strength=float(relative),
        )]
    out = [w for w in (_constrained(problem, n, q), _too_few(problem, runs7, n, q)) if w]
    if not out:
        out.append(warning(
            "low_quality",
            f"the best quality {q:.4g} is below min_quality {s.min_quality:.4g}; neither "
            f"more contacts (up to {n + 2}) nor dropping the constraints raised it past that",
            quality=float(q),
        ))
    problem.clock.lap("diagnose")
    return out


def solve_warnings(problem: Problem, found, failed: list, low: list) -> list:
    """Every warning of a solve: the part's, the bodies', Algorithm 3's (``found``:
    :class:`~fixture_core.regions.Regions`), ``low``, fixed snaps, failed restarts."""
    part, choice = problem.part, problem.choice
    # The load warning about several bodies is replaced by what the solve did with them.
    out = [w for w in part.warnings if w.code != "multiple_bodies"]
    if choice is not None:
        out.append(warning(
            "body_selected",
            f"body {choice.index} of the file's {choice.count} bodies was solved: the other "
            f"bodies' faces are forbidden, and the wrenches are about this body's centre of mass",
            body=int(choice.index), bodies=int(choice.count)))
    elif part.bodies > 1:
        out.append(warning("rigid_assembly", f"the file's {part.bodies} bodies were fixtured "
                                             f"as one rigid assembly (bodies='rigid')",
                           bodies=int(part.bodies)))
    for text in found.warnings:
        code = "paper_zones_fallback" if text == PAPER_ZONES_FALLBACK else "seeds_trimmed"
        out.append(warning(code, text))
    out += list(low)
    partial = [j for j, m in enumerate(found.members)
               if m is not None and not found.seed_in_zone[j]]
    if partial:
        out.append(warning(
            "partial_seed_region",
            f"regions of contacts {partial}: the contact's own triangle is larger than its "
            f"zone, so on that triangle only the contact point itself is guaranteed (the other "
            f"listed triangles are guaranteed everywhere); a finer contact mesh "
            f"(target_candidates above {problem.settings.target_candidates}, or max_edge) or "
            f"a smaller alpha gives regions a locator can be placed in",
            contacts=partial,
        ))
    for j, d in enumerate(problem.fx.snap_distance):
        if d > 0:
            face = int(problem.fx.faces[j])
            out.append(warning("fixed_snapped",
                               f"fixed[{j}] was snapped {d:.6g} to the surface (face {face})",
                               fixed=j, distance=float(d), face=face))
    for f in failed:
        out.append(warning("restart_failed",
                           f"restart {f['restart']} failed and was skipped: {f['error']}",
                           **f))
    return out
