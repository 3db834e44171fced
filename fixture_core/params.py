"""Every parameter of :func:`fixture_core.solve`, its limits, and the size of a job.

This module is the one place a parameter's range is written: :func:`validate_params` (the
solver's own check), the service's request models (which read the constants below) and the
OpenAPI document all derive from it. :func:`check_job` adds the checks that need the part's
size, and predicts what a job will cost *before* any solve, from a few numbers measured
once per mesh (:class:`PartMeasure`): the number of candidates, the size of the result and
the worker's memory. The service calls it before it accepts a job, and the worker calls it
again before it solves.

The prediction follows :func:`fixture_core.contacts.build_contact_set`:

- with ``target_candidates`` the contact mesh is refined until it has about that many
  triangles and never fewer than the input (``_choose_h`` stops within a few percent of the
  target, or at a step of the 4x staircase of uniform meshes);
- with ``max_edge = h`` every edge longer than ``h`` is split at its midpoint, repeatedly.
  A triangle with edges ``e1, e2, e3`` ends as about ``(e1^2 + e2^2 + e3^2) / h^2 *``
  :data:`CANDIDATES_PER_EDGE_SQ` triangles, whatever its area: a sliver refines like a fat
  triangle of the same edge lengths, because the splits follow edge lengths (CAD meshes
  have many slivers; an area-based count was 12x too low on them). The count of the whole
  mesh is the input count plus that sum, which :class:`PartMeasure` keeps.

Measured on the 9 shared meshes and two generated ones at 10 edge lengths each (``bench/
bench_job_size.py``): the ``max_edge`` prediction is 0.46-2.5x the real count (a factor
1.47 rms); the ``target_candidates`` prediction is 0.92-1.38x.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from .bodies import BODY_MODES
from .errors import InvalidParameterError, LimitExceededError, SnapError
from .optimize import METHODS
from .regions import ZONES
from .tolerances import DEFAULT_TOLERANCES, Tolerances

__all__ = [
    "ALPHA", "ALTERNATIVES", "AUTO_CONTACTS", "BODY", "CONE_ANGLE_DEG", "BODY_MODES", "CONTACTS", "DEFAULT_KICKS", "DEFAULT_RESTARTS", "FIXED", "KICKS", "MAX_CONTACTS",
    "MAX_FIXED", "MAX_FORBIDDEN_FACES", "MAX_FORBIDDEN_SHAPES", "METHODS", "ZONES",
    "MIN_DIRECTION_NORM", "RESTARTS", "SEED", "TARGET_CANDIDATES", "TIME_BUDGET", "JobEstimate", "JobLimits",
    "PartMeasure", "check_job", "predict_candidates", "surface_distance", "validate_params",
]

#: Inclusive ranges of the integer parameters. 7 contacts is the least that can give form
#: closure in 3-D (6 + 1); 64 bounds the 7 x n hull work of Algorithm 2's growth.
CONTACTS = (7, 64)
RESTARTS = (1, 1000)
KICKS = (0, 10_000)
#: Default effort of a plain solve: about 1 s on a 20,000-candidate part on the 2-core
#: reference machine (BENCHMARKS.md, "Default effort").
DEFAULT_RESTARTS = 4
DEFAULT_KICKS = 400
ALTERNATIVES = (0, 100)
SEED = (0, 2**63 - 1)
#: Index of the body to solve in a file of several (``bodies="one"``).
BODY = (0, 2**31 - 1)
TARGET_CANDIDATES = (7, 10_000_000)
#: ``time_budget_s``, seconds of wall clock for one solve: (0, 86,400].
TIME_BUDGET = (0.0, 86_400.0)
#: ``alpha``, the ICR quality ratio: the open interval (0, 1).
ALPHA = (0.0, 1.0)
#: An approach cone's half-angle in degrees: (0, 180].
CONE_ANGLE_DEG = (0.0, 180.0)
#: Contacts fixed beforehand: at most 6 (a fixture needs a movable contact beyond a rank-6
#: set), and always fewer than ``contacts``.
FIXED = (0, 6)
MAX_CONTACTS = CONTACTS[1]
#: Contact counts ``contacts="auto"`` tries, smallest first.
AUTO_CONTACTS = tuple(range(7, 13))
MAX_FIXED = FIXED[1]
#: Most entries of ``forbidden.faces``, and of each of its shape lists (boxes, spheres, cones).
MAX_FORBIDDEN_FACES = 10_000_000
MAX_FORBIDDEN_SHAPES = 1000
#: An approach cone's direction must be at least this long (its square must not underflow
#: when it is normalised: ``[1e-320, 0, 0]`` has length 0 in float64).
MIN_DIRECTION_NORM = 1e-12

#: Candidates per (squared edge length / max_edge^2), fitted on the meshes named above.
CANDIDATES_PER_EDGE_SQ = 0.453
#: Worker memory (address space, which ``RLIMIT_AS`` limits): Python with numpy, scipy and
#: trimesh imported; per input triangle (``load_part``: 714-957 B measured); per candidate
#: (contact set, wrenches, adjacency: 0.9-2.6 KB); per region member (the regions, their
#: Python lists and the JSON text: 111-159 B per candidate and contact at alpha 0.01, where
#: half the candidates were members of every region). Measured with ``bench/
#: bench_job_size.py`` on 18k-164k candidates and 7-64 contacts: the prediction is
#: 1.2-2.4x the measured peak (it assumes every region holds every candidate).
MEMORY_BASE_BYTES = 500 * 2**20  # 300 MiB + numba's LLVM library (190 MB mapped, issue 13)
MEMORY_PER_TRIANGLE = 1000
MEMORY_PER_CANDIDATE = 1024
MEMORY_PER_MEMBER = 350
#: The result JSON without its regions (fixtures, frame, stats), and per contact.
RESULT_BASE_BYTES = 16 * 1024
RESULT_PER_CONTACT = 400


@dataclass(frozen=True)
class JobLimits:
    """What one job may cost; a job predicted past a limit is refused before it runs.

    Attributes
    ----------
    max_candidates : int
        Most predicted candidates (triangles of the contact mesh).
    max_result_bytes : int
        Most predicted result JSON bytes (regions: contacts x candidates at worst).
    max_memory_bytes : int
        Most predicted worker memory (address space); 0 for no limit.
    min_max_edge_rel : float
        ``max_edge`` must be at least this times the part size (its bounding-box diagonal).
    max_min_distance_rel : float
        ``min_distance`` may be at most this times the part size: no two points of the part
        are farther apart than its diagonal, so a larger distance leaves no fixture.
    torque_scale_rel : (float, float)
        ``torque_scale`` must lie within these multiples of the part size (torques are
        divided by it: far outside, they overflow or vanish).
    """

    max_candidates: int = 2_000_000
    max_result_bytes: int = 256 * 2**20
    max_memory_bytes: int = 0
    min_max_edge_rel: float = 1e-4
    max_min_distance_rel: float = 1.0
    torque_scale_rel: tuple = (1e-3, 1e3)


DEFAULT_LIMITS = JobLimits()


@dataclass(frozen=True)
class PartMeasure:
    """The numbers of a part the size prediction needs, kept with an uploaded mesh.

    Attributes
    ----------
    triangles : int
        Triangles of the cleaned mesh (``len(part.mesh.faces)``).
    area : float
        Surface area.
    edge_sq : float
        Sum over triangles of the squared lengths of their three edges.
    size : float
        Bounding-box diagonal.
    """

    triangles: int
    area: float
    edge_sq: float
    size: float

    @classmethod
    def of_triangles(cls, triangles: np.ndarray) -> PartMeasure:
        """From ``(F, 3, 3)`` triangles."""
        tri = np.asarray(triangles, np.float64)
        e = tri[:, [1, 2, 0]] - tri
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        pts = tri.reshape(-1, 3)
        return cls(len(tri), float(0.5 * np.linalg.norm(cross, axis=1).sum()),
                   float(np.einsum("ijk,ijk->", e, e)),
                   float(np.linalg.norm(pts.max(0) - pts.min(0))) if len(pts) else 0.0)

    @classmethod
    def of(cls, part) -> PartMeasure:
        """From a :class:`fixture_core.Part` (its cleaned mesh, the one that is refined)."""
        m = cls.of_triangles(part.mesh.triangles)
        return cls(m.triangles, m.area, m.edge_sq, float(part.size))

    def to_dict(self) -> dict:
        return {"triangles": self.triangles, "area": self.area, "edge_sq": self.edge_sq,
                "size": self.size}


@dataclass(frozen=True)
class JobEstimate:
    """A job's predicted size.

    Attributes
    ----------
    candidates : int
    members : int
        Region members at worst (every movable contact's region holds every candidate).
    result_bytes : int
        Result JSON at worst.
    memory_bytes : int
        Worker memory (address space).
    """

    candidates: int
    members: int
    result_bytes: int
    memory_bytes: int

    def to_dict(self) -> dict:
        return {"candidates": self.candidates, "members": self.members,
                "result_bytes": self.result_bytes, "memory_bytes": self.memory_bytes}


def _int(name, value, bounds):
    lo, hi = bounds
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InvalidParameterError(f"{name} must be an integer, got {value!r}", parameter=name)
    if not lo <= value <= hi:
        raise InvalidParameterError(f"{name} must be in [{lo}, {hi}], got {value}", parameter=name)
    return int(value)


def _float(name, value, lo=-math.inf, hi=math.inf, open_lo=False, open_hi=False, optional=False):
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidParameterError(f"{name} must be a number, got {value!r}", parameter=name)
    v = float(value)
    bad = (not math.isfinite(v)) or v < lo or v > hi or (open_lo and v == lo) or (open_hi and v == hi)
    if bad:
        lb, rb = ("(" if open_lo else "["), (")" if open_hi else "]")
        raise InvalidParameterError(f"{name} must be in {lb}{lo}, {hi}{rb}, got {value!r}", parameter=name)
    return v


def _contacts(value):
    if isinstance(value, str):
        if value != "auto":
            raise InvalidParameterError(
                f'contacts must be an integer in [{CONTACTS[0]}, {CONTACTS[1]}] or "auto", '
                f"got {value!r}", parameter="contacts")
        return value
    return _int("contacts", value, CONTACTS)


def validate_params(
    contacts=7, alpha=0.75, restarts=DEFAULT_RESTARTS, kicks=DEFAULT_KICKS, alternatives=0, seed=0, method="exact",
    min_distance=0.0, torque_scale=None, target_candidates=20_000, max_edge=None,
    min_quality=0.05, zones="paper", fixed=(), body=None, bodies="one", time_budget_s=None,
    **_ignored,
) -> dict:
    """Check the scalar parameters of :func:`solve` without a mesh; return them normalised.

    Raises
    ------
    InvalidParameterError
        Naming the parameter and the offending value.
    """
    out = {
        "contacts": _contacts(contacts),
        "alpha": _float("alpha", alpha, *ALPHA, open_lo=True, open_hi=True),
        "restarts": _int("restarts", restarts, RESTARTS),
        "kicks": _int("kicks", kicks, KICKS),
        "alternatives": _int("alternatives", alternatives, ALTERNATIVES),
        "seed": _int("seed", seed, SEED),
        "min_distance": _float("min_distance", min_distance, 0.0),
        "torque_scale": _float("torque_scale", torque_scale, 0.0, open_lo=True, optional=True),
        "target_candidates": _int("target_candidates", target_candidates, TARGET_CANDIDATES),
        # inf means "do not refine": the input triangles are the candidates.
        "max_edge": max_edge if max_edge == math.inf else
        _float("max_edge", max_edge, 0.0, open_lo=True, optional=True),
        "min_quality": _float("min_quality", min_quality, 0.0),
        "time_budget_s": _float("time_budget_s", time_budget_s, *TIME_BUDGET, open_lo=True,
                                optional=True),
    }
    if method not in METHODS:
        raise InvalidParameterError(f"method must be one of {list(METHODS)}, got {method!r}", parameter="method")
    if zones not in ZONES:
        raise InvalidParameterError(f"zones must be one of {list(ZONES)}, got {zones!r}", parameter="zones")
    least = AUTO_CONTACTS[0] if out["contacts"] == "auto" else out["contacts"]
    if fixed is not None and len(fixed) >= least:
        raise InvalidParameterError(
            f"{len(fixed)} fixed contacts leave nothing to place: there must be fewer than "
            f"contacts={least}",
            parameter="fixed",
        )
    if fixed is not None and len(fixed) > MAX_FIXED:
        raise InvalidParameterError(f"at most {MAX_FIXED} contacts can be fixed, got {len(fixed)}",
                                    parameter="fixed")
    if bodies not in BODY_MODES:
        raise InvalidParameterError(f"bodies must be one of {list(BODY_MODES)}, got {bodies!r}",
                                    parameter="bodies")
    if body is not None:
        out["body"] = _int("body", body, BODY)
        if bodies == "rigid":
            raise InvalidParameterError(
                f"body={body} solves one body, bodies='rigid' all of them: pass one of the two",
                parameter="body")
    out["method"], out["zones"] = method, zones
    out["body"], out["bodies"] = out.get("body"), bodies
    return out


def direction_ok(direction) -> bool:
    """Whether a cone direction is long enough to be normalised (see :data:`MIN_DIRECTION_NORM`)."""
    d = np.asarray(direction, np.float64)
    return bool(np.isfinite(d).all() and np.linalg.norm(d) >= MIN_DIRECTION_NORM)


def predict_candidates(part: PartMeasure, max_edge: float | None, target_candidates: int) -> int:
    """Predicted triangles of the contact mesh (see the module docstring for the error)."""
    if max_edge is None:
        return max(int(part.triangles), int(target_candidates))
    if not math.isfinite(max_edge):
        return int(part.triangles)
    extra = CANDIDATES_PER_EDGE_SQ * part.edge_sq / (max_edge * max_edge)
    # The sum counts small triangles that are never split; it is an estimate, not a bound.
    return int(min(part.triangles + extra, 2.0**62))


def _result_bytes(candidates: int, triangles: int, contacts: int, alternatives: int,
                  members: int) -> int:
    digits = len(str(max(candidates - 1, 1))) + 1  # an index and its comma
    # A region lists its candidates, and its input faces twice (faces, whole_faces): about
    # one face per candidate when the input was not refined, few when it was.
    per_member = digits * (1 + 2 * min(1.0, triangles / max(candidates, 1)))
    return int(RESULT_BASE_BYTES + RESULT_PER_CONTACT * contacts * (2 + alternatives)
               + per_member * members)


def surface_distance(points: np.ndarray, chunks: Iterable[np.ndarray],
                     min_area: float = 0.0) -> np.ndarray:
    """Distance from each point to the nearest triangle, over triangles given in chunks.

    Parameters
    ----------
    points : (k, 3) float64
    chunks : iterable of (m, 3, 3) arrays
        The surface, a chunk at a time (a memory-mapped file stays unread beyond a chunk).
    min_area : float
        Triangles of at most this area are skipped, as the solver's snapping skips them.

    Returns
    -------
    (k,) float64
    """
    from trimesh.triangles import closest_point

    pts = np.asarray(points, np.float64).reshape(-1, 3)
    best = np.full(len(pts), np.inf)
    for chunk in chunks:
        tri = np.asarray(chunk, np.float64)
        if min_area > 0:
            cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            tri = tri[0.5 * np.sqrt(_sq(cross)) > min_area]
        if not len(tri):
            continue
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        # Elementwise over the three corners: reductions along an axis of 3 are slow.
        lo, hi = np.minimum(np.minimum(a, b), c), np.maximum(np.maximum(a, b), c)
        for j, p in enumerate(pts):
            # Exact triangle distances only where a triangle's box is no farther than the
            # nearest corner seen: a few triangles near the point instead of all of them.
            corner = min(float(np.min(_sq(a - p))), float(np.min(_sq(b - p))),
                         float(np.min(_sq(c - p))))
            bound = min(best[j], math.sqrt(corner))
            gap = np.maximum(np.maximum(lo - p, p - hi), 0.0)
            near_tri = tri[_sq(gap) <= bound * bound * (1 + 1e-9) + 1e-300]
            if len(near_tri):  # none: an earlier chunk was nearer than all of this one
                near = closest_point(near_tri, np.broadcast_to(p, (len(near_tri), 3)))
                best[j] = min(best[j], float(np.sqrt(np.min(_sq(near - p)))))
    return best


def _sq(v: np.ndarray) -> np.ndarray:
    """Squared lengths of the rows of an (m, 3) array."""
    return v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2]


def fixed_points(fixed) -> list[tuple[int, list]]:
    """``(index, point)`` of each fixed contact given as ``{"point": [x, y, z]}``."""
    return [(i, item["point"]) for i, item in enumerate(fixed or ())
            if isinstance(item, dict) and "point" in item]


def _over(limit: str, value, predicted, parameter: str, what: str) -> LimitExceededError:
    return LimitExceededError(
        f"the job is predicted to need {predicted} {what}, over the {limit} limit of {value}; "
        f"choose a larger max_edge, fewer target_candidates or fewer contacts",
        limit=limit, limit_value=value, predicted=predicted, parameter=parameter)


def check_job(params: dict, part: PartMeasure, limits: JobLimits = DEFAULT_LIMITS,
              fixed_distances=None,
              tolerances: Tolerances = DEFAULT_TOLERANCES) -> JobEstimate:
    """Check a job against its part and the limits, and predict its size; no solve.

    Parameters
    ----------
    params : dict
        Keyword arguments of :func:`fixture_core.solve` (missing ones take their defaults).
    part : PartMeasure
    limits : JobLimits
    fixed_distances : (k,) array_like, optional
        Distance to the surface of each fixed contact given as a point, in order
        (:func:`surface_distance`); checked against the snap tolerance when given.
    tolerances : Tolerances

    Returns
    -------
    JobEstimate

    Raises
    ------
    InvalidParameterError
        A parameter out of its range, naming it.
    SnapError
        A fixed point farther from the surface than the snap tolerance.
    LimitExceededError
        A prediction over a limit: ``limit``, ``limit_value`` and ``predicted`` name it.
    """
    p = validate_params(**params)
    upper = params.get("upper_bound", True)
    if not isinstance(upper, bool):
        raise InvalidParameterError(f"upper_bound must be true or false, got {upper!r}",
                                    parameter="upper_bound")
    size = float(part.size)
    h = p["max_edge"]
    if h is not None and math.isfinite(h) and h < limits.min_max_edge_rel * size:
        raise InvalidParameterError(
            f"max_edge must be at least {limits.min_max_edge_rel:g} x the part size "
            f"({limits.min_max_edge_rel * size:.6g}), got {h!r}", parameter="max_edge",
            limit="min_max_edge_rel", limit_value=limits.min_max_edge_rel * size)
    if p["min_distance"] > limits.max_min_distance_rel * size:
        raise InvalidParameterError(
            f"min_distance {p['min_distance']!r} exceeds the part size {size:.6g} (its "
            f"bounding-box diagonal): no two contacts can be that far apart",
            parameter="min_distance", limit="max_min_distance_rel",
            limit_value=limits.max_min_distance_rel * size)
    L = p["torque_scale"]
    lo, hi = limits.torque_scale_rel
    if L is not None and not lo * size <= L <= hi * size:
        raise InvalidParameterError(
            f"torque_scale must be within [{lo:g}, {hi:g}] x the part size "
            f"([{lo * size:.6g}, {hi * size:.6g}]), got {L!r}", parameter="torque_scale",
            limit="torque_scale_rel", limit_value=[lo * size, hi * size])
    forbidden = params.get("forbidden") or {}
    for kind, most in (("faces", MAX_FORBIDDEN_FACES), ("boxes", MAX_FORBIDDEN_SHAPES),
                       ("spheres", MAX_FORBIDDEN_SHAPES), ("cones", MAX_FORBIDDEN_SHAPES)):
        if len(forbidden.get(kind) or ()) > most:
            raise InvalidParameterError(
                f"forbidden.{kind} has {len(forbidden[kind])} entries, more than {most}",
                parameter=f"forbidden.{kind}")
    for i, cone in enumerate(forbidden.get("cones") or []):
        direction = cone.get("direction") if isinstance(cone, dict) else None
        try:
            ok = direction_ok(direction)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise InvalidParameterError(
                f"forbidden.cones[{i}].direction must be finite and at least "
                f"{MIN_DIRECTION_NORM:g} long, got {direction!r}",
                parameter=f"forbidden.cones[{i}].direction")
    if fixed_distances is not None:
        snap = tolerances.snap(size)
        for (i, point), d in zip(fixed_points(params.get("fixed")), fixed_distances, strict=True):
            if not d <= snap:
                raise SnapError(
                    f"fixed[{i}]: point {list(point)} is {d:.6g} from the surface, more than "
                    f"the snap tolerance {snap:.6g}", parameter=f"fixed[{i}].point",
                    distance=float(d), tolerance=float(snap))

    driver = "max_edge" if h is not None else "target_candidates"
    n = predict_candidates(part, h, p["target_candidates"])
    # contacts="auto" may end at the largest count it tries: predicted at that one.
    count = AUTO_CONTACTS[-1] if p["contacts"] == "auto" else p["contacts"]
    movable = count - len(params.get("fixed") or ())
    members = n * movable
    result = _result_bytes(n, part.triangles, count, p["alternatives"], members)
    memory = int(MEMORY_BASE_BYTES + MEMORY_PER_TRIANGLE * part.triangles
                 + MEMORY_PER_CANDIDATE * n + MEMORY_PER_MEMBER * members)
    if n > limits.max_candidates:
        raise _over("max_candidates", limits.max_candidates, n, driver, "candidates")
    if result > limits.max_result_bytes:
        raise _over("max_result_bytes", limits.max_result_bytes, result, "contacts",
                    "result bytes")
    if limits.max_memory_bytes and memory > limits.max_memory_bytes:
        raise _over("max_memory_bytes", limits.max_memory_bytes, memory, driver,
                    "bytes of worker memory")
    return JobEstimate(n, members, result, memory)
