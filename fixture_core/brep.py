"""Constraints named by STEP B-rep faces, turned into the triangle constraints of the solver.

A STEP part keeps, for every file triangle, the B-rep face it was tessellated from
(:attr:`fixture_core.part.Part.brep_face`). Users name those faces ("the bore", "datum A"),
so ``fixed`` and ``forbidden`` accept them, and this module rewrites them into file faces
before anything else sees them:

- ``fixed`` item ``{"brep_face": k}``: one contact on B-rep face ``k``, placed exactly as
  ``{"face": f}`` places one on triangle ``f`` (at its centroid), where ``f`` is the
  contact-capable (non-sliver) triangle of face ``k`` whose centroid is nearest to the
  area-weighted centroid of all of face ``k``'s triangles (the lowest file index on a tie).
  ``{"brep_faces": [k1, k2, ...]}`` is short for one such item per listed face, in order.
- ``forbidden`` ``{"brep_faces": [k, ...]}`` (or ``{"brep_face": k}``): every triangle of
  those B-rep faces is forbidden, as if listed in ``forbidden.faces``.

A B-rep index the part does not have, or a B-rep constraint on a part without B-rep faces (an
STL), is an :class:`~fixture_core.errors.InvalidParameterError` naming it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .errors import InvalidParameterError

if TYPE_CHECKING:  # pragma: no cover
    from .part import Part

__all__ = ["brep_triangles", "flatten_fixed", "pick_brep_triangle", "resolve_brep"]


def _index(value, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise InvalidParameterError(f"{what} must be a B-rep face index (an integer >= 0), "
                                    f"got {value!r}", parameter=what)
    return int(value)


def flatten_fixed(fixed) -> list:
    """``fixed`` with each ``{"brep_faces": [...]}`` spelled out as ``{"brep_face": k}`` items.

    Needs no part, so that contact counts can be checked before the file is read.
    """
    out = []
    for i, item in enumerate(fixed or ()):
        if isinstance(item, dict) and "brep_faces" in item:
            faces = item["brep_faces"]
            if not isinstance(faces, (list, tuple)) or not faces:
                raise InvalidParameterError(f"fixed[{i}].brep_faces must be a non-empty list "
                                            f"of B-rep face indices, got {faces!r}",
                                            parameter=f"fixed[{i}].brep_faces")
            out.extend({"brep_face": _index(k, f"fixed[{i}].brep_faces[{j}]")}
                       for j, k in enumerate(faces))
        else:
            out.append(item)
    return out


def _check(part: Part, k: int, what: str) -> None:
    if part.brep_face is None:
        raise InvalidParameterError(
            f"{what}: B-rep face {k} was given, but the part has no B-rep faces (only STEP "
            f"files have them; this one is {part.format})", parameter=what, brep_face=k)
    if not 0 <= k < len(part.brep_faces):
        raise InvalidParameterError(
            f"{what}: unknown B-rep face {k}: the part has {len(part.brep_faces)} B-rep "
            f"faces (0..{len(part.brep_faces) - 1})", parameter=what, brep_face=k,
            brep_faces=len(part.brep_faces))


def brep_triangles(part: Part, k: int) -> np.ndarray:
    """File triangle indices of B-rep face ``k`` (sorted)."""
    return np.flatnonzero(part.brep_face == k)


def pick_brep_triangle(part: Part, k: int, what: str = "fixed") -> int:
    """The file triangle a fixed contact on B-rep face ``k`` uses (see the module docstring)."""
    _check(part, k, what)
    mesh_faces = np.flatnonzero((part.brep_face[part.face_map] == k) & part.offerable)
    if not len(mesh_faces):
        raise InvalidParameterError(
            f"{what}: B-rep face {k} has no triangle that can carry a contact (all of its "
            f"{len(brep_triangles(part, k))} triangles are degenerate)", parameter=what,
            brep_face=k)
    centers = part.mesh.triangles_center[mesh_faces]
    area = part.mesh.area_faces[mesh_faces]
    middle = (centers * area[:, None]).sum(0) / max(area.sum(), 1e-300)
    d = np.sum((centers - middle) ** 2, axis=1)
    files = part.face_map[mesh_faces]
    best = np.lexsort((files, d))[0]  # nearest, then the lowest file index
    return int(files[best])


def resolve_brep(fixed, forbidden: dict | None, part: Part):
    """Rewrite B-rep constraints into file-face ones: ``(fixed, forbidden)``.

    Parameters
    ----------
    fixed : sequence
        Items as :func:`fixture_core.solve` takes them, plus ``{"brep_face": k}`` and
        ``{"brep_faces": [...]}``.
    forbidden : dict or None
        Plus ``brep_faces`` (list) and ``brep_face`` (int).
    part : Part

    Returns
    -------
    fixed : list
        ``{"face": f}`` for each B-rep item, the other items unchanged.
    forbidden : dict or None
        Without the B-rep keys; their triangles added to ``faces``.
    """
    out = []
    for i, item in enumerate(flatten_fixed(fixed)):
        if isinstance(item, dict) and "brep_face" in item:
            k = _index(item["brep_face"], f"fixed[{i}].brep_face")
            out.append({"face": pick_brep_triangle(part, k, f"fixed[{i}].brep_face")})
        else:
            out.append(item)
    if not forbidden or not ({"brep_faces", "brep_face"} & set(forbidden)):
        return out, forbidden
    forbidden = dict(forbidden)
    listed = list(forbidden.pop("brep_faces", None) or [])
    if forbidden.get("brep_face") is not None:
        listed.append(forbidden["brep_face"])
    forbidden.pop("brep_face", None)
    faces = list(forbidden.get("faces") or [])
    for j, k in enumerate(listed):
        what = f"forbidden.brep_faces[{j}]"
        k = _index(k, what)
        _check(part, k, what)
        faces.extend(int(f) for f in brep_triangles(part, k))
    forbidden["faces"] = sorted(set(faces))
    return out, forbidden
