"""The edges of a mesh's faces, grouped once: watertight, consistently wound, open faces.

:func:`fixture_core.part.load_part` needs to know whether the surface is closed (every edge
in exactly two faces, trimesh's ``is_watertight``), whether it is consistently wound (the
two faces of each edge run it opposite ways, ``is_winding_consistent``), which faces touch
an open or badly wound edge (the bodies' watertightness), and the two faces of each edge
(the unrefined contact set's adjacency). All of it comes from one sort of the 3F directed
edges packed as ``(undirected key, direction, edge index)`` int64 words; for a closed
surface (the usual part) the sorted words answer everything directly, and the grouping
into ranks and counts is only done for open or non-manifold surfaces.

The contact set's adjacency (faces sharing an edge) is built here too, from such pairs of
edges: :func:`edge_adjacency` for a refined mesh, :func:`edge_pair_csr` from the pairs a
load found.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .compiled import compiled, writeable
from .keys import dense_rank

__all__ = ["EdgeGroups", "edge_adjacency", "edge_pair_csr"]


class EdgeGroups:
    """The edges of faces ``(F, 3)``, grouped once: watertight, consistent, open faces.

    Edge ``3 f + k`` runs from corner ``k`` to ``k + 1`` of face ``f``.

    Parameters
    ----------
    faces : (F, 3) int64
        Vertex indices, no repeated vertex within a face.

    Attributes
    ----------
    watertight : bool
        Every edge in exactly two faces.
    consistent : bool
        Every edge of two faces runs opposite ways in them.
    tail, head : (3F,) int64
        The ends of each directed edge.
    """

    def __init__(self, faces: np.ndarray, kernels=None):
        self.n_faces = len(faces)
        self._group = self._head = None
        if not len(faces):
            self.watertight = self.consistent = False
            return
        faces = np.ascontiguousarray(faces)
        # Edge 3 f + k runs from tail[3 f + k] to head[3 f + k].
        self._faces = faces
        tail = self.tail = faces.ravel()
        nv = int(faces.max()) + 1
        n = 3 * len(faces)
        b = max(int(n - 1).bit_length(), 1)
        # Key, direction and edge index in one word, one sort (as keys.dense_rank). A closed
        # surface shows in the sorted words without grouping them: every key appears exactly
        # twice, i.e. words 2i and 2i + 1 share a key and words 2i + 1 and 2i + 2 do not;
        # and it is consistently wound when the two copies of each edge run opposite ways
        # (their direction bits differ).
        fits = int(nv * nv - 1).bit_length() + b + 1 <= 63 and n % 2 == 0
        if fits and kernels is not None and faces.dtype == np.int64:
            # The same words and the same reading, compiled (fixture_core.merge).
            packed = kernels.edge_words(faces, nv, b)
            packed.sort()
            closed, consistent, a, c, keys = kernels.closed_pairs(packed, b)
            del packed
            if closed:
                self._closed(consistent, (a, c), keys, nv)
                return
            fits = False
        head = self.head
        key = np.minimum(tail, head)
        spare = np.maximum(tail, head)
        key *= nv
        key += spare
        if fits:
            # In place where it can be: every fresh array of 3F words costs page faults.
            packed = np.left_shift(key, b + 1, out=spare)
            np.bitwise_or(packed, 1 << b, out=packed, where=tail < head)
            packed |= np.arange(n, dtype=np.int64)
            packed.sort()
            above = np.int64(1 << (b + 1))  # words at or above differ in their keys
            pair = np.bitwise_xor(packed[0::2], packed[1::2])
            if (not np.any(pair >= above)
                    and bool(np.all(np.bitwise_xor(packed[1:-1:2], packed[2::2]) >= above))):
                consistent = bool(np.all(pair & (1 << b)))
                del pair
                # The two edges of each pair, lower index first (as the grouping gives them).
                a, c = (e & ((1 << b) - 1) for e in (packed[0::2], packed[1::2]))
                self._closed(consistent, (np.minimum(a, c), np.maximum(a, c)),
                             packed[0::2] >> (b + 1), nv)
                return
            del packed, pair
        self._grouped(key, nv)

    @property
    def head(self) -> np.ndarray:
        """(3F,) int64: the end of each directed edge (made when first asked for)."""
        if self._head is None:
            head = np.empty_like(self._faces)
            head[:, :2] = self._faces[:, 1:]
            head[:, 2] = self._faces[:, 0]
            self._head = head.ravel()
        return self._head

    @head.setter
    def head(self, value: np.ndarray):
        self._head = value

    def _closed(self, consistent: bool, pairs: tuple, keys: np.ndarray, nv: int):
        """A closed surface: its winding verdict, edge pairs and sorted edge keys."""
        self.watertight = True
        self.consistent = consistent
        self._pairs = pairs
        self._keys = keys  # each edge's key, increasing
        self._nv = nv

    def vertex_graph(self):
        """The (V, V) vertex graph of a closed surface as a CSR matrix, or None when the
        surface is not closed.

        Row ``u`` lists the vertices ``v > u`` that share an edge with ``u``, in order:
        the sorted edge keys ``u * nv + v`` are already that matrix's entries. Its weak
        components are the bodies' (faces sharing a vertex).
        """
        keys = getattr(self, "_keys", None)
        if keys is None:
            return None
        nv = self._nv
        indptr = np.zeros(nv + 1, np.int64)
        np.cumsum(np.bincount(keys // nv, minlength=nv), out=indptr[1:])
        return sp.csr_array((np.ones(len(keys), np.int8), keys % nv, indptr), shape=(nv, nv))

    def _grouped(self, key: np.ndarray, nv: int):
        tail, head = self.tail, self.head
        self._group, first, self.counts, order = dense_rank(key, nv * nv, return_order=True)
        del key
        # Every edge in exactly two faces (trimesh's is_watertight).
        self.watertight = bool(np.all(self.counts == 2))
        # Every edge of two faces runs opposite ways in them (trimesh's
        # is_winding_consistent); a pair's members are consecutive in the sorted order.
        pair = self.counts == 2
        at = (np.cumsum(self.counts) - self.counts)[pair]
        a, b = order[at], order[at + 1]
        self.consistent = bool(np.all(head[a] == tail[b]))
        self._pairs = (a, b)  # the two edges of each edge of two faces

    def edge_pairs(self) -> np.ndarray:
        """(E, 2) int64: the two edges (``3 f + k``) of each edge of two faces, lower
        edge index first, in key order.

        Flips keep the undirected edges, so the faces (``edge // 3``) of each pair hold
        after any winding repair (the slot ``edge % 3`` is that of the unflipped face).
        """
        return np.stack(self._pairs, axis=1)

    def splits(self, marked: np.ndarray) -> bool:
        """Whether some edge of two faces has one ``marked`` ((F,) bool) and one not."""
        a, b = self._pairs
        return bool(np.any(marked[a // 3] != marked[b // 3]))

    def open_faces(self) -> np.ndarray:
        """(F,) float: 1 where a face has an edge not shared by exactly one opposite face."""
        if self._group is None:
            # Closed (every edge in two faces); consistent means each pair runs opposite
            # ways, i.e. one forward copy each: no open face.
            if self.consistent:
                return np.zeros(self.n_faces)
            nv = int(self.tail.max()) + 1  # (every vertex is some edge's tail)
            key = np.minimum(self.tail, self.head) * nv + np.maximum(self.tail, self.head)
            self._grouped(key, nv)
        forward = np.bincount(self._group, self.tail < self.head, len(self.counts))
        bad = (self.counts != 2) | (forward != 1)
        return bad[self._group].reshape(-1, 3).any(axis=1).astype(np.float64)


def edge_adjacency(faces: np.ndarray) -> sp.csr_array:
    """(N, N) boolean adjacency of faces that share an edge (manifold edges only)."""
    n = len(faces)
    faces = np.asarray(faces, np.int64)
    nv = int(faces.max()) + 1 if n else 1
    # Edge 3 f + k joins corners k and k + 1 of face f, as one key lo * nv + hi.
    a = faces.ravel()
    b = np.empty_like(faces)
    b[:, :2] = faces[:, 1:]  # faces[:, _NEXT] without the fancy index
    b[:, 2] = faces[:, 0]
    b = b.ravel()
    keys = np.minimum(a, b)
    keys *= nv
    keys += np.maximum(a, b)
    del a, b
    e, o = _sorted_with_owner(keys, nv * nv, owner=False)
    if (len(e) % 2 == 0 and np.array_equal(e[0::2], e[1::2])
            and not np.any(e[1:-1:2] == e[2::2])):
        # A closed surface: every edge twice, the pairs are the sorted neighbours.
        return edge_pair_csr(o[0::2], o[1::2], n)
    same = e[1:] == e[:-1]
    # An edge shared by exactly two faces: a run of length 2 in the sorted list.
    start = np.flatnonzero(same)
    ok = np.ones(len(start), bool)
    ok &= np.r_[True, ~same[:-1]][start]  # the run starts here
    ok &= ~np.r_[same[1:], False][start]  # and has length 2
    return edge_pair_csr(o[start[ok]], o[start[ok] + 1], n)


def edge_pair_csr(ea: np.ndarray, eb: np.ndarray, n: int) -> sp.csr_array:
    """The (n, n) boolean adjacency of faces joined by the edge pairs ``(ea, eb)``.

    Parameters
    ----------
    ea, eb : (E,) int64
        Edge indices ``3 f + k`` (corner ``k`` to ``k + 1`` of face ``f``); each edge in
        at most one pair.
    n : int
        Faces.

    Returns
    -------
    scipy.sparse.csr_array
        Canonical form (sorted column indices, no duplicates: two faces sharing two edges
        give one entry), what ``csr_array((data, (rows, cols)))`` of the symmetric pairs
        gives. A face has at most three neighbours, one per edge slot, so the rows come
        from an (n, 3) table sorted by a three-element network instead of a sort of all
        entries.
    """
    kernels = compiled("passkernel", n)
    ea_c, eb_c = np.ascontiguousarray(ea, np.int64), np.ascontiguousarray(eb, np.int64)
    if kernels is not None and writeable(ea_c, eb_c):
        # The same table and verdict in two passes (fixture_core.passkernel).
        full, rows = kernels.neighbour_rows(ea_c, eb_c, n)
    else:
        nbr = np.full(3 * n, -1, np.int64)
        nbr[ea] = eb // 3
        nbr[eb] = ea // 3
        nbr = nbr.reshape(n, 3)
        lo, hi = np.minimum(nbr[:, 0], nbr[:, 1]), np.maximum(nbr[:, 0], nbr[:, 1])
        rows = np.empty_like(nbr)
        np.maximum(hi, nbr[:, 2], out=rows[:, 2])
        np.minimum(hi, nbr[:, 2], out=hi)
        np.minimum(lo, hi, out=rows[:, 0])
        np.maximum(lo, hi, out=rows[:, 1])
        del nbr, lo, hi
        full = (np.all(rows[:, 0] >= 0) and not np.any(rows[:, 1] == rows[:, 0])
                and not np.any(rows[:, 2] == rows[:, 1]))
    if full:
        # Three distinct neighbours each (a closed surface): the table is the CSR.
        indices, indptr = rows.reshape(-1), np.arange(0, 3 * n + 1, 3, dtype=np.int64)
        m = sp.csr_array((np.ones(len(indices), bool), indices, indptr), shape=(n, n))
        m.has_sorted_indices = True
        return m
    valid = rows >= 0  # no neighbour through that edge: -1, sorted first
    valid[:, 1:] &= rows[:, 1:] != rows[:, :-1]
    indptr = np.zeros(n + 1, np.int64)
    np.cumsum(np.count_nonzero(valid, axis=1), out=indptr[1:])
    indices = rows[valid]
    m = sp.csr_array((np.ones(len(indices), bool), indices, indptr), shape=(n, n))
    m.has_sorted_indices = True
    return m


def _sorted_with_owner(keys: np.ndarray, span: int, owner: bool = True):
    """``keys`` sorted stably, and the face (index // 3) each sorted key belongs to.

    Key and index share one int64 when they fit, so one ``np.sort`` replaces a stable
    ``argsort`` (several times slower); ties stay in index order either way. With
    ``owner=False`` the second array is the edge index itself, not its face.
    """
    n = len(keys)
    b = max(int(n - 1).bit_length(), 1)
    if int(span - 1).bit_length() + b <= 63:
        packed = np.left_shift(keys, b)
        packed |= np.arange(n, dtype=np.int64)
        packed.sort()
        index = packed & ((1 << b) - 1)
        if owner:
            index //= 3
        packed >>= b
        return packed, index
    order = np.argsort(keys, kind="stable")
    return keys[order], order // 3 if owner else order
