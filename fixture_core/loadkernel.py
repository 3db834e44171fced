"""Compiled passes of :func:`fixture_core.part.load_part` for large meshes, bit for bit the
numpy path's results.

Loading a 1,000,000-triangle part in numpy costs about a second, most of it in passes over
3F corners and 3F edges that each make fresh (3F,) temporaries (page faults included): the
vertex merge's quantisation and hashed grouping (:func:`fixture_core.keys.unique_columns`),
the duplicate-face check, the edge words of :class:`fixture_core.edges.EdgeGroups`, and
the bodies' connected components. Each kernel here does one of them in one or two passes
that allocate only their outputs; the sorts stay numpy's (its SIMD sort is faster than
any compiled sort here):

- :func:`bounds`: finiteness and the per-coordinate minimum and maximum in one pass;
- :func:`merge`: each corner's grid cell (``rint((x - lo) / quantum)``, numpy's
  operations) grouped by an open-addressing hash table, equal cells compared exactly, so
  no collision check is needed afterwards; the distinct cells are then ordered
  lexicographically by :func:`fixture_core.keys.unique_columns`'s exact sorts;
- :func:`sorted_face_keys`: each face's repeated-vertex flag and its sorted vertex triple
  as one int64 (the duplicate check sorts them);
- :func:`edge_words` and :func:`closed_pairs`: the packed edge words EdgeGroups sorts, and
  the closed-surface reading of the sorted words;
- :func:`components`: the faces' connected components (sharing a vertex) by union-find;
- :func:`corner_columns`, :func:`mass_terms`, :func:`volume_terms` and
  :func:`centroids_and_longest`: the corner columns, cross products, areas, mass
  integrands, signed volumes, centroids and longest edges of
  :class:`fixture_core.corners.Corners`, each in one pass (numpy still takes the
  integrals' pairwise sums, so the same sums).

Every result is compared with the numpy path's in ``tests/test_load_kernel.py``. Only
:func:`fixture_core.part.part_from_triangles` imports this module, inside the function and
only where numba is already loaded (a search ran, or the service's forkserver preloaded
the kernels): no process imports numba for it, and the API process never loads it.
"""

from __future__ import annotations

import numpy as np
from numba import types as _t

from .swapkernel import _JIT, _cached_njit

#: The corners, as a caller's array may be: writeable or read-only (trimesh's cached
#: ``triangles``), C-contiguous float64.
_CORNERS = [_t.Array(_t.float64, 2, "C", readonly=ro) for ro in (False, True)]
_F8, _I8 = _t.Array(_t.float64, 1, "C"), _t.Array(_t.int64, 1, "C")

__all__ = ["bounds", "centroids_and_longest", "closed_pairs", "components", "corner_columns",
           "edge_words",
           "mass_terms", "merge", "sorted_face_keys", "volume_terms"]


@_cached_njit([_t.Tuple((_t.boolean, _F8, _F8))(c) for c in _CORNERS], **_JIT)
def bounds(flat):  # pragma: no cover - compiled
    """Whether every coordinate of ``flat`` ((n, 3)) is finite, and its column minima and
    maxima (meaningful only when finite)."""
    lo = flat[0].copy()
    hi = flat[0].copy()
    finite = True
    for i in range(flat.shape[0]):
        for j in range(3):
            x = flat[i, j]
            if not np.isfinite(x):
                finite = False
            if x < lo[j]:
                lo[j] = x
            elif x > hi[j]:
                hi[j] = x
    return finite, lo, hi


@_cached_njit([_t.Tuple((_t.int64, _t.Array(_t.int64, 2, "C"), _I8, _I8))(
    c, _F8, _t.float64, _t.int64, _t.Array(_t.uint64, 1, "C")) for c in _CORNERS], **_JIT)
def merge(flat, lo, quantum, bits, mult):  # pragma: no cover - compiled
    """Group the corners ``flat`` ((n, 3)) by grid cell, in order of first occurrence.

    The cell of a corner is ``rint((x - lo) / quantum)`` per coordinate, as int64 (the
    numpy path's operations, so the same cells). A table of ``2 ** bits`` slots holds
    each distinct cell's number; a probe compares the cells themselves, so equal cells,
    and only they, share a number.

    Returns
    -------
    g : int
        Distinct cells; -1 when they would fill more than half the table (the caller
        retries with a larger one).
    cells : (n, 3) int64
        The distinct cells in rows ``0 .. g - 1``.
    first : (n,) int64
        The first corner of each distinct cell, in rows ``0 .. g - 1`` (increasing).
    ids : (n,) int64
        The distinct cell of each corner.
    """
    n = flat.shape[0]
    size = np.int64(1) << bits
    mask = size - 1
    limit = size // 2
    table = np.full(size, -1, np.int32)  # half the cache lines of int64 (n < 2 ** 31)
    cells = np.empty((n, 3), np.int64)
    first = np.empty(n, np.int64)
    ids = np.empty(n, np.int64)
    shift = np.uint64(64 - bits)
    g = 0
    for i in range(n):
        k0 = np.int64(np.rint((flat[i, 0] - lo[0]) / quantum))
        k1 = np.int64(np.rint((flat[i, 1] - lo[1]) / quantum))
        k2 = np.int64(np.rint((flat[i, 2] - lo[2]) / quantum))
        h = (np.uint64(k0) * mult[0]) ^ (np.uint64(k1) * mult[1]) ^ (np.uint64(k2) * mult[2])
        s = np.int64((h * mult[3]) >> shift)
        while True:
            t = table[s]
            if t < 0:
                if g >= limit:
                    return -1, cells, first, ids
                table[s] = np.int32(g)
                cells[g, 0] = k0
                cells[g, 1] = k1
                cells[g, 2] = k2
                first[g] = i
                ids[i] = g
                g += 1
                break
            if cells[t, 0] == k0 and cells[t, 1] == k1 and cells[t, 2] == k2:
                ids[i] = t
                break
            s = (s + 1) & mask
    return g, cells, first, ids


@_cached_njit("Tuple((boolean[::1], int64[::1]))(int64[:, ::1], int64)", **_JIT)
def sorted_face_keys(faces, nv):  # pragma: no cover - compiled
    """Each face's repeated-vertex flag, and the faces without one as the int64
    ``(low nv + mid) nv + high`` of their sorted vertex indices (in face order; distinct
    triples give distinct keys when ``nv ** 3`` fits in 63 bits)."""
    F = faces.shape[0]
    repeated = np.empty(F, np.bool_)
    keys = np.empty(F, np.int64)
    m = 0
    for f in range(F):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        rep = a == b or b == c or a == c
        repeated[f] = rep
        if not rep:
            low = min(min(a, b), c)
            high = max(max(a, b), c)
            keys[m] = (low * nv + (a + b + c - low - high)) * nv + high
            m += 1
    return repeated, keys[:m]


@_cached_njit("int64[::1](int64[:, ::1], int64, int64)", **_JIT)
def edge_words(faces, nv, b):  # pragma: no cover - compiled
    """:class:`fixture_core.edges.EdgeGroups`' words ``((lo nv + hi) << (b + 1)) | (tail <
    head) << b | e`` of the directed edges ``e = 3 f + k`` (corner k to k + 1)."""
    F = faces.shape[0]
    out = np.empty(3 * F, np.int64)
    for f in range(F):
        for k in range(3):
            t = faces[f, k]
            h = faces[f, (k + 1) % 3]
            e = 3 * f + k
            w = (min(t, h) * nv + max(t, h)) << (b + 1)
            if t < h:
                w |= np.int64(1) << b
            out[e] = w | e
    return out


@_cached_njit("Tuple((boolean, boolean, int64[::1], int64[::1], int64[::1]))"
              "(int64[::1], int64)", **_JIT)
def closed_pairs(packed, b):  # pragma: no cover - compiled
    """The closed-surface reading of sorted edge words (EdgeGroups' shortcut).

    Returns whether every key appears exactly twice (words 2i and 2i + 1 share a key, 2i + 1
    and 2i + 2 do not), whether each pair runs opposite ways (direction bits differ), and
    when closed the pairs' lower and higher edge index and their keys (increasing).
    """
    n = packed.shape[0]
    E = n // 2
    above = np.int64(1) << (b + 1)
    dbit = np.int64(1) << b
    index = dbit - 1
    empty = np.empty(0, np.int64)
    consistent = True
    for i in range(E):
        x = packed[2 * i] ^ packed[2 * i + 1]
        if x >= above:
            return False, False, empty, empty, empty
        if not x & dbit:
            consistent = False
        if i + 1 < E and (packed[2 * i + 1] ^ packed[2 * i + 2]) < above:
            return False, False, empty, empty, empty
    lo = np.empty(E, np.int64)
    hi = np.empty(E, np.int64)
    keys = np.empty(E, np.int64)
    for i in range(E):
        a = packed[2 * i] & index
        c = packed[2 * i + 1] & index
        lo[i] = min(a, c)
        hi[i] = max(a, c)
        keys[i] = packed[2 * i] >> (b + 1)
    return True, consistent, lo, hi, keys


@_cached_njit("Tuple((int64, int64[::1]))(int64[:, ::1], int64)", **_JIT)
def components(faces, nv):  # pragma: no cover - compiled
    """Connected components of faces sharing a vertex: their count and each face's
    component (numbered in order of each component's first face)."""
    parent = np.arange(nv)
    for f in range(faces.shape[0]):
        for k in range(2):
            # Union of the roots of corners k and k + 1 (path halving).
            x = faces[f, k]
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            y = faces[f, k + 1]
            while parent[y] != y:
                parent[y] = parent[parent[y]]
                y = parent[y]
            if x != y:
                if x < y:
                    parent[y] = x
                else:
                    parent[x] = y
    label = np.full(nv, -1, np.int64)
    out = np.empty(faces.shape[0], np.int64)
    count = 0
    for f in range(faces.shape[0]):
        x = faces[f, 0]
        while parent[x] != x:
            x = parent[x]
        if label[x] < 0:
            label[x] = count
            count += 1
        out[f] = label[x]
    return count, out


@_cached_njit(inline="always", **_JIT)
def _diff_cross(cols, f, p, q, r, t):  # pragma: no cover - compiled
    """``(c_p - c_q) x (c_r - c_t)`` of face ``f`` from the corner columns (np.cross's
    products and differences)."""
    u0 = cols[3 * p, f] - cols[3 * q, f]
    u1 = cols[3 * p + 1, f] - cols[3 * q + 1, f]
    u2 = cols[3 * p + 2, f] - cols[3 * q + 2, f]
    w0 = cols[3 * r, f] - cols[3 * t, f]
    w1 = cols[3 * r + 1, f] - cols[3 * t + 1, f]
    w2 = cols[3 * r + 2, f] - cols[3 * t + 2, f]
    return u1 * w2 - u2 * w1, u2 * w0 - u0 * w2, u0 * w1 - u1 * w0


@_cached_njit(inline="always", **_JIT)
def _norm3(x0, x1, x2):  # pragma: no cover - compiled
    """``np.linalg.norm`` of a 3-row: the squares summed in order, then the root."""
    s = x0 * x0
    s += x1 * x1
    s += x2 * x2
    return np.sqrt(s)


@_cached_njit("Tuple((float64[:, ::1], float64[:, ::1], float64[::1]))"
              "(float64[:, ::1], int64[:, ::1])", **_JIT)
def corner_columns(vertices, faces):  # pragma: no cover - compiled
    """:class:`fixture_core.corners.Corners`' nine columns, its ``part_cross`` and the
    part's face areas in one pass: ``cols[3 k + j]`` is coordinate j of corner k, ``cross``
    is ``(c1 - c0) x (c2 - c0)`` (np.cross's operations), ``area`` is ``0.5 |cross|`` (the
    squares summed in order, as ``np.linalg.norm(axis=1)``)."""
    F = faces.shape[0]
    cols = np.empty((9, F))
    cross = np.empty((3, F))
    area = np.empty(F)
    for f in range(F):
        for k in range(3):
            v = faces[f, k]
            for j in range(3):
                cols[3 * k + j, f] = vertices[v, j]
        x0, x1, x2 = _diff_cross(cols, f, 1, 0, 2, 0)
        cross[0, f] = x0
        cross[1, f] = x1
        cross[2, f] = x2
        area[f] = 0.5 * _norm3(x0, x1, x2)
    return cols, cross, area


@_cached_njit("Tuple((float64[:, ::1], float64[::1]))(float64[:, ::1], float64[::1])", **_JIT)
def mass_terms(cols, offset):  # pragma: no cover - compiled
    """The four integrands :meth:`fixture_core.corners.Corners.mass` sums (each row summed
    by numpy afterwards, so the same sums) and trimesh's face areas, from the corner
    columns ``cols`` ((9, F), as :func:`corner_columns`) and trimesh's ``offset``.

    Per face, with trimesh's cross ``x = (c1 - c0) x (c2 - c1)`` and ``t_k = c_k - offset``
    per coordinate: ``x_0 f1_0`` and ``(((t0^2 + t1^2) + t0 t1) + t2 f1) x_j`` for each
    coordinate j, ``f1 = (t0 + t1) + t2``; the area is ``|x| / 2``.
    """
    F = cols.shape[1]
    terms = np.empty((4, F))
    area = np.empty(F)
    for f in range(F):
        x = _diff_cross(cols, f, 1, 0, 2, 1)
        area[f] = _norm3(x[0], x[1], x[2]) / 2.0
        for j in range(3):
            t0 = cols[j, f] - offset[j]
            t1 = cols[3 + j, f] - offset[j]
            t2 = cols[6 + j, f] - offset[j]
            f1 = t0 + t1
            f1 += t2
            if j == 0:
                terms[0, f] = x[0] * f1
            f2 = t0 * t0
            f2 += t1 * t1
            f2 += t0 * t1
            f2 += t2 * f1
            terms[1 + j, f] = f2 * x[j]
    return terms, area


@_cached_njit("Tuple((float64[::1], float64[::1]))(float64[:, ::1])", **_JIT)
def volume_terms(cols):  # pragma: no cover - compiled
    """:meth:`fixture_core.corners.Corners.six_volumes` and the three sums of
    :meth:`~fixture_core.corners.Corners.solid_centroid` in one pass over the corner
    columns ((9, F), as :func:`corner_columns`).

    ``six[f] = c0 . (c1 x c2)`` with einsum's order (``((0 + p0) + p2) + p1``), and
    ``sums[j]`` is the sequential sum (np.cumsum's last value) of ``((c0_j + c1_j) + c2_j)
    six[f]``.
    """
    F = cols.shape[1]
    six = np.empty(F)
    sums = np.zeros(3)
    for f in range(F):
        a0, a1, a2 = cols[0, f], cols[1, f], cols[2, f]
        b0, b1, b2 = cols[3, f], cols[4, f], cols[5, f]
        c0, c1, c2 = cols[6, f], cols[7, f], cols[8, f]
        s = a0 * (b1 * c2 - b2 * c1)
        s += a2 * (b0 * c1 - b1 * c0)
        s += a1 * (b2 * c0 - b0 * c2)
        s += 0.0
        six[f] = s
        for j in range(3):
            t = cols[j, f] + cols[3 + j, f]
            t += cols[6 + j, f]
            t *= s
            # np.cumsum starts from the first term itself (not 0.0 + it: the sign of a
            # zero sum is kept).
            sums[j] = t if f == 0 else sums[j] + t
    return six, sums


@_cached_njit("Tuple((float64[:, ::1], float64[::1]))(float64[:, ::1])", **_JIT)
def centroids_and_longest(cols):  # pragma: no cover - compiled
    """:meth:`fixture_core.corners.Corners.centroids` ((F, 3): ``((a + b) + c) / 3``) and
    :meth:`~fixture_core.corners.Corners.longest_edges` ((F,): the largest ``|c_{k+1} -
    c_k|``, squares summed in order) from the corner columns ((9, F)), in one pass."""
    F = cols.shape[1]
    points = np.empty((F, 3))
    longest = np.empty(F)
    for f in range(F):
        for j in range(3):
            s = cols[j, f] + cols[3 + j, f]
            s += cols[6 + j, f]
            points[f, j] = s / 3.0
        best = 0.0
        for k in range(3):
            n = 3 * ((k + 1) % 3)
            e = _norm3(cols[n, f] - cols[3 * k, f], cols[n + 1, f] - cols[3 * k + 1, f],
                       cols[n + 2, f] - cols[3 * k + 2, f])
            best = e if k == 0 else max(best, e)
        longest[f] = best
    return points, longest
