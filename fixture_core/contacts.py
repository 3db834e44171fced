"""Contact set: the refined contact mesh, its candidate points, normals and neighbours.

Flat CAD faces arrive as a few huge triangles, which would offer a locator only their
centroids. The contact mesh splits every edge longer than ``h`` at its midpoint, repeatedly.
Splitting is decided per *edge*, not per triangle, so both triangles on an edge see the same
split: the result is conforming (no T-junctions) and neighbours are exactly the candidates
that share an edge, as the paper's region growth needs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import trimesh

from .corners import Corners, _row_norm
from .edges import edge_adjacency, edge_pair_csr
from .keys import dense_rank
from .part import Part
from .refinement import _MAX_ROUNDS, _short_children, refined_counts
from .tolerances import DEFAULT_TOLERANCES, Tolerances

__all__ = ["ContactSet", "build_contact_set", "refine", "refine_around", "refined_counts"]

_NEXT = np.array([1, 2, 0])


@dataclass(frozen=True)
class ContactSet:
    """Candidates of a part: one per triangle of the contact mesh.

    Attributes
    ----------
    vertices : (V, 3) float64
    faces : (N, 3) int64
        The contact mesh, wound outward; triangle ``k`` is candidate ``k``.
    points : (N, 3) float64
        Centroids.
    normals : (N, 3) float64
        Unit normals pointing *into* the part.
    areas : (N,) float64
    source_face : (N,) int64
        Index of the input file's triangle each candidate lies in.
    offerable : (N,) bool
        False for candidates on degenerate or sliver input triangles.
    adjacency : scipy.sparse.csr_array, (N, N) bool
        Candidates sharing an edge.
    max_edge : float
        The ``h`` used (``inf`` when the input was not refined).
    corners : Corners or None
        The part's corner columns when the candidates are the part's own triangles
        (unrefined), for the region extents' circumradii; None otherwise.
    """

    vertices: np.ndarray
    faces: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    areas: np.ndarray
    source_face: np.ndarray
    offerable: np.ndarray
    adjacency: sp.csr_array
    max_edge: float
    corners: Corners | None = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.faces)

    def to_trimesh(self) -> trimesh.Trimesh:
        """The contact mesh; triangle ``k`` is candidate ``k`` (export with ``.export``)."""
        return trimesh.Trimesh(self.vertices, self.faces, process=False)


def _split(V: np.ndarray, F: np.ndarray, s: np.ndarray):
    """One conforming round: split the face-edges marked in ``s`` at their midpoints.

    ``s`` ((F, 3) bool, edge ``k`` joins corners ``k`` and ``k + 1``) must be the same on
    both faces of an edge. Returns the new vertices, faces, and for each new face the index
    of the face it lies in. A face with all three edges split becomes four, the last of them
    the medial triangle, whose centroid is the old face's.
    """
    a_, b_ = F[s], F[:, _NEXT][s]
    lo, hi = np.minimum(a_, b_), np.maximum(a_, b_)
    del a_, b_
    key = lo * np.int64(len(V)) + hi
    inv, first, _ = dense_rank(key, len(V) * len(V))  # np.unique's inverse, by one sort
    uniq = key[first]
    ulo, uhi = uniq // len(V), uniq % len(V)
    m = np.full(F.shape, -1, np.int64)
    m[s] = len(V) + inv
    # np.vstack([V, 0.5 * (V[ulo] + V[uhi])]) written into one array.
    new_V = np.empty((len(V) + len(uniq), 3))
    new_V[:len(V)] = V
    mid = new_V[len(V):]
    np.add(np.take(V, ulo, axis=0), np.take(V, uhi, axis=0), out=mid)
    mid *= 0.5
    count = s.sum(1)
    # Blocks of new faces (three columns each) and the faces they come from, in order;
    # written into one (F', 3) array rather than stacked.
    blocks = []
    rows = np.flatnonzero(count == 0)
    blocks.append(((F[rows, 0], F[rows, 1], F[rows, 2]), rows))
    roll = np.arange(3)
    for n_split in (1, 2):
        rows = np.flatnonzero(count == n_split)
        if not len(rows):
            continue
        # Rotate each face so its odd edge (the split one, or the unsplit one) is edge 0.
        odd = np.argmax(s[rows] if n_split == 1 else ~s[rows], axis=1)
        idx = (odd[:, None] + roll[None, :]) % 3
        f = np.take_along_axis(F[rows], idx, 1)
        mm = np.take_along_axis(m[rows], idx, 1)
        a, b, c = f.T
        if n_split == 1:
            mab = mm[:, 0]
            blocks += [((a, mab, c), rows), ((mab, b, c), rows)]
        else:
            mbc, mca = mm[:, 1], mm[:, 2]
            blocks += [((a, b, mbc), rows), ((a, mbc, mca), rows), ((mbc, c, mca), rows)]
    rows = np.flatnonzero(count == 3)
    if len(rows):
        a, b, c = (F[rows, k] for k in range(3))
        mab, mbc, mca = (m[rows, k] for k in range(3))
        blocks += [((a, mab, mca), rows), ((mab, b, mbc), rows), ((mca, mbc, c), rows),
                   ((mab, mbc, mca), rows)]
    total = sum(len(r) for _, r in blocks)
    new_F = np.empty((total, 3), np.int64)
    origin = np.empty(total, np.int64)
    at = 0
    for cols, r in blocks:
        for k in range(3):
            new_F[at:at + len(r), k] = cols[k]
        origin[at:at + len(r)] = r
        at += len(r)
    return new_V, new_F, origin


def refine(vertices: np.ndarray, faces: np.ndarray, h: float):
    """Split every edge longer than ``h`` until none is, keeping the mesh conforming.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    h : float

    Returns
    -------
    vertices : (V', 3) float64
    faces : (F', 3) int64
    parent : (F',) int64
        Index of the input face each output face lies in.
    """
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    parent = np.arange(len(F), dtype=np.int64)
    scale = float(np.abs(V).max()) if len(V) else 0.0  # midpoints stay inside the hull
    known = None  # (F,) bool: faces known to have no long edge, or None (measure all)
    done = 0  # faces [0, done) had no long edge last round; _split keeps them first, as is
    for _ in range(_MAX_ROUNDS):
        s = np.zeros(F.shape, bool)
        L = np.zeros(F.shape)
        rows = slice(done, None) if known is None else np.flatnonzero(~known)
        s[rows], L[rows] = _long_edges(V, F[rows], h)
        if not s.any():
            break
        done = int(np.count_nonzero(~s.any(1)))
        known = _short_children(L, s, h, scale)
        V, F, origin = _split(V, F, s)
        parent = parent[origin]
    return V, F, parent


def _long_edges(V: np.ndarray, F: np.ndarray, h: float):
    """Which edges of each face are longer than ``h``, and their squared lengths.

    Returns
    -------
    long : (F, 3) bool
        Edge ``k`` (corner ``k`` to ``k + 1``) longer than ``h``; the same for both faces
        of an edge: same endpoints, same length, to the bit.
    squared : (F, 3) float64
        The squared edge lengths.
    """
    # Edge by edge on (F, 3) rows instead of (F, 3, 3) gathers: each squared length is
    # the same einsum contraction of the same differences, so the same bits.
    out = np.empty(F.shape, bool)
    sq = np.empty(F.shape)
    corners = [np.take(V, F[:, k], axis=0) for k in range(3)]  # V[F[:, k]], faster
    for k in range(3):
        d = corners[k] - corners[(k + 1) % 3]
        sq[:, k] = np.einsum("ij,ij->i", d, d)
        np.greater(sq[:, k], h * h, out=out[:, k])
    return out, sq


def refine_around(cs: ContactSet, faces: np.ndarray, rounds: int = 1):
    """The contact set with candidates ``faces`` split 1 -> 4, ``rounds`` times.

    Used to make contact triangles smaller than their ICR zones where they are not. An edge
    is split when both its ends are corners of the marked triangles, so the mesh stays
    conforming (neighbours are split into two or three along the shared edges) and every
    marked triangle keeps its centroid as the centroid of its medial child.

    Parameters
    ----------
    cs : ContactSet
    faces : (k,) int64
        Candidates to split.
    rounds : int

    Returns
    -------
    ContactSet
    origin : (N',) int64
        The candidate of ``cs`` each new candidate lies in.
    """
    V, F = cs.vertices, cs.faces
    marked = np.zeros(len(F), bool)
    marked[np.asarray(faces, np.int64)] = True
    origin = np.arange(len(F), dtype=np.int64)
    for _ in range(rounds):
        corner = np.zeros(len(V), bool)
        corner[F[marked].ravel()] = True
        s = corner[F] & corner[F[:, _NEXT]]
        V, F, step = _split(V, F, s)
        marked = (marked & s.all(1))[step]
        origin = origin[step]
    return _assemble(V, F, cs.source_face[origin], cs.offerable[origin], cs.max_edge), origin


def _choose_h(part: Part, target: int, rng_seed: int = 0) -> float:
    mesh = part.mesh
    n_faces = len(mesh.faces)
    if n_faces >= target:
        return float("inf")
    # Splits depend only on edge lengths, and a shared edge has one length, so each face's
    # children are a function of that face alone: the count for any h is a sum over faces,
    # counted exactly per face without building them (refined_counts), on a sample of the
    # faces for large meshes (an estimate without bias). Only the final refinement is done.
    if n_faces > _SAMPLE_FACES:
        rng = np.random.default_rng(rng_seed)
        sample = np.sort(rng.choice(n_faces, _SAMPLE_FACES, replace=False))
        factor = n_faces / _SAMPLE_FACES
    else:
        sample, factor = np.arange(n_faces), 1.0
    faces = mesh.faces[sample]
    h = float(np.sqrt(mesh.area / (0.25 * target)))
    # The count falls as h^-p with p = 2 while triangles are much larger than h and less when
    # many are already small: secant steps in log-log space until the target is bracketed,
    # then geometric bisection (the count is a step function of h: a uniform mesh jumps 4x).
    power, last, lo, hi = 2.0, None, None, None
    for _ in range(16):
        n = factor * _child_count(mesh.vertices, faces, h)
        if abs(n - target) <= 0.05 * target:
            return h
        if n > target:
            lo = (h, n)  # h too small
        else:
            hi = (h, n)
        if lo and hi:
            if hi[0] / lo[0] < 1.02:
                break
            h = float(np.sqrt(lo[0] * hi[0]))
            continue
        if last is not None and last[1] != n and last[0] != h:
            power = float(np.clip(-np.log(n / last[1]) / np.log(h / last[0]), 0.3, 2.5))
        last = (h, n)
        h *= float((n / target) ** (1.0 / power))
    found = [x for x in (lo, hi) if x is not None]
    return min(found, key=lambda x: abs(np.log(x[1] / target)))[0]


_SAMPLE_FACES = 400
def _child_count(vertices, faces, h) -> int:
    """Number of triangles :func:`refine` makes of ``faces`` (see :func:`refined_counts`)."""
    return int(refined_counts(vertices, faces, h).sum())


def build_contact_set(
    part: Part,
    max_edge: float | None = None,
    target_candidates: int = 20_000,
    tolerances: Tolerances = DEFAULT_TOLERANCES,
) -> ContactSet:
    """Refine a part into its contact set.

    Parameters
    ----------
    part : Part
    max_edge : float, optional
        ``h``: the longest edge allowed in the contact mesh. Default: chosen so that the
        contact mesh has about ``target_candidates`` triangles, never fewer than the input.
    target_candidates : int

    Returns
    -------
    ContactSet
    """
    mesh = part.mesh
    h = float(max_edge) if max_edge is not None else _choose_h(part, int(target_candidates))
    adjacency = None
    if np.isfinite(h):
        V, F, parent = refine(mesh.vertices, mesh.faces, h)
    else:
        V, F = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
        parent = np.arange(len(F), dtype=np.int64)
        pairs = getattr(part, "edge_pairs", None)
        if pairs is not None:
            # The edges load_part grouped are these faces' edges: the same matrix as
            # edge_adjacency(F) (canonical CSR of the same pairs) without a second sort.
            adjacency = edge_pair_csr(pairs[:, 0], pairs[:, 1], len(F))
    # Slivers: judged on the input triangle, since refinement keeps a sliver a sliver.
    corners = getattr(part, "corners", None)
    if corners is not None and corners.n != len(mesh.faces):
        corners = None
    if corners is not None:
        # The corners load_part gathered: longest_edges(mesh.triangles) and
        # mesh.area_faces to the bit, without the (F, 3, 3) triangles.
        longest, in_area = corners.longest_edges(), corners.trimesh_area()
    else:
        longest, in_area = longest_edges(mesh.triangles), mesh.area_faces
    height = 2 * in_area / np.maximum(longest, np.finfo(float).tiny)
    good_input = part.offerable & (height > tolerances.sliver_rel * part.size)
    return _assemble(V, F, part.face_map[parent], good_input[parent], h, adjacency,
                     corners if not np.isfinite(h) else None)


def longest_edges(tri: np.ndarray) -> np.ndarray:
    """(F,) float64: the longest edge of each triangle ((F, 3, 3)).

    Edge by edge on (F, 3) differences: each length is the same norm of the same
    difference as ``np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)`` gives, without its
    two (F, 3, 3) temporaries; the maximum is exact.
    """
    longest = None
    for k in range(3):
        e = np.linalg.norm(tri[:, (k + 1) % 3] - tri[:, k], axis=1)
        longest = e if longest is None else np.maximum(longest, e, out=longest)
    return longest


def _assemble(V, F, source_face, offerable, max_edge, adjacency=None,
              corners=None) -> ContactSet:
    if corners is not None:
        # The unrefined mesh: load_part's corner columns and cross product (the same
        # operations as below, so the same bits) instead of gathering them again.
        columns = corners.part_cross()
        cross = np.stack(columns, axis=1)
        points = corners.centroids()
        # np.linalg.norm(cross, axis=1) on the columns (the same sums of squares, in order).
        norm = _row_norm(columns)
    else:
        a, b, c = (np.take(V, F[:, k], axis=0) for k in range(3))  # V[F[:, k]], faster
        u, v = b - a, c - a
        cross = _cross(u, v)
        del u, v
        points = a + b
        points += c
        points /= 3.0  # tri.mean(1) to the bit, without the (N, 3, 3) gather
        del a, b, c
        norm = np.linalg.norm(cross, axis=1)
    safe = np.where(norm > 0, norm, 1.0)
    # Outward winding: the inward normal is the negated cross, -cross / safe (negation is
    # exact and division symmetric in sign, so negating the quotient in place is the same).
    normals = np.divide(cross, safe[:, None], out=cross)
    np.negative(normals, out=normals)
    return ContactSet(
        vertices=V,
        faces=F,
        points=points,
        normals=normals,
        areas=0.5 * norm,
        source_face=source_face,
        offerable=offerable & (norm > 0),
        adjacency=edge_adjacency(F) if adjacency is None else adjacency,
        max_edge=max_edge,
        corners=corners,
    )


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``np.cross`` of (N, 3) rows, the same operations in the same order, fewer copies."""
    out = np.empty_like(u)
    np.multiply(u[:, 1], v[:, 2], out=out[:, 0])
    out[:, 0] -= u[:, 2] * v[:, 1]
    np.multiply(u[:, 2], v[:, 0], out=out[:, 1])
    out[:, 1] -= u[:, 0] * v[:, 2]
    np.multiply(u[:, 0], v[:, 1], out=out[:, 2])
    out[:, 2] -= u[:, 1] * v[:, 0]
    return out
