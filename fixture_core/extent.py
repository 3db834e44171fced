"""How big an ICR is: its area, and how far its locator may move from the contact.

Both measure only what a region *guarantees* (:class:`fixture_core.regions.Regions`): every
member triangle, except the contact's own triangle when ``seed_whole`` is false (then only the
contact point itself is promised on it).

- ``area``: the exact sum of the guaranteed member triangles' areas, in model units squared.
- ``max_move``: the largest ``r`` such that every point of the part's surface within (3D,
  Euclidean) distance ``r`` of the contact point lies in the region. The surface is the
  union of the contact-mesh triangles, so a surface point not in the region lies on a
  non-member triangle, and ``r`` is the distance from the contact to the nearest non-member
  triangle (exact point-triangle distance, :func:`fixture_core.tridist.point_triangle_distance`).
  Every surface point strictly closer than that is on a member triangle, all of whose points
  are guaranteed. The value is lowered by a rounding margin of ``MOVE_ROUNDING_REL`` times the
  part size so that floating point can only make it smaller (conservative), never larger.
  Being Euclidean, it is bounded by wall thickness too: the far side of a 2 mm plate is 2 mm
  from any contact on the near side, and it is not in the region. A contact whose own
  triangle is not wholly guaranteed gets 0: the triangle under it is not promised.
"""

from __future__ import annotations

import numpy as np

from .compiled import compiled, writeable
from .tridist import point_triangle_distance

__all__ = ["MOVE_ROUNDING_REL", "MeshTriangles", "circumradii", "guaranteed", "max_move",
           "max_moves", "region_area"]

#: ``max_move`` is lowered by this times the part size: point-triangle distances in float64
#: round at about 1e-15 of the coordinates, so 1e-12 makes the reported value a lower bound.
MOVE_ROUNDING_REL = 1e-12

#: Exact distances are computed first for this many non-member triangles nearest by a cheap
#: lower bound, then for every one whose bound is below the best exact distance so far.
_FIRST = 64


def guaranteed(members: np.ndarray, seed_whole: bool) -> np.ndarray:
    """The member candidates whose every point is promised: (k,) int64."""
    members = np.asarray(members, np.int64)
    return members if seed_whole else members[1:]


def region_area(areas: np.ndarray, members: np.ndarray, seed_whole: bool) -> float:
    """Exact area of a region: the sum of its guaranteed triangles' areas.

    Parameters
    ----------
    areas : (N,) float64
        Area of every contact-mesh triangle.
    members : (k,) int64
        The region's candidates, its contact's own triangle first.
    seed_whole : bool

    Returns
    -------
    float
    """
    idx = guaranteed(members, seed_whole)
    return float(np.sum(np.asarray(areas, np.float64)[idx])) if len(idx) else 0.0


def max_move(triangles: np.ndarray, members: np.ndarray, seed_whole: bool, point: np.ndarray,
             size: float, centroids: np.ndarray, radii: np.ndarray) -> float:
    """How far the locator may move from its contact and stay in its region (module docstring).

    Parameters
    ----------
    triangles : (N, 3, 3) float64 or MeshTriangles
        The contact mesh's triangles: every triangle of the part's surface (only the rows
        the lower bound cannot rule out are read).
    members : (k,) int64
        The region's candidates, its contact's own triangle first.
    seed_whole : bool
    point : (3,) float64
        The contact point.
    size : float
        The part size (bounding-box diagonal), for the rounding margin.
    centroids : (N, 3) float64
    radii : (N,) float64
        Distance from each triangle's centroid to its farthest corner
        (:func:`circumradii`).

    Returns
    -------
    float
        0.0 when the contact's own triangle is not wholly guaranteed; ``inf`` when every
        triangle of the mesh is in the region.
    """
    return max_moves(triangles, [members], [seed_whole], np.asarray(point)[None], size,
                     centroids, radii)[0]


def max_moves(triangles: np.ndarray, members: list, seed_whole: list, points: np.ndarray,
              size: float, centroids: np.ndarray, radii: np.ndarray) -> list[float]:
    """:func:`max_move` of several regions of one mesh, their exact distances in two batches.

    Parameters
    ----------
    members : list of (k_i,) int64
    seed_whole : list of bool
    points : (n, 3) float64
        Each region's contact point.

    Returns
    -------
    list of float
    """
    out = [0.0] * len(members)
    lowers, firsts = {}, {}
    d = None  # one (N, 3) buffer for every region: fresh large arrays cost page faults
    kernels = compiled("passkernel", len(centroids))
    bounds = None
    if kernels is not None:
        # Every region's bounds in one pass over the centroids (fixture_core.passkernel:
        # the same operations as below, so the same bits).
        wanted = [i for i, whole in enumerate(seed_whole) if whole]
        args = (np.ascontiguousarray(centroids, np.float64), np.ascontiguousarray(
            radii, np.float64), np.ascontiguousarray(np.asarray(points, np.float64)[wanted]))
        if writeable(*args):
            bounds = dict(zip(wanted, kernels.lower_bounds(*args), strict=True))
    for i, (m, whole) in enumerate(zip(members, seed_whole, strict=True)):
        if not whole:
            continue
        if bounds is not None:
            lower = bounds[i]
        else:
            p = np.asarray(points[i], np.float64)
            d = np.subtract(centroids, p, out=d)
            # A triangle lies in the ball of its circumradius about the centroid, so this
            # bounds its distance from below; exact distances are needed only where the
            # bound is small.
            lower = np.einsum("ij,ij->i", d, d)
            np.sqrt(lower, out=lower)
            lower -= radii
        lower[np.asarray(m, np.int64)] = np.inf  # members are inside: not candidates
        count = len(lower) - len(np.unique(m))
        if count <= 0:
            out[i] = float("inf")
            continue
        k = min(_FIRST, count)
        lowers[i], firsts[i] = lower, np.argpartition(lower, k - 1)[:k]
    best = _batched(triangles, points, firsts)
    rest = {}
    for i, lower in lowers.items():
        r = np.flatnonzero(lower < best[i])
        rest[i] = r[~np.isin(r, firsts[i])]
    for i, d in _batched(triangles, points, rest).items():
        best[i] = min(best[i], d)
    for i, d in best.items():
        out[i] = max(0.0, d - MOVE_ROUNDING_REL * float(size))
    return out


def _batched(triangles: np.ndarray, points: np.ndarray, rows: dict) -> dict:
    """``{i: least distance from points[i] to triangles[rows[i]]}`` in one vectorised call."""
    rows = {i: r for i, r in rows.items() if len(r)}
    if not rows:
        return {}
    idx = np.concatenate(list(rows.values()))
    owner = np.repeat(np.arange(len(rows)), [len(r) for r in rows.values()])
    p = np.asarray(points, np.float64)[np.fromiter(rows, np.int64)][owner]
    t = triangles[idx]
    d = point_triangle_distance(p, t[:, 0], t[:, 1], t[:, 2])
    least = np.full(len(rows), np.inf)
    np.minimum.at(least, owner, d)
    return {i: float(v) for i, v in zip(rows, least, strict=True)}


def circumradii(triangles, centroids: np.ndarray) -> np.ndarray:
    """Distance from each centroid ((N, 3)) to the farthest corner of its triangle: (N,).

    ``triangles`` is an (N, 3, 3) array or a :class:`MeshTriangles` (whose corners are
    gathered one column of corners at a time, without the (N, 3, 3) array).
    """
    # Corner by corner, without an (N, 3, 3) temporary: the same contraction per corner
    # (the same bits as one einsum over the (N, 3, 3) differences), and max is exact.
    far = None
    for k in range(3):
        corner = (triangles.corner(k) if isinstance(triangles, MeshTriangles)
                  else triangles[:, k])
        d = corner - centroids
        sq = np.einsum("ij,ij->i", d, d)
        far = sq if far is None else np.maximum(far, sq, out=far)
    return np.sqrt(far, out=far)


class MeshTriangles:
    """The (N, 3, 3) triangles ``vertices[faces]`` of a mesh, gathered only where asked.

    The region extents need every triangle's circumradius (one corner column at a time)
    but exact distances to only a few triangles: indexing gives ``vertices[faces[idx]]``,
    the same values as ``vertices[faces][idx]``, without the whole (N, 3, 3) array
    (72 MB at a million candidates).

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (N, 3) int64
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.vertices, self.faces = vertices, faces

    def __len__(self) -> int:
        return len(self.faces)

    def __getitem__(self, idx) -> np.ndarray:
        return self.vertices[self.faces[idx]]

    def corner(self, k: int) -> np.ndarray:
        """(N, 3) float64: corner ``k`` of every triangle."""
        return np.take(self.vertices, self.faces[:, k], axis=0)
