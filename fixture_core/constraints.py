"""User constraints: forbidden regions, approach cones and contacts fixed beforehand.

Forbidden candidates are erased from the candidate set, as section 3.4 says; fixed contacts
become extra wrenches that every fixture contains and no algorithm moves. A candidate meets a
forbidden box or sphere when any point of its triangle does (exact tests in
:mod:`fixture_core.trigeom`); triangles on a shape's boundary are split first
(:func:`refine_for_forbidden`) so that contacts can still come close to it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from trimesh.triangles import closest_point

from .contacts import ContactSet, refine_around
from .errors import InvalidParameterError, SnapError
from .part import Part
from .tolerances import DEFAULT_TOLERANCES, Tolerances
from .trigeom import (
    triangles_in_box,
    triangles_in_sphere,
    triangles_meet_box,
    triangles_meet_sphere,
)

__all__ = ["FixedContacts", "allowed_candidates", "refine_for_forbidden", "resolve_fixed"]

#: Rounds of 1 -> 4 splitting of triangles that straddle a forbidden box or sphere.
FORBIDDEN_REFINE_ROUNDS = 3


def _vec3(value, what: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64).reshape(3)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"{what} must be 3 numbers, got {value!r}", parameter=what) from exc
    if not np.isfinite(v).all():
        raise InvalidParameterError(f"{what} must be finite, got {value!r}", parameter=what)
    return v


def _face_indices(faces, part: Part, what: str) -> np.ndarray:
    arr = np.asarray(list(faces), dtype=object)
    if arr.size and not all(isinstance(f, (int, np.integer)) and not isinstance(f, bool) for f in arr):
        raise InvalidParameterError(f"{what} must be integers", parameter=what)
    idx = np.asarray(arr, dtype=np.int64) if arr.size else np.zeros(0, np.int64)
    bad = idx[(idx < 0) | (idx >= part.file_triangles)]
    if len(bad):
        raise InvalidParameterError(
            f"{what} has face indices out of range 0..{part.file_triangles - 1}: "
            f"{bad[:10].tolist()}",
            parameter=what,
            invalid=bad[:100].tolist(),
        )
    return idx


def _shapes(forbidden: dict) -> tuple[list, list]:
    """The forbidden boxes ``[(lo, hi)]`` and spheres ``[(center, radius)]``, checked."""
    boxes, spheres = [], []
    for i, box in enumerate(forbidden.get("boxes") or []):
        lo = _vec3(box.get("min"), f"forbidden.boxes[{i}].min")
        hi = _vec3(box.get("max"), f"forbidden.boxes[{i}].max")
        if np.any(lo > hi):
            raise InvalidParameterError(
                f"forbidden.boxes[{i}]: min {lo.tolist()} exceeds max {hi.tolist()}",
                parameter=f"forbidden.boxes[{i}]",
            )
        boxes.append((lo, hi))
    for i, sph in enumerate(forbidden.get("spheres") or []):
        c = _vec3(sph.get("center"), f"forbidden.spheres[{i}].center")
        r = float(sph.get("radius", -1))
        if not r > 0 or not np.isfinite(r):
            raise InvalidParameterError(
                f"forbidden.spheres[{i}].radius must be positive, got {sph.get('radius')!r}",
                parameter=f"forbidden.spheres[{i}].radius",
            )
        spheres.append((c, r))
    return boxes, spheres


def points_in_shapes(points: np.ndarray, forbidden: dict | None, margin: float = 0.0) -> list:
    """Indices of ``points`` (k, 3) inside a forbidden box or sphere (closed, grown by
    ``margin``): fixed contacts there contradict the constraints they come with."""
    if not forbidden or not len(points):
        return []
    boxes, spheres = _shapes(forbidden)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    inside = np.zeros(len(points), bool)
    for lo, hi in boxes:
        inside |= np.all((points >= lo - margin) & (points <= hi + margin), axis=1)
    for c, r in spheres:
        inside |= np.linalg.norm(points - c, axis=1) <= r + margin
    return np.flatnonzero(inside).tolist()


def _meeting(tri: np.ndarray, boxes, spheres, margin: float):
    """Per triangle: meets some shape, and lies entirely inside one shape. (N,) bool each."""
    meets = np.zeros(len(tri), bool)
    within = np.zeros(len(tri), bool)
    # Bounding boxes once for all shapes: each shape then tests only the few triangles
    # whose bounding boxes reach it.
    tmin, tmax = tri.min(axis=1), tri.max(axis=1)
    tests = [(lo, hi, triangles_meet_box, triangles_in_box, (lo, hi)) for lo, hi in boxes]
    tests += [(c - r, c + r, triangles_meet_sphere, triangles_in_sphere, (c, r))
              for c, r in spheres]
    for lo, hi, meet, inside, shape in tests:
        near = np.flatnonzero(np.all((tmin <= hi + margin) & (tmax >= lo - margin), axis=1))
        if not len(near):
            continue
        hit = near[meet(tri[near], *shape, margin=margin)]
        meets[hit] = True
        within[hit] |= inside(tri[hit], *shape)
    return meets, within


def allowed_candidates(
    cs: ContactSet, part: Part, forbidden: dict | None,
    tolerances: Tolerances = DEFAULT_TOLERANCES,
) -> np.ndarray:
    """Mask of the candidates a contact may use.

    Parameters
    ----------
    cs : ContactSet
    part : Part
    forbidden : dict or None
        ``faces``: input face indices; ``boxes``: ``[{"min": xyz, "max": xyz}]``;
        ``spheres``: ``[{"center": xyz, "radius": r}]``. A candidate is forbidden when any
        point of its triangle meets a box or a sphere (exact tests, see
        :mod:`fixture_core.trigeom`). Boxes and spheres are closed: touching counts as
        meeting, and they are grown by ``tolerances.merge(part.size)`` against rounding.
        ``cones``: ``[{"direction": xyz, "angle_deg": t}]``, approach cones: when given, a
        candidate is allowed only if its inward normal (one per triangle, so the test holds
        for every point of it) is within ``t`` of one of the directions (e.g. clamps from
        above: direction ``(0, 0, -1)``). Triangles that straddle a box or sphere are
        forbidden whole; :func:`refine_for_forbidden` splits them first so that their parts
        outside stay usable.
    tolerances : Tolerances

    Returns
    -------
    (N,) bool
    """
    allowed = cs.offerable.copy()
    if not forbidden:
        return allowed
    unknown = set(forbidden) - {"faces", "boxes", "spheres", "cones"}
    if unknown:
        raise InvalidParameterError(
            f"unknown forbidden region kinds {sorted(unknown)}; use faces, boxes, spheres, cones",
            parameter="forbidden",
        )
    faces = _face_indices(forbidden.get("faces") or [], part, "forbidden.faces")
    if len(faces):
        allowed &= ~np.isin(cs.source_face, faces)
    boxes, spheres = _shapes(forbidden)
    if boxes or spheres:
        meets, _ = _meeting(cs.vertices[cs.faces], boxes, spheres, tolerances.merge(part.size))
        allowed &= ~meets
    cones = forbidden.get("cones") or []
    if cones:
        in_any = np.zeros(len(cs), bool)
        for i, cone in enumerate(cones):
            d = _vec3(cone.get("direction"), f"forbidden.cones[{i}].direction")
            if not np.linalg.norm(d) > 0:
                raise InvalidParameterError(
                    f"forbidden.cones[{i}].direction must be non-zero", parameter=f"forbidden.cones[{i}].direction"
                )
            angle = float(cone.get("angle_deg", -1))
            if not 0 < angle <= 180:
                raise InvalidParameterError(
                    f"forbidden.cones[{i}].angle_deg must be in (0, 180], got {cone.get('angle_deg')!r}",
                    parameter=f"forbidden.cones[{i}].angle_deg",
                )
            cos = cs.normals @ (d / np.linalg.norm(d))
            in_any |= cos >= np.cos(np.radians(angle)) - 1e-12
        allowed &= in_any
    return allowed


def refine_for_forbidden(
    cs: ContactSet, part: Part, forbidden: dict | None,
    tolerances: Tolerances = DEFAULT_TOLERANCES,
    rounds: int = FORBIDDEN_REFINE_ROUNDS,
) -> ContactSet:
    """The contact set with triangles that straddle a forbidden box or sphere split.

    A triangle that meets a box or sphere without lying inside it is forbidden whole by
    :func:`allowed_candidates`, which would keep contacts (and regions) up to a triangle's
    size away from the shape. Such triangles are split 1 -> 4 (:func:`refine_around`, which
    keeps the mesh conforming and every candidate's ``source_face``), and their straddling
    children again, ``rounds`` times: the allowed part then reaches within about
    ``h / 2**rounds`` of the shape. The children that still straddle stay forbidden. A
    triangle is not split once its longest edge is below ``h / 2**rounds`` (``h`` the
    contact mesh's ``max_edge``, or the median longest edge when the input was not refined),
    and a round that would make more than 1.5 times the original number of candidates is
    not done.

    Parameters
    ----------
    cs : ContactSet
    part : Part
    forbidden : dict or None
        As for :func:`allowed_candidates`; only boxes and spheres cause splits.
    tolerances : Tolerances
    rounds : int

    Returns
    -------
    ContactSet
        ``cs`` itself when nothing straddles.
    """
    if not forbidden:
        return cs
    boxes, spheres = _shapes(forbidden)
    if not (boxes or spheres):
        return cs
    margin = tolerances.merge(part.size)
    # Each round about doubles the triangles along a shape's boundary: the budget keeps many
    # shapes of about the mesh size from more than doubling the solve's work.
    budget = int(1.5 * len(cs))
    tri = cs.vertices[cs.faces]
    longest = np.sqrt(np.max(np.sum((tri[:, [1, 2, 0]] - tri) ** 2, axis=2), axis=1))
    h = cs.max_edge if np.isfinite(cs.max_edge) else float(np.median(longest))
    floor = h / 2.0**rounds
    for _ in range(rounds):
        tri = cs.vertices[cs.faces]
        meets, within = _meeting(tri, boxes, spheres, margin)
        longest = np.sqrt(np.max(np.sum((tri[:, [1, 2, 0]] - tri) ** 2, axis=2), axis=1))
        straddle = np.flatnonzero(meets & ~within & cs.offerable & (longest > floor))
        if not len(straddle):
            break
        new_cs, _ = refine_around(cs, straddle)
        if len(new_cs) > budget:
            break
        cs = new_cs
    return cs


@dataclass(frozen=True)
class FixedContacts:
    """Contacts fixed beforehand.

    Attributes
    ----------
    points, normals : (k, 3) float64
        Contact point on the surface and inward unit normal.
    faces : (k,) int64
        Input file face index.
    candidates : (k,) int64
        Nearest candidate of the contact mesh on that face (for display; the wrench uses the
        exact point).
    snap_distance : (k,) float64
        Distance from the given point to the surface (0 for contacts given as faces).
    """

    points: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    candidates: np.ndarray
    snap_distance: np.ndarray

    def __len__(self) -> int:
        return len(self.faces)


def resolve_fixed(fixed, part: Part, cs: ContactSet, tolerances: Tolerances = DEFAULT_TOLERANCES) -> FixedContacts:
    """Turn user-given fixed contacts into points, normals and faces.

    Parameters
    ----------
    fixed : sequence
        Items ``int`` or ``{"face": int}`` (the face's centroid) or ``{"point": [x, y, z]}``
        (snapped to the nearest surface point, at most ``tolerances.snap(part.size)`` away).

    Returns
    -------
    FixedContacts
    """
    mesh = part.mesh
    file_to_mesh = np.full(part.file_triangles, -1, np.int64)
    file_to_mesh[part.face_map] = np.arange(len(part.face_map))
    pts, nrm, fcs, snaps = [], [], [], []
    limit = tolerances.snap(part.size)
    for i, item in enumerate(fixed or ()):
        if isinstance(item, dict) and "point" in item:
            p = _vec3(item["point"], f"fixed[{i}].point")
            tri = mesh.triangles
            near = closest_point(tri, np.broadcast_to(p, (len(tri), 3)))
            d = np.linalg.norm(near - p, axis=1)
            d[~part.offerable] = np.inf
            k = int(np.argmin(d))
            if d[k] > limit:
                raise SnapError(
                    f"fixed[{i}]: point {p.tolist()} is {d[k]:.6g} from the surface, more than "
                    f"the snap tolerance {limit:.6g}",
                    parameter=f"fixed[{i}].point",
                    distance=float(d[k]),
                    tolerance=float(limit),
                )
            pts.append(near[k])
            snaps.append(float(d[k]))
        else:
            face = item.get("face") if isinstance(item, dict) else item
            if not isinstance(face, (int, np.integer)) or isinstance(face, bool):
                raise InvalidParameterError(
                    f"fixed[{i}] must be a face index, {{'face': int}} or {{'point': [x, y, z]}}, got {item!r}",
                    parameter=f"fixed[{i}]",
                )
            if not 0 <= face < part.file_triangles:
                raise InvalidParameterError(
                    f"fixed[{i}]: face {face} out of range 0..{part.file_triangles - 1}",
                    parameter=f"fixed[{i}]",
                )
            k = int(file_to_mesh[face])
            if k < 0 or not part.offerable[k]:
                raise InvalidParameterError(
                    f"fixed[{i}]: face {face} is degenerate (zero area) and cannot carry a contact",
                    parameter=f"fixed[{i}]",
                )
            pts.append(mesh.triangles_center[k])
            snaps.append(0.0)
        nrm.append(-mesh.face_normals[k])
        fcs.append(int(part.face_map[k]))
    faces = np.asarray(fcs, np.int64)
    points = np.asarray(pts, np.float64).reshape(-1, 3)
    # Two contacts at one point give one wrench twice: never form closure, always a mistake.
    for a in range(len(faces)):
        for b in range(a + 1, len(faces)):
            if faces[a] == faces[b] and np.linalg.norm(points[a] - points[b]) <= 1e-9 * part.size:
                raise InvalidParameterError(
                    f"fixed[{a}] and fixed[{b}] are the same contact (face {int(faces[a])})",
                    parameter="fixed",
                    duplicates=[int(faces[a])],
                )
    cands = []
    for p, f in zip(points, faces, strict=True):
        on_face = np.flatnonzero(cs.source_face == f)
        cands.append(int(on_face[np.argmin(np.sum((cs.points[on_face] - p) ** 2, axis=1))]))
    return FixedContacts(
        points=points,
        normals=np.asarray(nrm, np.float64).reshape(-1, 3),
        faces=faces,
        candidates=np.asarray(cands, np.int64),
        snap_distance=np.asarray(snaps, np.float64),
    )
