"""The edges of a mesh's faces, grouped once: watertight, consistently wound, open faces.

:func:`fixture_core.part.load_part` needs to know whether the surface is closed (every edge
in exactly two faces, trimesh's ``is_watertight``), whether it is consistently wound (the
two faces of each edge run it opposite ways, ``is_winding_consistent``), which faces touch
an open or badly wound edge (the bodies' watertightness), and the two faces of each edge
(the unrefined contact set's adjacency). All of it comes from one sort of the 3F directed
edges packed as ``(undirected key, direction, edge index)`` int64 words; for a closed
surface (the usual part) the sorted words answer everything directly, and the grouping
into ranks and counts is only done for open or non-manifold surfaces.
"""

from __future__ import annotations

import numpy as np

from .keys import dense_rank

__all__ = ["EdgeGroups"]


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

    def __init__(self, faces: np.ndarray):
        self.n_faces = len(faces)
        self._group = None
        if not len(faces):
            self.watertight = self.consistent = False
            return
        faces = np.ascontiguousarray(faces)
        # Edge 3 f + k runs from tail[3 f + k] to head[3 f + k].
        tail = faces.ravel()
        head = np.empty_like(faces)
        head[:, :2] = faces[:, 1:]
        head[:, 2] = faces[:, 0]
        head = head.ravel()
        self.tail, self.head = tail, head
        nv = int(faces.max()) + 1
        forward = tail < head
        key = np.where(forward, tail, head)
        key *= nv
        key += np.where(forward, head, tail)
        n = len(key)
        b = max(int(n - 1).bit_length(), 1)
        if int(nv * nv - 1).bit_length() + b + 1 <= 63 and n % 2 == 0:
            # Key, direction and edge index in one word, one sort (as keys.dense_rank). A
            # closed surface shows in the sorted words without grouping them: every key
            # appears exactly twice, i.e. words 2i and 2i + 1 share a key and words 2i + 1
            # and 2i + 2 do not; and it is consistently wound when the two copies of each
            # edge run opposite ways (their direction bits differ).
            packed = np.left_shift(key, b + 1)
            packed |= np.left_shift(forward.view(np.uint8).astype(np.int64), b)
            packed |= np.arange(n, dtype=np.int64)
            packed.sort()
            hi = packed >> (b + 1)
            if (np.array_equal(hi[0::2], hi[1::2])
                    and not np.any(hi[1:-1:2] == hi[2::2])):
                del hi
                ends = packed[0::2], packed[1::2]
                self.watertight = True
                self.consistent = bool(np.all((ends[0] ^ ends[1]) & (1 << b)))
                # The two edges of each pair, lower index first (as the grouping gives them).
                a, c = (e & ((1 << b) - 1) for e in ends)
                self._pairs = (np.minimum(a, c), np.maximum(a, c))
                return
            del packed, hi
        self._grouped(key, nv)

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

    def face_pairs(self) -> np.ndarray:
        """(E, 2) int64: the faces of each edge of two faces, lower edge index first.

        Flips keep the undirected edges, so these hold after any winding repair.
        """
        a, b = self._pairs
        return np.stack([a // 3, b // 3], axis=1)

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
            nv = int(max(self.tail.max(), self.head.max())) + 1
            key = np.minimum(self.tail, self.head) * nv + np.maximum(self.tail, self.head)
            self._grouped(key, nv)
        forward = np.bincount(self._group, self.tail < self.head, len(self.counts))
        bad = (self.counts != 2) | (forward != 1)
        return bad[self._group].reshape(-1, 3).any(axis=1).astype(np.float64)
