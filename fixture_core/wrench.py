"""Contact wrenches: ``w = (n, (p - c) x n / L)``.

Dividing the torque by a length ``L`` (default: the largest distance from the reference point
to a candidate) makes the quality a pure number, the same whatever the units or the size of
the part. ``L = 1`` gives the paper's raw convention.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .compiled import compiled, writeable

__all__ = ["TriangleWrenches", "wrenches", "default_torque_scale", "face_torque_scale",
           "twist_of_singular_vector"]


def wrenches(points: np.ndarray, normals: np.ndarray, center: np.ndarray, torque_scale: float) -> np.ndarray:
    """Wrenches of unit frictionless contact forces.

    Parameters
    ----------
    points : (N, 3) float64
    normals : (N, 3) float64
        Unit, pointing into the part (the direction a locator pushes).
    center : (3,) float64
        Reference point (centre of mass).
    torque_scale : float
        ``L``; torques are divided by it.

    Returns
    -------
    (N, 6) float64
    """
    points = np.asarray(points, np.float64)
    normals = np.asarray(normals, np.float64)
    kernels = compiled("passkernel", len(points))
    if kernels is not None and points.ndim == normals.ndim == 2 and writeable(points, normals):
        # One pass writing the (N, 6) rows: the same operations (fixture_core.passkernel).
        return kernels.wrenches(points, normals, np.ascontiguousarray(center, np.float64),
                                float(torque_scale))
    torque = np.cross(points - np.asarray(center, np.float64), normals) / float(torque_scale)
    return np.hstack([normals, torque])


@dataclass(frozen=True)
class TriangleWrenches:
    """The wrenches of every point of the candidate triangles, through their corners.

    On a planar triangle the normal is constant and the torque ``(p - c) x n / L`` is affine
    in ``p``, so the wrench of any point of the triangle is the same convex combination of
    the three corner wrenches as the point is of the corners. A convex set of wrenches (an
    ICR search zone) that holds the three corners therefore holds the whole triangle.

    Attributes
    ----------
    vertices : (V, 3) float64
    faces : (N, 3) int64
        Triangle ``k`` is candidate ``k``.
    normals : (N, 3) float64
        Unit, pointing into the part.
    center : (3,) float64
    torque_scale : float
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    center: np.ndarray
    torque_scale: float

    def corners(self, idx: np.ndarray) -> np.ndarray:
        """Corner wrenches of candidates ``idx`` ((k,) int64): (k, 3, 6) float64."""
        idx = np.asarray(idx, np.int64)
        p = self.vertices[self.faces[idx]].reshape(-1, 3)
        n = np.repeat(self.normals[idx], 3, axis=0)
        return wrenches(p, n, self.center, self.torque_scale).reshape(len(idx), 3, 6)

    def radii(self, idx: np.ndarray) -> np.ndarray:
        """Distance from each centroid to its farthest corner, for candidates ``idx``: (k,)."""
        tri = self.vertices[self.faces[np.asarray(idx, np.int64)]]
        centroid = tri.mean(axis=1, keepdims=True)
        return np.sqrt(((tri - centroid) ** 2).sum(axis=2)).max(axis=1)


def default_torque_scale(points: np.ndarray, center: np.ndarray) -> float:
    """Largest distance from ``center`` to any of ``points`` ((N, 3))."""
    return float(np.sqrt(np.max(np.sum((np.asarray(points) - center) ** 2, axis=1))))


def face_torque_scale(vertices: np.ndarray, faces: np.ndarray, center: np.ndarray) -> float:
    """:func:`default_torque_scale` of the corners of ``faces`` ((F, 3) into (V, 3) vertices).

    Each vertex is measured once instead of once per face that uses it (a closed mesh has
    about 6 corners per vertex): the same rows, so the same maximum to the bit.
    """
    used = np.zeros(len(vertices), bool)
    used[np.asarray(faces).ravel()] = True
    return default_torque_scale(np.asarray(vertices)[used], center)


def twist_of_singular_vector(t: np.ndarray, center: np.ndarray, torque_scale: float) -> dict:
    """Describe the twist ``t = (v, omega')`` with ``w . t`` the normal speed of a contact.

    ``w . t = n . v + ((p - c) x n / L) . omega'``, which is the normal velocity of point ``p``
    under the rigid motion with velocity ``v`` at ``c`` and angular velocity ``omega' / L``.

    Returns
    -------
    dict
        ``kind`` ``"rotation"`` with ``axis`` (unit) and ``point`` on the axis, or
        ``"translation"`` with ``direction``; plus ``rotation_share``, the fraction of the
        twist's norm that is rotation.
    """
    v, w = np.asarray(t[:3], float), np.asarray(t[3:], float)
    omega = w / torque_scale
    share = float(np.linalg.norm(w) / max(np.linalg.norm(t), 1e-300))
    if share > 0.5:
        axis = omega / np.linalg.norm(omega)
        point = np.asarray(center, float) + np.cross(omega, v) / float(omega @ omega)
        return {"kind": "rotation", "axis": axis.tolist(), "point": point.tolist(),
                "rotation_share": share}
    return {"kind": "translation", "direction": (v / np.linalg.norm(v)).tolist(),
            "rotation_share": share}
