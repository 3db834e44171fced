"""User constraints: forbidden regions, approach cones and contacts fixed beforehand.

Forbidden candidates are erased from the candidate set, as section 3.4 says; fixed contacts
become extra wrenches that every fixture contains and no algorithm moves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from trimesh.triangles import closest_point

from .contacts import ContactSet
from .errors import InvalidParameterError, SnapError
from .part import Part
from .tolerances import DEFAULT_TOLERANCES, Tolerances

__all__ = ["FixedContacts", "allowed_candidates", "resolve_fixed"]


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


def allowed_candidates(cs: ContactSet, part: Part, forbidden: dict | None) -> np.ndarray:
    """Mask of the candidates a contact may use.

    Parameters
    ----------
    cs : ContactSet
    part : Part
    forbidden : dict or None
        ``faces``: input face indices; ``boxes``: ``[{"min": xyz, "max": xyz}]``;
        ``spheres``: ``[{"center": xyz, "radius": r}]`` (a candidate is forbidden when its
        centroid or a corner lies inside); ``cones``: ``[{"direction": xyz, "angle_deg": t}]``,
        approach cones: when given, a candidate is allowed only if its inward normal is within
        ``t`` of one of the directions (e.g. clamps from above: direction ``(0, 0, -1)``).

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
    corners = cs.vertices[cs.faces]  # (N, 3, 3)
    probe = np.concatenate([cs.points[:, None, :], corners], axis=1)  # (N, 4, 3)
    for i, box in enumerate(forbidden.get("boxes") or []):
        lo = _vec3(box.get("min"), f"forbidden.boxes[{i}].min")
        hi = _vec3(box.get("max"), f"forbidden.boxes[{i}].max")
        if np.any(lo > hi):
            raise InvalidParameterError(
                f"forbidden.boxes[{i}]: min {lo.tolist()} exceeds max {hi.tolist()}",
                parameter=f"forbidden.boxes[{i}]",
            )
        inside = np.all((probe >= lo) & (probe <= hi), axis=2).any(axis=1)
        allowed &= ~inside
    for i, sph in enumerate(forbidden.get("spheres") or []):
        c = _vec3(sph.get("center"), f"forbidden.spheres[{i}].center")
        r = float(sph.get("radius", -1))
        if not r > 0 or not np.isfinite(r):
            raise InvalidParameterError(
                f"forbidden.spheres[{i}].radius must be positive, got {sph.get('radius')!r}",
                parameter=f"forbidden.spheres[{i}].radius",
            )
        inside = (np.sum((probe - c) ** 2, axis=2) <= r * r).any(axis=1)
        allowed &= ~inside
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
