"""Algorithm 3 of the paper: independent contact regions (ICRs).

For a fixture of quality ``Q`` and a ratio ``alpha``, the search zone of contact ``j`` is the
set of wrenches ``x`` with ``e_l . x >= alpha Q`` for every hull facet ``l`` that contains
``w_j`` (``e_l`` the unit outward normal). Regions grow from each contact over the
candidates' edge-neighbour graph while the wrenches stay in the zone.

Why every combination then holds the part at ``alpha Q`` (``shared/notes/geometry.md``): any
unit direction ``u`` lies in the normal cone of some vertex ``w_j``, so ``u = sum mu_l e_l``
over the facets at ``w_j`` with ``mu >= 0`` and ``sum mu >= 1``; hence ``u . w'_j >= alpha Q``
for the new contact, the support function of the new hull is at least ``alpha Q`` everywhere,
and the ball of that radius lies inside it. The argument needs no simplex, so it covers
``n > 7`` contacts (Qhull facets), and fixed contacts are simply vertices that do not move.

The zone is convex and a contact's wrench is affine in its position on a planar triangle, so
a candidate triangle whose three corners are in the zone is in it everywhere: with the
corners given (``triangles``, as :func:`fixture_core.solve` does), a region holds only such
triangles, and a locator may go anywhere on them, not just at their centroids. The contact's
own triangle always starts its region (the contact point itself is in the zone); whether the
rest of that triangle is too is reported per region (``seed_whole``), and where it is not,
``Regions.to_refine`` names the triangles :func:`fixture_core.solve` splits
(:func:`fixture_core.contacts.refine_around`) before judging the regions again.

Section 3.4 of the paper enlarges the zones when contacts are fixed, with hyperplanes through
the fixed wrenches (:func:`paper_fixed_normals`). Of the two roots of its equations the paper
keeps the one that leaves the origin and the facet's movable wrenches on different sides; with
that root the zones contain the proven ones and the guarantee holds (``shared/notes/
geometry.md``, "Section 3.4's zones"). An earlier version of this module kept the root nearer
the facet's own normal instead, which is not the paper's rule and is unsafe on a few per cent of
fixtures. ``zones="paper"`` is the default; :func:`zones_hold` checks each fixture at run time,
and the proven zones are used, with :data:`PAPER_ZONES_FALLBACK` as the warning, if it fails.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.spatial import ConvexHull

from .errors import InvalidParameterError
from .quality import simplex, unit_hyperplane_roots
from .spacing import separate, spacing_warning
from .tolerances import DEFAULT_TOLERANCES, Tolerances
from .wrench import TriangleWrenches

__all__ = ["Regions", "contact_regions", "grow", "hull_facets", "paper_fixed_normals", "zones_hold",
           "PAPER_ZONES_FALLBACK", "ZONES"]

ZONES = ("proven", "paper")


@dataclass(frozen=True)
class Regions:
    """ICRs of one fixture.

    Attributes
    ----------
    alpha : float
    min_quality : float
        ``alpha * Q``: every combination of one candidate per region has at least this quality.
    members : tuple of (k_i,) int64 arrays
        Candidate indices of each movable contact's region (seed first); ``None`` for a fixed
        contact.
    seed_whole : tuple of bool or None
        Per contact: whether the seed's whole triangle belongs to the region: it is in the
        zone and keeps ``min_distance`` from the other regions and contacts (``None`` for a
        fixed contact, or when no corners were given). Every other member always does; where
        the seed does not, only the contact point on it is promised.
    to_refine : (m,) int64
        Where a finer contact mesh would help: for each contact whose seed is not in its
        zone, the candidates whose centroids are in the zone, connected to the seed (what the
        region would be if membership were judged at centroids); and each seed trimmed for
        ``min_distance``.
    zones : {"proven", "paper"}
        The zones used: ``"paper"`` when section 3.4 moved at least one plane, ``"proven"``
        otherwise (no fixed contacts, ``n > 7``, ``zones="proven"`` asked, or the fallback).
    warnings : tuple of str
        :data:`PAPER_ZONES_FALLBACK` when section 3.4's zones failed their run-time check;
        :func:`spacing_warning` when seeds were trimmed to keep ``min_distance``.
    seed_in_zone : tuple of bool or None
        ``seed_whole`` as judged by the zone alone (before any trimming for spacing).
    """

    alpha: float
    min_quality: float
    members: tuple
    seed_whole: tuple = ()
    to_refine: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    zones: str = "proven"
    warnings: tuple = ()
    seed_in_zone: tuple = ()

    @property
    def fixture_count(self) -> int:
        """Exact number of fixtures the regions contain (Python int: it overflows int64)."""
        count = 1
        for m in self.members:
            if m is not None:
                count *= int(len(m))
        return count


def hull_facets(Wf: np.ndarray, tolerances: Tolerances = DEFAULT_TOLERANCES):
    """Facets of the hull of a fixture's wrenches.

    Parameters
    ----------
    Wf : (n, 6) float64

    Returns
    -------
    normals : (F, 6) float64
        Unit outward normals.
    distance : (F,) float64
        Distance from the origin to each facet.
    incidence : (n, F) bool
        ``incidence[j, l]``: wrench ``j`` lies on facet ``l``.
    """
    if len(Wf) == 7:
        s = simplex(Wf, tolerances)
        inc = ~np.eye(7, dtype=bool)  # facet l is opposite vertex l
        return s.outward_normals(), s.distance, inc
    hull = ConvexHull(Wf)
    normals, distance = hull.equations[:, :6], -hull.equations[:, 6]
    inc = np.zeros((len(Wf), len(normals)), bool)
    for facet, verts in enumerate(hull.simplices):
        inc[verts, facet] = True
    return normals, distance, inc


def paper_fixed_normals(Wf: np.ndarray, fixed: np.ndarray, q_r: float, normals: np.ndarray) -> np.ndarray:
    """Section 3.4's hyperplanes for a 7-contact fixture with contacts fixed beforehand.

    For facet ``l`` with fixed wrenches ``F_l`` and movable ``M_l``, the unit normal ``g``
    satisfies ``g . f = q_r`` on ``F_l`` and is orthogonal to the differences of ``M_l`` (five
    linear equations), ``|g| = 1``. Of the two roots the paper keeps the one that leaves the
    origin and the facet's movable wrenches on different sides: ``g . w_j > q_r`` for a movable
    ``w_j`` of the facet (the same value for all of them, as ``g`` is orthogonal to their
    differences). Each such ``g`` is a positive combination of ``e_l`` and the normals of the
    facets opposite the fixed contacts, so the zones contain the proven ones, and with
    :func:`zones_hold` the guarantee of the module docstring follows
    (``shared/notes/geometry.md``, "Section 3.4's zones"). A facet with no fixed wrench, or
    none movable, or whose equations have no such root, keeps its proven plane.

    Parameters
    ----------
    Wf : (7, 6) float64
    fixed : (7,) bool
    q_r : float
    normals : (7, 6) float64
        Outward facet normals.

    Returns
    -------
    (7, 6) float64
    """
    out = normals.copy()
    for facet in range(7):
        on = [i for i in range(7) if i != facet]
        fx = [i for i in on if fixed[i]]
        mv = [i for i in on if not fixed[i]]
        if not fx or not mv:
            continue
        rows = [Wf[i] for i in fx] + [Wf[i] - Wf[mv[0]] for i in mv[1:]]
        rhs = [q_r] * len(fx) + [0.0] * (len(mv) - 1)
        roots = unit_hyperplane_roots(np.array(rows), np.array(rhs))
        if roots is None:  # the fixed wrenches are within q_r: keep the proven plane
            continue
        beyond = [g for g in roots if g @ Wf[mv[0]] > q_r]
        if beyond:
            # Both roots qualify only in degenerate cases; the one nearer e_l is then kept.
            out[facet] = max(beyond, key=lambda g: g @ normals[facet])
    return out


def zones_hold(Wf: np.ndarray, movable: np.ndarray, q_r: float, normals: np.ndarray,
               incidence: np.ndarray, tolerances: Tolerances = DEFAULT_TOLERANCES) -> bool:
    """Run-time check of section 3.4's zones: what the guarantee needs of ``normals``.

    Each movable contact's own wrench must lie in its own zone (``g_l . w_j >= q_r`` for every
    facet ``l`` at ``w_j``), and the normals must positively span R^6 (seven of them: the one
    null vector of ``normals^T`` has all entries of one sign), so that every direction is a
    non-negative combination of the normals at some vertex. Fixed wrenches lie on their planes
    by construction (or beyond them, on a proven plane).

    Parameters
    ----------
    Wf : (7, 6) float64
    movable : (7,) bool
    q_r : float
    normals : (7, 6) float64
    incidence : (7, 7) bool

    Returns
    -------
    bool
    """
    slack = tolerances.barycentric * max(1.0, float(np.abs(Wf).max()))
    gw = Wf @ normals.T  # (7, F)
    for j in np.flatnonzero(movable):
        if np.any(gw[j, incidence[j]] < q_r - slack):
            return False
    _, sv, vt = np.linalg.svd(normals.T)  # (6, 7): one null direction when it spans R^6
    if sv[-1] <= 1e-9 * sv[0]:
        return False
    lam = vt[-1]
    lam = lam if lam.sum() > 0 else -lam
    return bool(lam.min() > 1e-9 * np.abs(lam).max())


#: The one text of the warning given when section 3.4's zones fail their run-time check.
PAPER_ZONES_FALLBACK = (
    "section 3.4's zones failed their run-time check (a contact's own wrench outside its own "
    "zone, or zone normals that do not span wrench space), so the proven zones were used"
)


def grow(adjacency: sp.csr_array, mask: np.ndarray, seed: int) -> np.ndarray:
    """Candidates reachable from ``seed`` through neighbours inside ``mask`` (Algorithm 3, steps 5-7).

    Parameters
    ----------
    adjacency : (N, N) csr_array
    mask : (N,) bool
    seed : int

    Returns
    -------
    (k,) int64
        Seed first, then breadth-first order.
    """
    indptr, indices = adjacency.indptr, adjacency.indices
    seen = np.zeros(len(mask), bool)
    seen[seed] = True
    order = [np.array([seed], np.int64)]
    frontier = order[0]
    while len(frontier):
        starts, ends = indptr[frontier], indptr[frontier + 1]
        lengths = ends - starts
        if not lengths.sum():
            break
        # All neighbours of the frontier at once: a ragged gather through the CSR arrays.
        offsets = np.repeat(ends - np.cumsum(lengths), lengths) + np.arange(lengths.sum())
        nb = indices[offsets]
        nb = np.unique(nb[mask[nb] & ~seen[nb]])
        seen[nb] = True
        if len(nb):
            order.append(nb.astype(np.int64))
        frontier = nb
    return np.concatenate(order)


def contact_regions(
    W: np.ndarray,
    contacts: np.ndarray,
    movable: np.ndarray,
    candidate_of: np.ndarray,
    allowed: np.ndarray,
    adjacency: sp.csr_array,
    alpha: float,
    points: np.ndarray | None = None,
    min_distance: float = 0.0,
    zones: str = "paper",
    tolerances: Tolerances = DEFAULT_TOLERANCES,
    triangles: TriangleWrenches | None = None,
    contact_points: np.ndarray | None = None,
) -> Regions:
    """Independent contact regions of a form-closure fixture.

    Parameters
    ----------
    W : (N, 6) float64
        Candidate wrenches.
    contacts : (n, 6) float64
        The fixture's wrenches.
    movable : (n,) bool
        False for fixed contacts (they get no region).
    candidate_of : (n,) int64
        Seed candidate of each movable contact.
    allowed : (N,) bool
        Candidates a region may contain.
    adjacency : (N, N) csr_array
    alpha : float
        In (0, 1).
    points : (N, 3) float64, optional
        Candidate points (triangle centroids); needed with ``min_distance``.
    min_distance : float
        Any two points of different regions (with ``triangles``: any points of their
        triangles, by exact triangle distance) stay at least this far apart, and at least this
        far from the other contacts: regions are trimmed where they come closer, and a seed
        triangle that does is trimmed to its contact point (:mod:`fixture_core.spacing`).
    zones : {"proven", "paper"}
        ``"paper"``: section 3.4's zones when contacts are fixed (checked at run time, with
        the proven ones as the fallback); ``"proven"``: the hyperplanes parallel to the facets.
    contact_points : (n, 3) float64, optional
        Every contact's point, fixed ones included, so that regions keep ``min_distance``
        from fixed contacts too; default the seeds' centroids (fixed contacts then ignored).
    triangles : TriangleWrenches, optional
        The candidates' triangles. When given, a candidate joins a region only if its three
        corners are in the zone, so that every point of its triangle is, and ``min_distance``
        holds between any points of the triangles (not only their centroids). Without it the
        guarantee is on the wrenches ``W`` alone (centroids).

    Returns
    -------
    Regions
    """
    if not 0 < alpha < 1:
        raise InvalidParameterError(f"alpha must be in (0, 1), got {alpha}", parameter="alpha")
    if zones not in ZONES:
        raise InvalidParameterError(f"zones must be one of {ZONES}, got {zones!r}", parameter="zones")
    normals, distance, inc = hull_facets(contacts, tolerances)
    q = float(distance.min())
    q_r = alpha * q
    used, warning = "proven", None
    if zones == "paper" and len(contacts) == 7 and (~movable).any():
        moved = paper_fixed_normals(contacts, ~movable, q_r, normals)
        if not zones_hold(contacts, movable, q_r, moved, inc, tolerances):
            warning = PAPER_ZONES_FALLBACK
        elif not np.array_equal(moved, normals):
            normals, used = moved, "paper"
    ok = (W @ normals.T) >= q_r  # (N, F): beyond the zone hyperplane of each facet
    members = []
    masks = []
    seed_whole = []
    refine = []
    for j in range(len(contacts)):
        if not movable[j]:
            members.append(None)
            masks.append(None)
            seed_whole.append(None)
            continue
        facets = np.flatnonzero(inc[j])
        mask = allowed & np.all(ok[:, facets], axis=1)
        seed = int(candidate_of[j])
        mask[seed] = True  # the contact itself: e_l . w_j = d_l >= Q > alpha Q
        if triangles is not None:
            # The centroid passing is necessary (it is a mean of the corners), so only those
            # candidates need their corners checked.
            idx = np.flatnonzero(mask)
            # One (3k, 6) x (6, F) product: a stacked (k, 3, 6) one runs k tiny products.
            support = triangles.corners(idx).reshape(-1, 6) @ normals[facets].T
            corner_ok = np.all((support >= q_r).reshape(len(idx), -1), axis=1)
            whole = bool(corner_ok[np.searchsorted(idx, seed)])
            if not whole:
                refine.append(grow(adjacency, mask, seed))  # judged at centroids
            mask[idx] = corner_ok
            mask[seed] = True
            seed_whole.append(whole)
        else:
            seed_whole.append(None)
        masks.append(mask)
        members.append(grow(adjacency, mask, seed))
    seed_in_zone = tuple(seed_whole)
    warnings = [] if warning is None else [warning]
    if min_distance > 0 and points is not None:
        if contact_points is None:  # fixed contacts unknown (NaN): ignored
            contact_points = np.full((len(contacts), 3), np.nan)
            contact_points[movable] = points[np.asarray(candidate_of)[movable]]
        if triangles is None:
            def corners(idx):
                return np.repeat(points[idx][:, None], 3, axis=1)
        else:
            def corners(idx):
                return triangles.vertices[triangles.faces[idx]]
        members, whole, trimmed = separate(
            members, masks, adjacency, corners, contact_points, candidate_of,
            [bool(w) for w in seed_whole], min_distance, grow)
        if triangles is not None:
            seed_whole = whole
        if trimmed:
            refine.append(np.asarray([candidate_of[j] for j in trimmed], np.int64))
            warnings.append(spacing_warning(trimmed, min_distance))
    to_refine = np.unique(np.concatenate(refine)) if refine else np.zeros(0, np.int64)
    return Regions(float(alpha), q_r, tuple(members), tuple(seed_whole), to_refine, used,
                   tuple(warnings), seed_in_zone)
