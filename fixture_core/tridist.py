"""Exact distances between triangles in space, vectorised over pairs.

Two triangles that do not meet are closest at a pair of points of which at least one is a
corner or both are on edges: so their distance is the least of the 9 edge-edge distances and
the 6 corner-to-other-triangle distances. Triangles that cross have distance 0, and in that
case an edge of one passes through the other (a crossing's two ends lie on edges), which a
segment-triangle test finds; coplanar overlaps show up as a crossing of edges or a corner
inside the other triangle, which the distances above already give as 0.

Used for ``min_distance`` between the regions of :mod:`fixture_core.regions`, where region
triangles are long slivers as often as not and centroid bounds are far too loose.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "point_segment_distance",
    "point_triangle_distance",
    "segment_segment_distance",
    "triangle_distance",
]

#: Pairs handled per block: the temporaries are (block, 9, 3) float64.
_BLOCK = 65_536


def _dot(a, b):
    return np.einsum("...k,...k->...", a, b)


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points to segments.

    Parameters
    ----------
    p, a, b : (..., 3) float64
        Points, and the ends of the segments (broadcast together).

    Returns
    -------
    (...,) float64
    """
    d = b - a
    dd = _dot(d, d)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(dd > 0, _dot(p - a, d) / np.where(dd > 0, dd, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * d), axis=-1)


def segment_segment_distance(p1, q1, p2, q2) -> np.ndarray:
    """Distance between segments ``p1 q1`` and ``p2 q2`` (Ericson, *Real-Time Collision
    Detection*, 5.1.9), degenerate segments (points) included.

    Parameters
    ----------
    p1, q1, p2, q2 : (..., 3) float64

    Returns
    -------
    (...,) float64
    """
    p1, q1, p2, q2 = np.broadcast_arrays(p1, q1, p2, q2)
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = _dot(d1, d1), _dot(d2, d2), _dot(d2, r)
    c, b = _dot(d1, r), _dot(d1, d2)
    tiny = 1e-300
    a_ok, e_ok = a > tiny, e > tiny
    safe_a, safe_e = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    # Non-parallel: the closest point of the infinite line 1 to line 2, clamped; parallel
    # (denom ~ 0): any s will do, 0 is taken, and t then decides.
    par = denom <= 1e-14 * a * e
    s = np.where(par, 0.0, np.clip((b * f - c * e) / np.where(par, 1.0, denom), 0.0, 1.0))
    t = (b * s + f) / safe_e
    lo, hi = t < 0.0, t > 1.0
    s = np.where(lo, np.clip(-c / safe_a, 0.0, 1.0), s)
    s = np.where(hi, np.clip((b - c) / safe_a, 0.0, 1.0), s)
    t = np.clip(t, 0.0, 1.0)
    # Degenerate cases: segment 1 a point, segment 2 a point, or both.
    s = np.where(~a_ok, 0.0, np.where(~e_ok, np.clip(-c / safe_a, 0.0, 1.0), s))
    t = np.where(~e_ok, 0.0, np.where(~a_ok, np.clip(f / safe_e, 0.0, 1.0), t))
    c1 = p1 + s[..., None] * d1
    c2 = p2 + t[..., None] * d2
    return np.linalg.norm(c1 - c2, axis=-1)


def _inside(x, a, b, c, n):
    """Whether ``x`` (in the plane of ``a b c``, normal ``n``) lies in the closed triangle."""
    return ((_dot(np.cross(b - a, x - a), n) >= 0) & (_dot(np.cross(c - b, x - b), n) >= 0)
            & (_dot(np.cross(a - c, x - c), n) >= 0))


def point_triangle_distance(p, a, b, c) -> np.ndarray:
    """Distance from points to triangles ``a b c``; degenerate triangles are their edges.

    Parameters
    ----------
    p, a, b, c : (..., 3) float64

    Returns
    -------
    (...,) float64
    """
    p, a, b, c = np.broadcast_arrays(p, a, b, c)
    n = np.cross(b - a, c - a)
    nn = _dot(n, n)
    flat = nn > 0
    h = np.where(flat, _dot(p - a, n) / np.sqrt(np.where(flat, nn, 1.0)), 0.0)
    foot = p - (h / np.sqrt(np.where(flat, nn, 1.0)))[..., None] * n
    over = flat & _inside(foot, a, b, c, n)
    edges = np.minimum.reduce([point_segment_distance(p, a, b), point_segment_distance(p, b, c),
                               point_segment_distance(p, c, a)])
    return np.where(over, np.abs(h), edges)


def _segment_crosses(p, q, a, b, c) -> np.ndarray:
    """Whether segment ``p q`` meets the plane of triangle ``a b c`` inside it (non-coplanar)."""
    n = np.cross(b - a, c - a)
    dp, dq = _dot(p - a, n), _dot(q - a, n)
    cross = (dp * dq <= 0) & (dp != dq)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(cross, dp / np.where(cross, dp - dq, 1.0), 0.0)
    x = p + t[..., None] * (q - p)
    return cross & (_dot(n, n) > 0) & _inside(x, a, b, c, n)


def triangle_distance(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Exact distance between triangles, pair by pair.

    Parameters
    ----------
    A, B : (m, 3, 3) float64
        Corners of the first and second triangle of each pair.

    Returns
    -------
    (m,) float64
        0 where they touch or cross.
    """
    A = np.asarray(A, np.float64).reshape(-1, 3, 3)
    B = np.asarray(B, np.float64).reshape(-1, 3, 3)
    out = np.empty(len(A))
    nxt = [1, 2, 0]
    for start in range(0, len(A), _BLOCK):
        a, b = A[start:start + _BLOCK], B[start:start + _BLOCK]
        # 9 edge pairs: edge i of a (corner i to i+1) with edge j of b.
        i, j = np.repeat(np.arange(3), 3), np.tile(np.arange(3), 3)
        ii, jj = np.array(nxt)[i], np.array(nxt)[j]
        d = segment_segment_distance(a[:, i], a[:, ii], b[:, j], b[:, jj]).min(axis=1)
        # 6 corners against the other triangle.
        d = np.minimum(d, point_triangle_distance(
            a, b[:, None, 0], b[:, None, 1], b[:, None, 2]).min(axis=1))
        d = np.minimum(d, point_triangle_distance(
            b, a[:, None, 0], a[:, None, 1], a[:, None, 2]).min(axis=1))
        # An edge through the other triangle's interior: they cross.
        e = np.arange(3)
        hit = _segment_crosses(a[:, e], a[:, nxt], b[:, None, 0], b[:, None, 1],
                               b[:, None, 2]).any(axis=1)
        hit |= _segment_crosses(b[:, e], b[:, nxt], a[:, None, 0], a[:, None, 1],
                                a[:, None, 2]).any(axis=1)
        out[start:start + _BLOCK] = np.where(hit, 0.0, d)
    return out
