"""``min_distance`` between independent contact regions, measured exactly between triangles.

A region is a set of candidate triangles grown from its contact's own triangle (the seed).
Two regions keep ``min_distance`` when every point of every triangle of one is at least that
far from every point of every triangle of the other (:func:`fixture_core.tridist.
triangle_distance`), and from every other contact (fixed contacts included, as points).

Contacts themselves are points (centroids of candidate triangles) that the search and the
optimiser keep ``min_distance`` apart. A seed triangle is a region's anchor, but it may be a
long sliver that reaches within ``min_distance`` of another region or contact although its
centroid does not: such a seed is *trimmed* to its contact point (the region then promises
only that point on it, ``seed_whole`` False, and names the seed for splitting:
:func:`fixture_core.solve` refines the triangles around it, whose middle child keeps the
contact point, and judges the regions again). Other triangles in conflict are dropped from
one side: the one farther from its own contact, or the one facing a seed.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .tridist import triangle_distance

__all__ = ["close_pairs", "separate", "spacing_warning"]


def spacing_warning(contacts, min_distance: float) -> str:
    """The one text of the warning for seeds trimmed to their contact point."""
    return (
        f"regions of contacts {list(contacts)}: the contact's own triangle comes nearer than "
        f"min_distance {min_distance:.6g} to another region or contact, so on that triangle "
        f"only the contact point itself is kept (the other listed triangles keep the distance "
        f"everywhere); a finer contact mesh gives regions a locator can be placed in"
    )


def _spheres(tri):
    """Bounding spheres (centre at the centroid) of triangles (k, 3, 3): centres, radii."""
    centre = tri.mean(axis=1)
    return centre, np.sqrt(((tri - centre[:, None]) ** 2).sum(-1)).max(axis=1)


#: Candidate pairs screened per block: bounds the memory of :func:`close_pairs`.
_PAIR_BLOCK = 1_000_000


def close_pairs(ta: np.ndarray, tb: np.ndarray, min_distance: float):
    """Pairs of triangles nearer than ``min_distance``, in blocks of bounded size.

    Parameters
    ----------
    ta : (p, 3, 3) float64
    tb : (q, 3, 3) float64
        Triangles; a point is a triangle with three equal corners.
    min_distance : float

    Yields
    ------
    ia, ib : (m,) int64
        Index pairs with ``triangle_distance(ta[ia], tb[ib]) < min_distance``, one block of
        ``tb`` at a time.
    """
    ca, ra = _spheres(ta)
    cb, rb = _spheres(tb)
    tree = cKDTree(ca)
    # Bounding spheres farther apart than min_distance cannot hold nearer points.
    radius = min_distance + rb + ra.max(initial=0.0)
    counts = tree.query_ball_point(cb, radius, return_length=True)
    ends = np.cumsum(counts)
    start = 0
    while start < len(tb):
        # As many of tb as keep the candidate pairs near _PAIR_BLOCK (at least one).
        base = ends[start - 1] if start else 0
        stop = max(start + 1, int(np.searchsorted(ends, base + _PAIR_BLOCK, side="right")))
        lists = tree.query_ball_point(cb[start:stop], radius[start:stop])
        n = counts[start:stop]
        start, first = stop, start
        if not n.sum():
            continue
        ia = np.concatenate([np.asarray(x, np.int64) for x in lists if x])
        ib = first + np.repeat(np.arange(len(n)), n)
        gap = np.linalg.norm(ca[ia] - cb[ib], axis=1) - ra[ia] - rb[ib]
        keep = gap < min_distance
        ia, ib = ia[keep], ib[keep]
        near = triangle_distance(ta[ia], tb[ib]) < min_distance
        yield ia[near], ib[near]


def separate(members, masks, adjacency, corners, contact_points, seeds, seed_whole, min_distance,
             grow):
    """Trim regions (and seeds) until ``min_distance`` holds between any two of them.

    Parameters
    ----------
    members : list of (k_j,) int64 arrays or None
        Each contact's region, seed first; None for a fixed contact.
    masks : list of (N,) bool or None
        Where each region may grow (changed in place where candidates are dropped).
    adjacency : (N, N) csr_array
    corners : callable
        ``corners(idx)`` -> (k, 3, 3) float64: the candidates' triangles (repeated points when
        only the centroids are guaranteed).
    contact_points : (n, 3) float64
        Every contact's point, fixed ones included (NaN rows are ignored).
    seeds : (n,) int64
        Seed candidate of each region (ignored for fixed contacts).
    seed_whole : list of bool or None
        Whether each seed's whole triangle belongs to its region; False entries are points.
    min_distance : float
    grow : callable
        :func:`fixture_core.regions.grow`.

    Returns
    -------
    members : tuple
    seed_whole : list
        Updated: False where a seed was trimmed to its contact point.
    trimmed : list of int
        Contacts whose seed was trimmed here.
    """
    members, seed_whole = list(members), list(seed_whole)
    n = len(members)
    live = [j for j in range(n) if members[j] is not None]
    points = np.asarray(contact_points, np.float64)
    # Contacts whose point is unknown (NaN: fixed contacts the caller did not give) are skipped.
    others = [j for j in range(n) if np.isfinite(points[j]).all()]

    def seed_geometry(j):
        """(1, 3, 3): the seed triangle, or the contact point where only it is promised."""
        if members[j] is not None and seed_whole[j]:
            return corners(np.array([seeds[j]]))
        return np.repeat(points[j][None, None], 3, axis=1)

    # 1. Seeds against seeds and contacts. A seed triangle nearer than min_distance to another
    # seed's geometry is trimmed to its point: the one whose triangle comes near the other's
    # point (that conflict can only be solved that way), else the larger one. Each round trims
    # one seed for good, so this ends.
    def point(j):
        return np.repeat(points[j][None, None], 3, axis=1)

    trimmed = []
    changed = True
    while changed:
        changed = False
        for a in live:
            for b in others:
                if b == a or not seed_whole[a]:
                    continue
                ga, gb = seed_geometry(a), seed_geometry(b)
                if triangle_distance(ga, gb)[0] >= min_distance:
                    continue
                b_tri = b in live and bool(seed_whole[b])
                if b_tri and triangle_distance(point(a), gb)[0] < min_distance:
                    victim = b
                elif not b_tri or triangle_distance(ga, point(b))[0] < min_distance:
                    victim = a
                else:
                    victim = a if _spheres(ga)[1][0] >= _spheres(gb)[1][0] else b
                seed_whole[victim] = False
                trimmed.append(victim)
                changed = True

    def geometry(j):
        tri = corners(members[j])
        if not seed_whole[j]:
            tri = tri.copy()
            tri[0] = points[j]
        return tri

    # 2. Regions against fixed contacts (points that no trimming can move).
    for a in live:
        for b in others:
            if b in live:
                continue
            hit = np.zeros(len(members[a]), bool)
            for ia, _ in close_pairs(geometry(a), point(b), min_distance):
                hit[ia] = True
            _drop(a, members, masks, seeds, np.flatnonzero(hit), adjacency, grow)

    # 3. Regions against each other: each conflicting pair loses one triangle (never a seed:
    # after step 1 no two seeds conflict).
    for pos, a in enumerate(live):
        for b in live[pos + 1:]:
            ta, tb = geometry(a), geometry(b)
            far_a = np.linalg.norm(ta.mean(1) - points[a], axis=1)
            far_b = np.linalg.norm(tb.mean(1) - points[b], axis=1)
            hit_a, hit_b = np.zeros(len(ta), bool), np.zeros(len(tb), bool)
            for ia, ib in close_pairs(ta, tb, min_distance):
                drop_a = (ib == 0) | ((ia != 0) & (far_a[ia] >= far_b[ib]))
                hit_a[ia[drop_a]] = True
                hit_b[ib[~drop_a]] = True
            _drop(a, members, masks, seeds, np.flatnonzero(hit_a), adjacency, grow)
            _drop(b, members, masks, seeds, np.flatnonzero(hit_b), adjacency, grow)
    return tuple(members), seed_whole, sorted(set(trimmed))


def _drop(j, members, masks, seeds, positions, adjacency, grow):
    """Remove members at ``positions`` of region ``j`` and what no longer connects to its seed."""
    positions = positions[positions != 0]
    if not len(positions):
        return
    masks[j] = masks[j].copy()
    masks[j][members[j][positions]] = False
    members[j] = grow(adjacency, masks[j], int(seeds[j]))
