"""Exact triangle geometry, vectorised over many triangles.

Used by the forbidden regions (:mod:`fixture_core.constraints`): a candidate triangle is
forbidden when *any* point of it meets a forbidden box or sphere, not only its centroid or
corners.

All shapes are **closed**: a triangle that only touches a box face or a sphere's surface
meets it. Each test also takes a ``margin`` that grows the shape by that length, so that
rounding in the arithmetic cannot turn a touching (or barely overlapping) triangle into a
separated one; callers pass a tiny multiple of the part size. Both tests are therefore
conservative: they may call a triangle that passes within ``margin`` of a shape "meeting",
never the reverse.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "closest_points",
    "triangles_in_box",
    "triangles_in_sphere",
    "triangles_meet_box",
    "triangles_meet_sphere",
]


def _as_triangles(triangles) -> np.ndarray:
    tri = np.asarray(triangles, np.float64)
    if tri.ndim != 3 or tri.shape[1:] != (3, 3):
        raise ValueError(f"triangles must have shape (N, 3, 3), got {tri.shape}")
    return tri


def triangles_meet_box(triangles, lo, hi, margin: float = 0.0) -> np.ndarray:
    """Which triangles meet a closed axis-aligned box (separating axis theorem).

    Two convex polytopes are disjoint exactly when their projections onto one of a finite set
    of axes are disjoint. For a triangle and a box that set is the 3 box axes, the triangle's
    normal and the 9 cross products of a box axis with a triangle edge. A zero axis (an edge
    parallel to a box axis, or a degenerate triangle's normal) projects everything to 0 and
    cannot separate, so it needs no special case.

    Parameters
    ----------
    triangles : (N, 3, 3) float64
        Corners of each triangle.
    lo, hi : (3,) float64
        Box corners, ``lo <= hi``.
    margin : float
        The box is grown by this much on every side before testing.

    Returns
    -------
    (N,) bool
        True where the triangle and the (grown) box have a point in common.
    """
    tri = _as_triangles(triangles)
    lo = np.asarray(lo, np.float64) - margin
    hi = np.asarray(hi, np.float64) + margin
    out = np.zeros(len(tri), bool)
    # Box axes first: they are the triangles' bounding boxes, which rule out most triangles
    # cheaply; only the survivors need the other ten axes.
    cand = np.flatnonzero(np.all((tri.min(1) <= hi) & (tri.max(1) >= lo), axis=1))
    if not len(cand):
        return out
    half = 0.5 * (hi - lo)
    v = tri[cand] - 0.5 * (lo + hi)  # (k, 3, 3), box centred at the origin
    edges = v[:, [1, 2, 0]] - v  # (k, 3 edges, 3)
    normal = np.cross(edges[:, 0], edges[:, 1])[:, None, :]  # (k, 1, 3)
    # Cross products of the unit axes with each edge: e_x x f = (0, -f_z, f_y), and so on.
    fx, fy, fz = edges[..., 0], edges[..., 1], edges[..., 2]
    zero = np.zeros_like(fx)
    cross = np.concatenate([
        np.stack([zero, -fz, fy], axis=2),
        np.stack([fz, zero, -fx], axis=2),
        np.stack([-fy, fx, zero], axis=2),
    ], axis=1)  # (k, 9, 3)
    axes = np.concatenate([normal, cross], axis=1)  # (k, 10, 3)
    proj = np.einsum("kaj,kvj->kav", axes, v)  # (k, 10, 3 vertices)
    radius = np.abs(axes) @ half  # (k, 10): the box's half-width along each axis
    separated = (proj.min(2) > radius) | (proj.max(2) < -radius)
    out[cand] = ~separated.any(axis=1)
    return out


def triangles_in_box(triangles, lo, hi) -> np.ndarray:
    """Which triangles lie entirely inside a closed box: (N,) bool (the box is convex)."""
    tri = _as_triangles(triangles)
    return np.all((tri >= np.asarray(lo)) & (tri <= np.asarray(hi)), axis=(1, 2))


def closest_points(triangles, point) -> np.ndarray:
    """The point of each triangle closest to one point.

    The nearest point is the projection onto the triangle's plane when that falls inside the
    triangle (all barycentric coordinates non-negative), else the nearest point of one of the
    three edges. Degenerate triangles (zero area) have no inside and reduce to their edges.

    Parameters
    ----------
    triangles : (N, 3, 3) float64
    point : (3,) float64

    Returns
    -------
    (N, 3) float64
    """
    tri = _as_triangles(triangles)
    p = np.asarray(point, np.float64).reshape(3)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    # Edges: nearest point of segment s0 + t (s1 - s0), t clamped to [0, 1].
    s0 = tri
    d = tri[:, [1, 2, 0]] - tri  # (N, 3, 3)
    dd = np.einsum("nej,nej->ne", d, d)
    t = np.einsum("nej,nej->ne", p - s0, d) / np.where(dd > 0, dd, 1.0)
    on_edge = s0 + np.clip(t, 0.0, 1.0)[..., None] * d  # (N, 3, 3)
    dist2 = np.sum((on_edge - p) ** 2, axis=2)
    best = on_edge[np.arange(len(tri)), np.argmin(dist2, axis=1)]
    # Inside: barycentric coordinates of the plane projection from signed sub-areas.
    n = np.cross(b - a, c - a)
    nn = np.einsum("nj,nj->n", n, n)
    ok = nn > 0
    safe = np.where(ok, nn, 1.0)
    proj = p - (np.einsum("nj,nj->n", p - a, n) / safe)[:, None] * n
    u = np.einsum("nj,nj->n", np.cross(c - b, proj - b), n)
    v = np.einsum("nj,nj->n", np.cross(a - c, proj - c), n)
    w = np.einsum("nj,nj->n", np.cross(b - a, proj - a), n)
    inside = ok & (u >= 0) & (v >= 0) & (w >= 0)
    best[inside] = proj[inside]
    return best


def triangles_meet_sphere(triangles, center, radius: float, margin: float = 0.0) -> np.ndarray:
    """Which triangles meet a closed ball: the nearest point is within ``radius + margin``.

    Parameters
    ----------
    triangles : (N, 3, 3) float64
    center : (3,) float64
    radius : float
    margin : float

    Returns
    -------
    (N,) bool
    """
    tri = _as_triangles(triangles)
    c = np.asarray(center, np.float64).reshape(3)
    r = float(radius) + float(margin)
    out = np.zeros(len(tri), bool)
    cand = np.flatnonzero(np.all((tri.min(1) <= c + r) & (tri.max(1) >= c - r), axis=1))
    if len(cand):
        near = closest_points(tri[cand], c)
        out[cand] = np.sum((near - c) ** 2, axis=1) <= r * r
    return out


def triangles_in_sphere(triangles, center, radius: float) -> np.ndarray:
    """Which triangles lie entirely inside a closed ball: (N,) bool (the ball is convex)."""
    tri = _as_triangles(triangles)
    c = np.asarray(center, np.float64).reshape(3)
    return np.all(np.sum((tri - c) ** 2, axis=2) <= float(radius) ** 2, axis=1)
