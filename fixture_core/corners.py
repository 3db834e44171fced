"""Per-face quantities of a large mesh from its corners, one coordinate column at a time.

Loading a part needs, for every face, two different cross products (the part's
``(b - a) x (c - a)`` for areas, trimesh's ``(b - a) x (c - b)`` for the mass integrals),
the signed volume of its tetrahedron with the origin, and the mass integrals; the contact set
then needs trimesh's face areas and each face's longest edge. Written on the ``(F, 3, 3)``
triangles, each of these gathers the corners again and makes several ``(F, 3)`` or
``(F, 3, 3)`` temporaries (on a 1,000,000-triangle part: 72 MB arrays, page-faulted anew
every time). Here the nine corner columns ``corner[k][j] = vertices[faces[:, k], j]`` are
gathered once, with ``np.take`` (half the time of fancy indexing), and every quantity is
computed on (F,) columns.

Every function returns the same bits as the expression it replaces (named in its
docstring): the same elementwise operations in the same order, and sums in the order numpy
takes for the original array. ``tests/test_corners.py`` checks each against the original
expression.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Corners"]


def _cross(u, v):
    """``np.cross`` of two (F, 3) arrays given as three columns each: numpy's operations
    (``u1 v2 - u2 v1``, ...), so the same bits."""
    return [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]


def _sub(a, b):
    return [x - y for x, y in zip(a, b, strict=True)]


def _row_norm(c):
    """``np.linalg.norm(x, axis=1)`` of an (F, 3) array given as columns: numpy squares and
    reduces each row left to right, ``sqrt((x0 x0 + x1 x1) + x2 x2)``."""
    s = c[0] * c[0]
    s += c[1] * c[1]
    s += c[2] * c[2]
    return np.sqrt(s, out=s)


class Corners:
    """The corners of a mesh's faces as nine (F,) float64 columns.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64

    Attributes
    ----------
    c : list of 3 lists of 3 (F,) float64
        ``c[k][j]`` is coordinate ``j`` of corner ``k`` of every face.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        vertices = np.asarray(vertices, np.float64)
        faces = np.asarray(faces, np.int64)
        cols = [np.ascontiguousarray(vertices[:, j]) for j in range(3)]
        self._part_cross = self._trimesh_area = None
        self.c = []
        for k in range(3):
            f = np.ascontiguousarray(faces[:, k])
            self.c.append([np.take(col, f) for col in cols])
        self.n = len(faces)
        # The (9, F) block of compiled corners (Corners.compiled) and its kernels.
        self._cols = self._kernels = self._volume_terms = self._extents = None

    @classmethod
    def compiled(cls, vertices: np.ndarray, faces: np.ndarray, kernels) -> tuple:
        """The corners and the part's face areas (``area(part_cross())``) by one compiled
        pass (:func:`fixture_core.loadkernel.corner_columns`: the same bits).

        Returns
        -------
        corners : Corners
        area : (F,) float64
        """
        cols, cross, area = kernels.corner_columns(np.ascontiguousarray(vertices, np.float64),
                                                   np.ascontiguousarray(faces, np.int64))
        out = object.__new__(cls)
        out.c = [[cols[3 * k + j] for j in range(3)] for k in range(3)]
        out._part_cross = [cross[j] for j in range(3)]
        out._trimesh_area = None
        out._cols, out.n = cols, len(faces)
        out._kernels, out._volume_terms, out._extents = kernels, None, None
        return out, area

    def subset(self, keep: np.ndarray) -> Corners:
        """The corners of the faces ``keep`` ((F,) bool) selects, in order."""
        out = object.__new__(Corners)
        out.c = [[col[keep] for col in corner] for corner in self.c]
        out._part_cross = out._trimesh_area = out._cols = None
        out._kernels = out._volume_terms = out._extents = None
        out.n = int(np.count_nonzero(keep))
        return out

    def part_cross(self) -> list:
        """``np.cross(v[f1] - v[f0], v[f2] - v[f0])`` (the part's areas, the contact set's
        normals), as 3 (F,) columns; computed once."""
        if self._part_cross is None:
            c0, c1, c2 = self.c
            self._part_cross = _cross(_sub(c1, c0), _sub(c2, c0))
        return self._part_cross

    def centroids(self) -> np.ndarray:
        """(F, 3) float64: ``(a + b + c) / 3`` as the contact set computes it (sums in
        corner order, then the division)."""
        if self._cols is not None:
            return self._compiled_extents()[0]
        out = np.empty((self.n, 3))
        for j in range(3):
            s = self.c[0][j] + self.c[1][j]
            s += self.c[2][j]
            s /= 3.0
            out[:, j] = s
        return out

    def _compiled_extents(self) -> tuple:
        """Compiled corners: the centroids and longest edges from one pass (the same
        bits, :func:`fixture_core.loadkernel.centroids_and_longest`); each asked once."""
        if self._extents is None:
            self._extents = self._kernels.centroids_and_longest(self._cols)
        return self._extents

    def trimesh_cross(self) -> list:
        """``trimesh.triangles.cross(triangles)``: ``(b - a) x (c - b)``, as 3 (F,) columns."""
        c0, c1, c2 = self.c
        return _cross(_sub(c1, c0), _sub(c2, c1))

    def trimesh_area(self, crosses: list | None = None) -> np.ndarray:
        """(F,) float64: ``mesh.area_faces`` (``sqrt((cross ** 2).sum(1)) / 2``); kept once
        computed (:meth:`mass` computes it from the crosses it has)."""
        if self._trimesh_area is None:
            area = _row_norm(self.trimesh_cross() if crosses is None else crosses)
            area /= 2.0
            self._trimesh_area = area
        return self._trimesh_area

    @staticmethod
    def area(cross: list) -> np.ndarray:
        """(F,) float64: ``0.5 * np.linalg.norm(cross, axis=1)`` of a column cross product."""
        return 0.5 * _row_norm(cross)

    def longest_edges(self) -> np.ndarray:
        """(F,) float64: :func:`fixture_core.contacts.longest_edges` of the triangles (the
        norm of each ``corner[k + 1] - corner[k]``, the maximum of the three)."""
        if self._cols is not None:
            return self._compiled_extents()[1]
        longest = None
        for k in range(3):
            e = _row_norm(_sub(self.c[(k + 1) % 3], self.c[k]))
            longest = e if longest is None else np.maximum(longest, e, out=longest)
        return longest

    def mass(self):
        """Volume and centre of mass of a closed mesh, as ``mesh.mass_properties`` gives them
        (:func:`trimesh.triangles.mass_properties` without its inertia integrals).

        Corners made by :meth:`compiled` take the integrands and areas from one compiled pass
        of their kernels (:mod:`fixture_core.loadkernel`), summed here as below.

        Returns
        -------
        volume : float
        center_of_mass : (3,) float64
        """
        F = self.n
        # trimesh's offset: the centre of the box of every tenth triangle, against
        # cancellation (minima and maxima are exact, so the same from the columns).
        step = F // 10 + 1
        sample = [np.concatenate([self.c[k][j][::step] for k in range(3)]) for j in range(3)]
        offset = (np.array([s.min() for s in sample]) + np.array([s.max() for s in sample])) / 2.0
        if self._cols is not None:
            terms, self._trimesh_area = self._kernels.mass_terms(self._cols, offset)
            sums = [float(np.sum(t)) for t in terms]
            integrated = np.array(sums) / np.array([6, 24, 24, 24], dtype=np.float64)
            volume = integrated[0]
            return volume, integrated[1:4] / volume + offset
        crosses = self.trimesh_cross()
        self.trimesh_area(crosses)  # the contact set's face areas, while the crosses exist
        sums = []
        for j in range(3):
            # trimesh's subexpressions on the offset triangles, per coordinate:
            # f1 = t0 + t1 + t2, f2 = (t0^2 + t1^2 + t0 t1) + t2 f1, times the cross.
            t0 = self.c[0][j] - offset[j]
            t1 = self.c[1][j] - offset[j]
            t2 = self.c[2][j] - offset[j]
            f1 = t0 + t1
            f1 += t2
            if j == 0:
                # integral[0] = crosses[:, 0] * f1[:, 0], summed pairwise over a row.
                sums.append(float(np.sum(crosses[0] * f1)))
            f2 = np.square(t0)
            f2 += np.square(t1)
            t0 *= t1
            f2 += t0
            t2 *= f1
            f2 += t2
            f2 *= crosses[j]
            sums.append(float(np.sum(f2)))
        integrated = np.array(sums) / np.array([6, 24, 24, 24], dtype=np.float64)
        volume = integrated[0]
        return volume, integrated[1:4] / volume + offset

    def circumradii(self, centroids: np.ndarray) -> np.ndarray:
        """(F,) float64: :func:`fixture_core.extent.circumradii` of these triangles about
        ``centroids`` ((F, 3)): per corner ``einsum("ij,ij->i", d, d)`` of ``d = corner -
        centroid`` (in einsum's order, as :meth:`six_volumes`), the largest, its root."""
        far = None
        for k in range(3):
            d = [self.c[k][j] - centroids[:, j] for j in range(3)]
            sq = d[0] * d[0]
            sq += d[2] * d[2]
            sq += d[1] * d[1]
            sq += 0.0
            far = sq if far is None else np.maximum(far, sq, out=far)
        return np.sqrt(far, out=far)

    def six_volumes(self) -> np.ndarray:
        """(F,) float64: ``np.einsum("ij,ij->i", t0, np.cross(t1, t2))``, six times each
        face's signed tetrahedron volume with the origin.

        numpy's einsum adds a 3-term row as ``((0 + p0) + p2) + p1`` (its SIMD lanes from a
        zero accumulator): the same order here, with the zero added last (which gives the
        same bits: it only turns a -0.0 sum into 0.0).
        """
        if self._cols is not None:
            # Compiled corners: with the centroid's sums, in one pass (the same bits).
            if self._volume_terms is None:
                self._volume_terms = self._kernels.volume_terms(self._cols)
            return self._volume_terms[0]
        c0, c1, c2 = self.c
        cr = _cross(c1, c2)
        s = c0[0] * cr[0]
        s += c0[2] * cr[2]
        s += c0[1] * cr[1]
        s += 0.0
        return s

    def solid_centroid(self, six_vol: np.ndarray) -> np.ndarray:
        """(3,) float64: ``(six_vol[:, None] * tri.sum(1)).sum(0) / (4 * six_vol.sum())``.

        ``tri.sum(1)`` adds the corners in order; ``.sum(0)`` of an (F, 3) array runs down
        each column sequentially (not pairwise), which ``np.cumsum``'s last value repeats.
        """
        if self._volume_terms is not None and six_vol is self._volume_terms[0]:
            return self._volume_terms[1] / (4.0 * six_vol.sum())
        total = []
        for j in range(3):
            s = self.c[0][j] + self.c[1][j]
            s += self.c[2][j]
            s *= six_vol
            total.append(np.cumsum(s)[-1])
        return np.array(total) / (4.0 * six_vol.sum())
