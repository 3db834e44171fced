"""One entry point: :func:`solve` runs the whole pipeline on a part.

Contact set -> infeasibility certificate -> ``restarts`` x (Algorithm 1 -> Algorithm 2
[-> growth to n contacts]) -> ICRs of the best fixture (Algorithm 3) -> upper limit.
"""

from __future__ import annotations

import time

import numpy as np

from .bodies import bodies_warning, select_body
from .constraints import allowed_candidates, refine_for_forbidden, resolve_fixed
from .contacts import build_contact_set, refine_around
from .errors import InvalidParameterError, NoFormClosureError, SolveCancelled
from .feasibility import infeasibility_certificate, weakest_twist
from .optimize import (
    iterated_local_search,
    optimize_exact,
    optimize_hull,
    optimize_paper,
)
from .params import MAX_CONTACTS, validate_params
from .part import load_part
from .quality import quality as exact_quality
from .regions import contact_regions
from .result import ICR, Contact, Fixture, FixtureResult, Frame, Region
from .search import initial_fixture
from .tolerances import DEFAULT_TOLERANCES, Tolerances
from .upper import quality_ceiling, upper_quality_bound
from .wrench import TriangleWrenches, default_torque_scale, twist_of_singular_vector, wrenches

__all__ = ["solve", "validate_params", "MAX_CONTACTS"]

#: Most rounds of splitting the triangles around contacts whose own triangle exceeds its zone.
REGION_REFINE_ROUNDS = 3
#: Above twice this many allowed candidates, each start first works on a random sample.
COARSE_CANDIDATES = 50_000
_OPTIMIZERS = {"exact": optimize_exact, "paper": optimize_paper}


class _Clock:
    def __init__(self):
        self.seconds = {}
        self._t0 = time.perf_counter()
        self._last = self._t0

    def lap(self, phase):
        now = time.perf_counter()
        self.seconds[phase] = self.seconds.get(phase, 0.0) + now - self._last
        self._last = now

    def total(self):
        self.seconds["total"] = time.perf_counter() - self._t0
        return self.seconds


def solve(
    source,
    *,
    contacts: int = 7,
    fixed=(),
    forbidden: dict | None = None,
    min_distance: float = 0.0,
    alpha: float = 0.75,
    restarts: int = 5,
    kicks: int = 20,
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
) -> FixtureResult:
    """Find a high-quality form-closure fixture of a part and its ICRs.

    Parameters
    ----------
    source : bytes, path, trimesh.Trimesh or Part
    contacts : int
        Number of contacts, at least 7.
    fixed : sequence
        Contacts fixed beforehand: face indices, ``{"face": f}`` or ``{"point": [x, y, z]}``.
    forbidden : dict, optional
        See :func:`fixture_core.constraints.allowed_candidates`.
    min_distance : float
        Least distance between any two contacts (also across regions), in model units.
    alpha : float
        ICR quality ratio, in (0, 1).
    restarts : int
        Independent seeded starts of Algorithms 1-2.
    kicks : int
        Rounds of iterated local search on the best start: two contacts replaced at random,
        Algorithm 2 again, kept if better (0: the paper's plain multi-start).
    alternatives : int
        Distinct runners-up to return.
    seed : int
    method : {"exact", "paper"}
        Algorithm 2 variant.
    torque_scale : float, optional
        ``L``; default the largest distance from the centre of mass to a candidate.
    target_candidates : int
    max_edge : float, optional
        ``h`` of the contact mesh; overrides ``target_candidates``.
    upper_bound : bool
        Solve section 2.3's upper limit.
    min_quality : float
        Below this best quality the part is reported as nearly symmetric.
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
    progress : callable, optional
        ``progress(phase, iteration, best_quality)``; returning True stops the solver with
        :class:`SolveCancelled`.

    Returns
    -------
    FixtureResult
    """
    params = validate_params(
        contacts=contacts, alpha=alpha, restarts=restarts, kicks=kicks, alternatives=alternatives,
        seed=seed,
        method=method, min_distance=min_distance, torque_scale=torque_scale,
        target_candidates=target_candidates, max_edge=max_edge, min_quality=min_quality,
        zones=zones, fixed=fixed or (), body=body, bodies=bodies,
    )
    clock = _Clock()
    best_so_far = [None]

    def report(phase, iteration, q=None):
        if q is not None and (best_so_far[0] is None or q > best_so_far[0]):
            best_so_far[0] = q
        if progress is not None and progress(phase, iteration, best_so_far[0]):
            raise SolveCancelled(f"stopped by request during {phase}")
        return False

    report("load", 0)
    part = load_part(source, tolerances, max_triangles)
    choice = select_body(part, params["body"], params["bodies"])
    body_faces = None if choice is None else choice.keep
    clock.lap("load")
    report("contact_set", 0)
    cs = build_contact_set(part, params["max_edge"], params["target_candidates"], tolerances)
    if params["max_edge"] is None or np.isfinite(params["max_edge"]):
        # Triangles across a forbidden box or sphere are split, so contacts can come close.
        cs = refine_for_forbidden(cs, part, forbidden, tolerances)
    center = part.center_of_mass if choice is None else choice.center_of_mass
    mine = cs.points if body_faces is None else cs.points[body_faces[cs.source_face]]
    L = params["torque_scale"] or default_torque_scale(mine, center)
    Wc, allowed, fx, W = _rows(cs, part, fixed, forbidden, center, L, tolerances, body_faces)
    if body_faces is not None and not body_faces[fx.faces].all():
        elsewhere = sorted(int(f) for f in fx.faces if not body_faces[int(f)])
        raise InvalidParameterError(
            f"fixed contacts on faces {elsewhere} of another body than body={choice.index}",
            parameter="fixed", faces=elsewhere)
    forbidden_faces = set((forbidden or {}).get("faces") or [])
    clash = sorted(int(f) for f in fx.faces if int(f) in forbidden_faces)
    if clash:
        raise InvalidParameterError(
            f"fixed contacts on forbidden faces {clash}", parameter="fixed", faces=clash
        )
    gaps = np.linalg.norm(fx.points[:, None] - fx.points[None], axis=2)
    gaps[np.eye(len(fx), dtype=bool)] = np.inf
    if len(fx) > 1 and gaps.min() < params["min_distance"]:
        i, j = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
        raise InvalidParameterError(
            f"fixed contacts {int(min(i, j))} and {int(max(i, j))} are {gaps[i, j]:.6g} apart, "
            f"less than min_distance {params['min_distance']:.6g}", parameter="fixed")
    N, k, n = len(cs), len(fx), params["contacts"]
    P = np.vstack([cs.points, fx.points]) if k else cs.points
    pool = np.flatnonzero(allowed)
    fixed_rows = N + np.arange(k)
    clock.lap("contact_set")

    report("feasibility", 0)
    usable = np.r_[pool, fixed_rows]
    if len(pool) < n - k:
        raise NoFormClosureError(
            f"no form-closure fixture exists: only {len(pool)} candidates are allowed for "
            f"{n - k} free contacts", kind="too_few_candidates", allowed=int(len(pool)),
        )
    cert = infeasibility_certificate(W[usable], tolerances)
    t_vec, strength, relative = weakest_twist(W[usable])
    twist = twist_of_singular_vector(t_vec, center, L)
    twist.update(strength=strength, relative_strength=relative)
    if cert is not None:
        what = ("the allowed wrenches leave a free twist (a body of revolution, or every "
                "allowed face parallel to an axis)" if cert.kind == "free_twist" else
                "a hyperplane through the origin has every allowed wrench on one side")
        raise NoFormClosureError(
            f"no form-closure fixture exists: {what}",
            certificate=cert.vector,
            kind=cert.kind,
            margin=cert.margin,
            twist=twist_of_singular_vector(cert.vector, center, L),
        )
    clock.lap("feasibility")

    optimizer = _OPTIMIZERS[params["method"]]
    runs = []
    iters = {"search": [], "optimize": [], "search_restarts": [], "search_alternatives": []}
    for r in range(params["restarts"]):
        rng = np.random.default_rng([params["seed"], r])
        # Coarse to fine on large candidate sets: Algorithms 1 and 2 on a random sample, then
        # Algorithm 2 again on samples four times larger, ending on every candidate. The end
        # point is still a local optimum over all single swaps of the full set; most steps
        # just cost less.
        levels = _levels(pool, rng)
        try:
            init = initial_fixture(
                W, levels[0], fixed_rows, rng, P, params["min_distance"], tolerances=tolerances,
                progress=lambda ph, it, q: report(ph, it),
            )
        except NoFormClosureError:
            if len(levels) == 1:
                raise
            init = initial_fixture(
                W, pool, fixed_rows, rng, P, params["min_distance"], tolerances=tolerances,
                progress=lambda ph, it, q: report(ph, it),
            )
        clock.lap("search")
        movable = init.contacts < N
        opt = None
        for level in levels:
            step = optimizer(
                W, init.contacts if opt is None else opt.contacts, movable, level, P,
                params["min_distance"], tolerances=tolerances,
                progress=lambda ph, it, q: report(ph, it, q),
            )
            if opt is not None:
                step = type(step)(step.contacts, step.quality, opt.history + step.history[1:],
                                  opt.evaluated + step.evaluated)
            opt = step
        report("optimize", opt.iterations, opt.quality)
        clock.lap("optimize")
        runs.append((init, opt))
        iters["search"].append(init.iterations)
        iters["search_restarts"].append(init.restarts)
        iters["search_alternatives"].append(init.alternatives)
        iters["optimize"].append(opt.iterations)

    order = sorted(range(len(runs)), key=lambda i: -runs[i][1].quality)
    if params["kicks"]:
        # Iterated local search on the best start, on the coarsest sample for large sets and
        # then once more over every candidate.
        rng = np.random.default_rng([params["seed"], params["restarts"], 1])
        levels = _levels(pool, rng)
        b_init, b_opt = runs[order[0]]
        movable = b_init.contacts < N
        kicked, improved = iterated_local_search(
            optimizer, W, b_opt, movable, levels[0], P, rng, params["kicks"],
            params["min_distance"], tolerances=tolerances,
            progress=lambda ph, it, q: report(ph, it, q),
        )
        if len(levels) > 1 and improved:
            fine = optimizer(W, kicked.contacts, movable, pool, P, params["min_distance"],
                             tolerances=tolerances, progress=lambda ph, it, q: report(ph, it, q))
            kicked = type(fine)(fine.contacts, fine.quality, kicked.history + fine.history[1:],
                                kicked.evaluated + fine.evaluated)
        runs[order[0]] = (b_init, kicked)
        iters["kicks"] = params["kicks"]
        iters["kicks_improved"] = improved
        clock.lap("optimize")
    if n > 7:
        grown = []
        for init, opt in runs:
            opt = optimize_hull(
                W, opt.contacts, init.contacts < N, pool, P, n, params["min_distance"],
                tolerances=tolerances, progress=lambda ph, it, q: report(ph, it, q),
            )
            grown.append((init, opt))
        runs = grown
        clock.lap("optimize")
    order = sorted(range(len(runs)), key=lambda i: -runs[i][1].quality)
    best_init, best = runs[order[0]]

    def fixture_of(idx):
        items = []
        for row in np.asarray(idx):
            if row >= N:
                j = row - N
                items.append(Contact(int(fx.candidates[j]), int(fx.faces[j]),
                                     tuple(fx.points[j]), tuple(fx.normals[j]), True))
            else:
                items.append(Contact(int(row), int(cs.source_face[row]), tuple(cs.points[row]),
                                     tuple(cs.normals[row]), False))
        # Recomputed from the returned contacts, so the reported quality is the real one.
        q, ok = exact_quality(W[idx], tolerances)
        return Fixture(tuple(items), float(q), bool(ok))

    best_idx, init_idx = best.contacts.copy(), best_init.contacts.copy()
    seen = {tuple(sorted(best_idx.tolist()))}
    alt_idx = []
    for i in order[1:]:
        key = tuple(sorted(runs[i][1].contacts.tolist()))
        if key in seen or len(alt_idx) >= params["alternatives"]:
            continue
        seen.add(key)
        alt_idx.append(runs[i][1].contacts.copy())

    report("regions", 0, best.quality)

    def regions_of(contacts):
        movable = contacts < N
        return contact_regions(
            Wc, W[contacts], movable, np.where(movable, contacts, -1), allowed, cs.adjacency,
            params["alpha"], cs.points, params["min_distance"], params["zones"], tolerances,
            TriangleWrenches(cs.vertices, cs.faces, cs.normals, center, L),
            np.vstack([cs.points, fx.points])[contacts],
        )

    regions = regions_of(best_idx)
    refined_rounds = 0
    # An explicit max_edge=inf asks for the input triangles themselves as the candidates.
    keep_input = params["max_edge"] is not None and not np.isfinite(params["max_edge"])
    while len(regions.to_refine) and refined_rounds < REGION_REFINE_ROUNDS and not keep_input:
        # Contacts whose own triangle is larger than its zone: split the triangles around
        # them (and every reported contact's, so that each stays a candidate: a split
        # triangle's medial child has its centroid), then judge the regions again. The
        # contacts, and so every quality, stay exactly as they were.
        keep = np.concatenate([best_idx, init_idx, *alt_idx])
        keep = np.unique(keep[keep < N])
        new_cs, origin = refine_around(cs, np.union1d(regions.to_refine, keep))
        child = _medial_children(cs, new_cs, origin, keep, part.size)
        old_n, N = N, len(new_cs)

        best_idx = _remap(best_idx, child, old_n, N)
        init_idx = _remap(init_idx, child, old_n, N)
        alt_idx = [_remap(a, child, old_n, N) for a in alt_idx]
        cs = new_cs
        Wc, allowed, fx, W = _rows(cs, part, fixed, forbidden, center, L, tolerances, body_faces)
        pool = np.flatnonzero(allowed)
        fixed_rows = N + np.arange(k)
        usable = np.r_[pool, fixed_rows]
        regions = regions_of(best_idx)
        refined_rounds += 1
    iters["region_refinement_rounds"] = refined_rounds

    fixture = fixture_of(best_idx)
    initial = fixture_of(init_idx)
    alts = [fixture_of(a) for a in alt_idx]
    region_items = []
    for j, members in enumerate(regions.members):
        if members is None:
            continue
        members = np.asarray(members)
        seed_whole = bool(regions.seed_whole[j])
        faces = np.unique(cs.source_face[members])
        # A face is whole when every candidate of it is a member whose whole triangle is in
        # the zone: a locator may then go anywhere on it.
        whole = members if seed_whole else members[1:]
        total = np.bincount(cs.source_face, minlength=part.file_triangles)[faces]
        inside = np.bincount(cs.source_face[whole], minlength=part.file_triangles)[faces]
        region_items.append(Region(j, members, faces, faces[inside == total], seed_whole))
    icr = ICR(regions.alpha, regions.min_quality, tuple(region_items), regions.fixture_count,
              regions.zones)
    clock.lap("regions")

    ub, ub_info = None, None
    if upper_bound and n == 7:
        report("upper_bound", 0, fixture.quality)
        torques = W[usable, 3:]
        u = upper_quality_bound(torques.min(0), torques.max(0), start=W[best_idx],
                                seed=params["seed"], tolerances=tolerances)
        # The fixture is itself a feasible point of section 2.3's problem and one of the
        # starts, so the optimiser's value is below its quality only by rounding, or by a
        # bug; either way the maximum is at least the quality. stats say when it happened.
        ub = max(u.value, fixture.quality)
        ub_info = {"method": u.method, "starts": u.starts, "value": u.value,
                   "raised_to_quality": bool(u.value < fixture.quality),
                   "ceiling": quality_ceiling(torques.min(0), torques.max(0)),
                   "torque_box": {"min": _list(torques.min(0)), "max": _list(torques.max(0))}}
        clock.lap("upper_bound")
    elif upper_bound:
        ub_info = {"method": "not computed: section 2.3 states the limit for 7 contacts"}

    warnings = [w for w in part.warnings if w != bodies_warning(part.bodies)]
    if choice is not None:
        warnings.append(
            f"body {choice.index} of the file's {choice.count} bodies was solved: the other "
            f"bodies' faces are forbidden, and the wrenches are about this body's centre of mass")
    elif part.bodies > 1:
        warnings.append(f"the file's {part.bodies} bodies were fixtured as one rigid assembly "
                        f"(bodies='rigid')")
    warnings.extend(regions.warnings)
    if fixture.quality < params["min_quality"]:
        warnings.append(
            f"nearly symmetric: the best quality {fixture.quality:.4g} is below min_quality "
            f"{params['min_quality']:.4g}; the part resists a {twist['kind']} worst "
            f"(strength {strength:.3g}), so this fixture holds it only through small "
            f"deviations of the surface (e.g. tessellation facets)"
        )
    partial = [r.contact for r in region_items if not regions.seed_in_zone[r.contact]]
    if partial:
        warnings.append(
            f"regions of contacts {partial}: the contact's own triangle is larger than its "
            f"zone, so on that triangle only the contact point itself is guaranteed (the other "
            f"listed triangles are guaranteed everywhere); a finer contact mesh "
            f"(target_candidates above {params['target_candidates']}, or max_edge) or a "
            f"smaller alpha gives regions a locator can be placed in"
        )
    for j, d in enumerate(fx.snap_distance):
        if d > 0:
            warnings.append(f"fixed[{j}] was snapped {d:.6g} to the surface (face {int(fx.faces[j])})")
    stats = {
        "iterations": iters,
        "seconds": clock.total(),
        "method": params["method"],
        "restarts": params["restarts"],
        "kicks": params["kicks"],
        "seed": params["seed"],
        "candidates_allowed": int(len(pool)),
        "fixed_snap_distance": _list(fx.snap_distance),
        "upper_bound": ub_info,
        "coarse_to_fine": bool(len(pool) > 2 * COARSE_CANDIDATES),
        "quality_history": [float(q) for q in best.history],
        "body": {"bodies": part.bodies, "mode": params["bodies"],
                 "index": choice.index if choice is not None else 0 if part.bodies == 1 else None},
    }
    frame = Frame(tuple(center), float(L), N, cs.max_edge,
                  "center_of_mass" if (part.watertight if choice is None else choice.watertight)
                  else "surface_centroid")
    return FixtureResult(fixture, initial, tuple(alts), icr, ub, frame, tuple(warnings), stats,
                         twist, part, cs)


def _rows(cs, part, fixed, forbidden, center, L, tolerances, keep=None):
    """What the search works on, for one contact set.

    Returns the candidates' wrenches ``Wc`` (N, 6), which candidates may be used (N,) bool,
    the resolved fixed contacts, and ``W`` (N + k, 6): the candidates' rows, then the fixed
    contacts' (row ``N + j`` is fixed contact ``j``). ``keep`` (file triangles, bool) is the
    chosen body's faces: candidates elsewhere are not allowed.
    """
    Wc = wrenches(cs.points, cs.normals, center, L)
    allowed = allowed_candidates(cs, part, forbidden, tolerances)
    if keep is not None:
        allowed &= keep[cs.source_face]
    fx = resolve_fixed(fixed or (), part, cs, tolerances)
    W = np.vstack([Wc, wrenches(fx.points, fx.normals, center, L)]) if len(fx) else Wc
    return Wc, allowed, fx, W


def _medial_children(cs, new_cs, origin, keep, size) -> dict:
    """For each candidate ``keep`` of ``cs`` that was split, its child with the same centroid."""
    out = {}
    order = np.argsort(origin, kind="stable")
    starts = np.searchsorted(origin[order], keep)
    ends = np.searchsorted(origin[order], keep, side="right")
    for c, a, b in zip(keep.tolist(), starts, ends, strict=True):
        kids = order[a:b]
        d = np.linalg.norm(new_cs.points[kids] - cs.points[c], axis=1)
        best = int(np.argmin(d))
        if d[best] > 1e-9 * size:  # a marked triangle is always split 1 -> 4
            raise AssertionError(f"candidate {c} lost its centroid in refinement ({d[best]:.3g})")
        out[c] = int(kids[best])
    return out


def _remap(idx: np.ndarray, child: dict, old_n: int, new_n: int) -> np.ndarray:
    """Contact rows after a refinement: candidates to their medial children, fixed rows shifted."""
    idx = np.asarray(idx, np.int64)
    out = idx - old_n + new_n
    movable = idx < old_n
    out[movable] = [child[int(i)] for i in idx[movable]]
    return out


def _levels(pool: np.ndarray, rng: np.random.Generator) -> list:
    """Nested random samples of ``pool``, each four times larger, the last one ``pool`` itself."""
    sizes = []
    size = COARSE_CANDIDATES
    while 2 * size < len(pool):
        sizes.append(size)
        size *= 4
    order = rng.permutation(len(pool))
    return [np.sort(pool[order[:k]]) for k in sizes] + [pool]


def _list(a):
    return [float(x) for x in np.asarray(a).ravel()]
