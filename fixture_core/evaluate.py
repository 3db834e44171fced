"""Evaluate a fixture someone already has: is it good, and how far may each locator move?

A PLM record often holds locator positions already. :func:`evaluate` takes ``n >= 7`` of
them (face indices, ``{"face": f}`` or ``{"point": [x, y, z]}``, snapped to the surface as
:func:`fixture_core.solve` snaps fixed contacts, :func:`fixture_core.constraints.resolve_fixed`)
and answers, on the same contact set a solve would build:

- form closure, or the certificate that it is not (a twist every contact's wrench allows,
  :func:`fixture_core.feasibility.infeasibility_certificate` on the fixture's wrenches);
- the quality, section 2.3's upper limit (7 contacts) and ``quality_ratio``;
- the weakest twist of the fixture (its wrenches' smallest right singular vector);
- the ICRs around those contacts at ``alpha`` (Algorithm 3 with the given contacts as the
  fixture: every contact is movable and its region grows from the contact-mesh triangle
  under it, :mod:`fixture_core.icr`), each with its ``area`` and ``max_move``
  (:mod:`fixture_core.extent`). As in a solve, the contact mesh is refined around a contact
  whose own triangle is larger than its zone; ``candidate`` indices refer to the final
  contact mesh (``Evaluation.contact_set``);
- with ``optimise=True``, Algorithm 2 started from the given contacts, and its regions (on
  the same contact mesh, without a further refinement).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import outcome, stages
from .contacts import refine_around
from .errors import FixtureError, InvalidParameterError
from .feasibility import infeasibility_certificate, weakest_twist
from .icr import RegionBasis, icr_from, regions_for
from .optimize import optimize_exact, optimize_hull
from .params import MAX_CONTACTS, validate_params
from .problem import Clock, Reporter, Settings
from .quality import quality as exact_quality
from .result import ICR, Contact, Fixture, Frame
from .tolerances import DEFAULT_TOLERANCES, Tolerances
from .tridist import point_triangle_distance
from .wrench import twist_of_singular_vector

__all__ = ["Evaluation", "Optimised", "evaluate"]


@dataclass(frozen=True)
class Optimised:
    """Algorithm 2 started from the evaluated fixture.

    ``fixture`` lists the contacts in the order given; ``moved[j]`` says whether contact
    ``j`` was replaced (then ``candidate`` is its new triangle).
    """

    fixture: Fixture
    icr: ICR
    moved: tuple
    iterations: int
    upper_bound: float | None

    def to_dict(self) -> dict:
        q = self.fixture.quality
        return {"fixture": self.fixture.to_dict(), "icr": self.icr.to_dict(),
                "moved": [bool(m) for m in self.moved], "iterations": int(self.iterations),
                "quality_ratio": None if not self.upper_bound else float(q / self.upper_bound)}


@dataclass(frozen=True)
class Evaluation:
    """What :func:`evaluate` found about one fixture.

    Attributes
    ----------
    fixture : Fixture
        The contacts as snapped, in the order given; ``candidate`` is the contact-mesh
        triangle under each (where its region grows from), ``fixed`` is false.
    icr : ICR or None
        The regions at ``alpha``; None without form closure.
    certificate : dict or None
        Without form closure: ``kind``, ``vector`` (unit 6-vector ``e`` with ``w . e >= 0``
        for every contact wrench, up to ``margin``) and ``twist`` (the motion it describes).
    weakest_twist : dict
        The fixture's worst-resisted motion, with ``strength`` and ``relative_strength``.
    upper_bound : float or None
        Section 2.3's limit (7 contacts, ``upper_bound=True``).
    snap_distance : tuple of float
        Distance of each given point to the surface (0 for faces).
    optimised : Optimised or None
    frame : Frame
    stats : dict
        ``seconds`` per phase and the upper limit's details.
    basis : RegionBasis
        For :func:`fixture_core.regions_for` at another alpha.
    """

    fixture: Fixture
    icr: ICR | None
    certificate: dict | None
    weakest_twist: dict
    upper_bound: float | None
    snap_distance: tuple
    optimised: Optimised | None
    frame: Frame
    stats: dict
    part: object = field(repr=False)
    contact_set: object = field(repr=False)
    basis: RegionBasis = field(repr=False, compare=False, default=None)

    @property
    def quality(self) -> float:
        return self.fixture.quality

    @property
    def form_closure(self) -> bool:
        return self.fixture.form_closure

    @property
    def quality_ratio(self) -> float | None:
        return None if not self.upper_bound else float(self.quality / self.upper_bound)

    def to_dict(self) -> dict:
        """Plain JSON types: what ``POST /v1/evaluations`` returns."""
        return {
            "form_closure": bool(self.form_closure),
            "quality": float(self.quality),
            "upper_bound": None if self.upper_bound is None else float(self.upper_bound),
            "quality_ratio": self.quality_ratio,
            "certificate": self.certificate,
            "weakest_twist": self.weakest_twist,
            "fixture": self.fixture.to_dict(),
            "snap_distance": [float(d) for d in self.snap_distance],
            "icr": None if self.icr is None else self.icr.to_dict(),
            "optimised": None if self.optimised is None else self.optimised.to_dict(),
            "frame": self.frame.to_dict(),
            "stats": self.stats,
            "mesh": self.part.summary(),
        }


def evaluate(
    source,
    contacts,
    *,
    alpha: float = 0.75,
    optimise: bool = False,
    forbidden: dict | None = None,
    min_distance: float = 0.0,
    torque_scale: float | None = None,
    target_candidates: int = 20_000,
    max_edge: float | None = None,
    upper_bound: bool = True,
    zones: str = "paper",
    body: int | None = None,
    bodies: str = "one",
    seed: int = 0,
    progress=None,
    tolerances: Tolerances = DEFAULT_TOLERANCES,
    max_triangles: int | None = None,
) -> Evaluation:
    """Quality, certificate, upper limit, ICRs and locator travel of a given fixture.

    Parameters
    ----------
    source : bytes, path, trimesh.Trimesh or Part
    contacts : sequence
        ``n`` contacts, ``7 <= n <= MAX_CONTACTS``: face indices (the face's centroid),
        ``{"face": f}`` or ``{"point": [x, y, z]}`` (snapped to the nearest surface point,
        at most the snap tolerance away, :class:`SnapError` beyond).
    alpha : float
        ICR quality ratio, in (0, 1).
    optimise : bool
        Also run Algorithm 2 from these contacts (every one movable) and report the optimum
        and its regions.
    forbidden, min_distance, torque_scale, target_candidates, max_edge, zones, body, bodies
        As for :func:`fixture_core.solve`; the contact set, and so every candidate index,
        is the one a solve with the same parameters builds. Regions avoid forbidden
        candidates; ``min_distance`` keeps regions apart (and optimised contacts).
    upper_bound : bool
        Solve section 2.3's upper limit (7 contacts only).
    seed : int
        Seed of the upper limit's random starts.
    progress : callable, optional
        ``progress(phase, iteration, best_quality)``; returning True cancels.

    Returns
    -------
    Evaluation

    Raises
    ------
    InvalidParameterError
        A contact out of range, duplicated, on a forbidden or degenerate face, or closer
        than ``min_distance`` to another (``parameter`` names ``contacts[i]``).
    """
    contacts = list(contacts) if not isinstance(contacts, (str, bytes, dict)) else None
    if contacts is None or not 7 <= len(contacts) <= MAX_CONTACTS:
        n = "not a list" if contacts is None else len(contacts)
        raise InvalidParameterError(
            f"contacts must be a list of 7 to {MAX_CONTACTS} contacts, got {n}",
            parameter="contacts")
    params = validate_params(
        contacts=len(contacts), alpha=alpha, seed=seed, min_distance=min_distance,
        torque_scale=torque_scale, target_candidates=target_candidates, max_edge=max_edge,
        zones=zones, body=body, bodies=bodies, fixed=())
    settings = Settings.from_params(params, upper_bound=bool(upper_bound),
                                    tolerances=tolerances)
    clock = Clock()
    report = Reporter(progress)
    try:
        problem = stages.prepare(source, settings, contacts, forbidden, max_triangles, report,
                                 clock)
    except InvalidParameterError as exc:
        raise _as_contacts(exc) from None
    n = len(contacts)
    rows = problem.N + np.arange(n)
    Wf = problem.W[rows]
    q, ok = exact_quality(Wf, tolerances)
    clock.lap("quality")
    if ok:
        problem, basis, icr, rounds = _regions(problem, params["alpha"])
    else:
        basis, icr, rounds = _basis(problem), None, 0
    clock.lap("regions")
    N, fx, seeds = problem.N, problem.fx, basis.seeds
    rows = N + np.arange(n)
    q = float(q) if ok else 0.0
    items = tuple(Contact(int(seeds[j]), int(fx.faces[j]), tuple(fx.points[j]),
                          tuple(fx.normals[j]), False,
                          problem.part.brep_of([int(fx.faces[j])])[0]) for j in range(n))
    fixture = Fixture(items, q, bool(ok))
    t, strength, relative = weakest_twist(Wf)
    twist = twist_of_singular_vector(t, problem.center, problem.L)
    twist.update(strength=strength, relative_strength=relative)
    certificate = None
    if not ok:
        cert = infeasibility_certificate(Wf, tolerances)
        if cert is not None:
            certificate = {"kind": cert.kind, "vector": [float(x) for x in cert.vector],
                           "margin": float(cert.margin),
                           "twist": twist_of_singular_vector(cert.vector, problem.center,
                                                             problem.L)}
    ub, ub_info = outcome.upper_limit(problem, rows, q)
    optimised = _optimise(problem, rows, seeds, params["alpha"], ub) if optimise and ok else None
    if optimised is not None:
        clock.lap("optimize")
    stats = {"seconds": clock.total(), "upper_bound": ub_info,
             "region_refinement_rounds": rounds,
             "candidates_allowed": int(len(problem.pool)), "optimise": bool(optimise),
             **({"optimise_skipped": "the fixture is not form closure"}
                if optimise and not ok else {})}
    frame = Frame(tuple(problem.center), float(problem.L), N, problem.cs.max_edge,
                  "center_of_mass" if (problem.part.watertight if problem.choice is None
                                       else problem.choice.watertight) else "surface_centroid",
                  problem.part.units)
    return Evaluation(fixture, icr, certificate, twist, ub,
                      tuple(float(d) for d in fx.snap_distance), optimised, frame, stats,
                      problem.part, problem.cs, basis)


def _basis(problem) -> RegionBasis:
    """The basis of the given contacts (every one movable) on the problem's contact set."""
    fx = problem.fx
    seeds = _seed_triangles(problem.cs, fx.points, fx.faces)
    return RegionBasis.of(problem, fx.points, fx.normals, np.ones(len(fx), bool), seeds)


def _regions(problem, alpha: float):
    """Algorithm 3 around the given contacts, refining the contact mesh where a seed is too big.

    As :func:`fixture_core.outcome.regions` does for a solve: the triangles that
    :attr:`Regions.to_refine` names are split (at most ``REGION_REFINE_ROUNDS`` times) and the
    regions judged again, so that a contact whose own triangle is larger than its zone still
    gets a region (and a ``max_move``). The contacts are exact points, so they stay as they
    are; only the triangles under them change.

    Returns
    -------
    problem, basis, icr, rounds
    """
    me = problem.settings.max_edge
    keep_input = me is not None and not np.isfinite(me)
    rounds = 0
    while True:
        basis = _basis(problem)
        found = basis.regions(alpha)
        if not len(found.to_refine) or rounds >= outcome.REGION_REFINE_ROUNDS or keep_input:
            return problem, basis, icr_from(found, basis), rounds
        new_cs, _ = refine_around(problem.cs, found.to_refine)
        problem = problem.on(new_cs)
        rounds += 1


def _as_contacts(exc: InvalidParameterError) -> FixtureError:
    """The same error with the solver's "fixed contacts" wording turned into "contacts"."""
    message = exc.message.replace("fixed contacts", "contacts").replace("fixed[", "contacts[")
    exc.message, exc.args = message, (message,)
    param = str(exc.details.get("parameter", ""))
    if param.startswith("fixed"):
        exc.details["parameter"] = exc.parameter = "contacts" + param[len("fixed"):]
    return exc


def _seed_triangles(cs, points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The contact-mesh triangle under each point ((k, 3)), among those of its input face."""
    out = np.empty(len(points), np.int64)
    for j, (p, f) in enumerate(zip(points, faces, strict=True)):
        on_face = np.flatnonzero(cs.source_face == f)
        tri = cs.vertices[cs.faces[on_face]]
        d = point_triangle_distance(p, tri[:, 0], tri[:, 1], tri[:, 2])
        out[j] = on_face[int(np.argmin(d))]
    return out


def _optimise(problem, rows: np.ndarray, seeds: np.ndarray, alpha: float, ub) -> Optimised:
    """Algorithm 2 from the given contacts (rows ``N..N+n`` of ``problem.W``), all movable."""
    s, n = problem.settings, len(rows)
    movable = np.ones(n, bool)
    if n == 7:
        opt = optimize_exact(problem.W, rows, movable, problem.pool, problem.P, s.min_distance,
                             tolerances=s.tolerances, progress=problem.progress())
    else:
        opt = optimize_hull(problem.W, rows, movable, problem.pool, problem.P, n,
                            s.min_distance, shortlist=stages.GROW_SHORTLIST,
                            tolerances=s.tolerances, progress=problem.progress())
    new = np.asarray(opt.contacts, np.int64)
    moved = new < problem.N  # a given contact that stayed keeps its row N + j
    cs, fx = problem.cs, problem.fx
    normals = np.where(moved[:, None], cs.normals[np.where(moved, new, 0)],
                       fx.normals[np.clip(new - problem.N, 0, None)])
    points = problem.P[new]
    cand = np.where(moved, new, seeds[np.clip(new - problem.N, 0, None)])
    q, ok = exact_quality(problem.W[new], s.tolerances)
    items = tuple(Contact(int(cand[j]), int(cs.source_face[cand[j]]), tuple(points[j]),
                          tuple(normals[j]), False,
                          problem.part.brep_of([int(cs.source_face[cand[j]])])[0])
                  for j in range(n))
    basis = RegionBasis.of(problem, points, normals, np.ones(n, bool), cand)
    icr = regions_for(basis, alpha)
    upper = None if ub is None else max(float(ub), float(q))
    return Optimised(Fixture(items, float(q), bool(ok)), icr, tuple(bool(m) for m in moved),
                     len(opt.history) - 1, upper)
