"""Compiled linear passes of a solve over a large contact set, bit for bit numpy's.

On a million candidates two numpy expressions of the solve cost about 0.1 s each, mostly
in temporaries: the contact wrenches ``(n, (p - c) x n / L)`` (:func:`fixture_core.wrench.
wrenches`: ``np.cross`` copies its operands, ``np.hstack`` the result) and the regions'
distance lower bounds ``|centroid - p| - radius`` (:func:`fixture_core.extent.max_moves`,
an (N, 3) difference and an einsum per region); the unrefined contact set's neighbour
table (:func:`fixture_core.edges.edge_pair_csr`) costs a few hundredths. Here each is one pass that writes only its
output, with numpy's elementwise operations in numpy's order (no fastmath: every operation
rounds as numpy's does).

:func:`fixture_core.compiled.compiled` hands this module out only for large inputs in
processes where numba is already loaded (a search ran, or the service's forkserver
preloaded the kernels): the API process, which computes regions for a new alpha, never
loads numba for it. ``tests/test_load_kernel.py``
compares each kernel with the numpy expression.
"""

from __future__ import annotations

import numpy as np
from numba import types as _t

from .swapkernel import _JIT, _cached_njit

__all__ = ["lower_bounds", "neighbour_rows", "wrenches"]

_M = _t.Array(_t.float64, 2, "C")
_MA = _t.Array(_t.float64, 2, "A")  # a column slice of a larger array
_V = _t.Array(_t.float64, 1, "C")


@_cached_njit([_M(a, b, _V, _t.float64) for a in (_M, _MA) for b in (_M, _MA)], **_JIT)
def wrenches(points, normals, center, torque_scale):  # pragma: no cover - compiled
    """(N, 6): ``np.hstack([normals, np.cross(points - center, normals) / torque_scale])``
    (np.cross's products and differences: ``a1 b2 - a2 b1``, ...)."""
    n = points.shape[0]
    out = np.empty((n, 6))
    for i in range(n):
        a0 = points[i, 0] - center[0]
        a1 = points[i, 1] - center[1]
        a2 = points[i, 2] - center[2]
        n0, n1, n2 = normals[i, 0], normals[i, 1], normals[i, 2]
        out[i, 0] = n0
        out[i, 1] = n1
        out[i, 2] = n2
        out[i, 3] = (a1 * n2 - a2 * n1) / torque_scale
        out[i, 4] = (a2 * n0 - a0 * n2) / torque_scale
        out[i, 5] = (a0 * n1 - a1 * n0) / torque_scale
    return out


@_cached_njit([_M(_M, _V, _M)], **_JIT)
def lower_bounds(centroids, radii, points):  # pragma: no cover - compiled
    """(n, N): ``sqrt(einsum("ij,ij->i", d, d)) - radii`` with ``d = centroids - points[k]``
    for each point ``k`` (einsum adds a 3-term row as ``((0 + p0) + p2) + p1``, see
    :meth:`fixture_core.corners.Corners.six_volumes`), in one pass over the centroids."""
    N = centroids.shape[0]
    out = np.empty((points.shape[0], N))
    for i in range(N):
        c0, c1, c2 = centroids[i, 0], centroids[i, 1], centroids[i, 2]
        r = radii[i]
        for k in range(points.shape[0]):
            d0 = c0 - points[k, 0]
            d1 = c1 - points[k, 1]
            d2 = c2 - points[k, 2]
            sq = d0 * d0 + d2 * d2
            sq += d1 * d1
            sq += 0.0
            out[k, i] = np.sqrt(sq) - r
    return out


@_cached_njit("Tuple((boolean, int64[:, ::1]))(int64[::1], int64[::1], int64)", **_JIT)
def neighbour_rows(ea, eb, n):  # pragma: no cover - compiled
    """:func:`fixture_core.edges.edge_pair_csr`'s (n, 3) neighbour table, each row sorted,
    and whether every face has three distinct neighbours (then the table is the CSR)."""
    rows = np.full((n, 3), -1, np.int64)
    for i in range(ea.shape[0]):
        a, b = ea[i], eb[i]
        rows[a // 3, a % 3] = b // 3
        rows[b // 3, b % 3] = a // 3
    full = True
    for f in range(n):
        x, y, z = rows[f, 0], rows[f, 1], rows[f, 2]
        lo, hi = min(x, y), max(x, y)
        rows[f, 2] = max(hi, z)
        hi = min(hi, z)
        rows[f, 0] = min(lo, hi)
        rows[f, 1] = max(lo, hi)
        if rows[f, 0] < 0 or rows[f, 1] == rows[f, 0] or rows[f, 2] == rows[f, 1]:
            full = False
    return full, rows
