"""Algorithm 3 alone, for a given fixture on a given contact set: a new alpha without a search.

A :class:`RegionBasis` holds what Algorithm 3 needs and nothing else: the contact mesh
(corners, centroids, normals, areas, neighbours, input face of each triangle), which
candidates a region may use, the wrench frame (centre and torque scale), and the fixture's
contacts (points, normals, which are movable, the triangle each region grows from).
:func:`fixture_core.solve` attaches one to its result (``FixtureResult.basis``: the final
contact set and the best fixture), :func:`fixture_core.evaluate` builds one around the
contacts it is given, and the service stores one per finished job (:meth:`RegionBasis.save`)
so that a new alpha costs one pass of Algorithm 3 over stored arrays: no mesh parsing, no
refinement, no search.

:func:`regions_for` is that pass. It does not refine the contact mesh around the contacts
as :func:`fixture_core.solve` does (that would renumber the candidates the job's result
names), so at a higher alpha a contact's own triangle may be larger than its zone: the region
then reports ``seed_whole`` false, and only the contact point is promised on that triangle
(``max_move`` 0). The guarantee itself is that of :mod:`fixture_core.regions`.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from .errors import InvalidParameterError
from .extent import MeshTriangles, circumradii, max_moves, region_area
from .regions import Regions, contact_regions
from .result import ICR, Region
from .tolerances import DEFAULT_TOLERANCES, Tolerances
from .wrench import TriangleWrenches, wrenches

__all__ = ["RegionBasis", "icr_from", "regions_for"]

#: Bumped when the stored arrays change meaning; :meth:`RegionBasis.load` refuses others.
BASIS_VERSION = 1


@dataclass(frozen=True)
class RegionBasis:
    """What Algorithm 3 needs for one fixture on one contact set.

    Attributes
    ----------
    vertices : (V, 3) float64
    faces : (N, 3) int64
        The contact mesh; triangle ``k`` is candidate ``k``.
    points, normals : (N, 3) float64
        Candidate centroids and inward unit normals.
    areas : (N,) float64
    source_face : (N,) int64
        The input file's triangle of each candidate.
    adjacency : (N, N) csr_array
        Candidates sharing an edge.
    allowed : (N,) bool
        Candidates a region may contain (forbidden regions and other bodies excluded).
    center : (3,) float64
    torque_scale : float
    contact_points, contact_normals : (n, 3) float64
        The fixture's contacts (exact points, inward normals).
    movable : (n,) bool
        False for contacts fixed beforehand (no region).
    seeds : (n,) int64
        The candidate each movable contact's region grows from (its own triangle).
    file_triangles : int
    size : float
        The part size (bounding-box diagonal).
    min_distance : float
    zones : {"paper", "proven"}
    tolerances : Tolerances
    """

    vertices: np.ndarray
    faces: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    areas: np.ndarray
    source_face: np.ndarray
    adjacency: sp.csr_array
    allowed: np.ndarray
    center: np.ndarray
    torque_scale: float
    contact_points: np.ndarray
    contact_normals: np.ndarray
    movable: np.ndarray
    seeds: np.ndarray
    file_triangles: int
    size: float
    min_distance: float = 0.0
    zones: str = "paper"
    tolerances: Tolerances = field(default=DEFAULT_TOLERANCES, compare=False)
    #: (file_triangles,) int64: the STEP B-rep face of each file face (None otherwise).
    brep_face: np.ndarray | None = field(default=None, compare=False)

    @classmethod
    def of(cls, problem, points: np.ndarray, normals: np.ndarray, movable: np.ndarray,
           seeds: np.ndarray) -> RegionBasis:
        """The basis of contacts ``points``/``normals`` on a :class:`~fixture_core.problem.Problem`."""
        cs, s = problem.cs, problem.settings
        basis = cls(cs.vertices, cs.faces, cs.points, cs.normals, cs.areas, cs.source_face,
                    cs.adjacency, problem.allowed, np.asarray(problem.center, np.float64),
                    float(problem.L), np.asarray(points, np.float64).reshape(-1, 3),
                    np.asarray(normals, np.float64).reshape(-1, 3), np.asarray(movable, bool),
                    np.asarray(seeds, np.int64), int(problem.part.file_triangles),
                    float(problem.part.size), float(s.min_distance), s.zones, s.tolerances,
                    problem.part.brep_face)
        # The candidates' wrenches are the problem's (the same points, normals, centre and
        # scale, so the same array): seeded into the cached property, not computed again.
        basis.__dict__["wrenches"] = problem.Wc
        # Candidates that are the part's own triangles: their corner columns, which the
        # load gathered, for the circumradii (read only if they are needed).
        basis.__dict__["_corners"] = getattr(cs, "corners", None)
        return basis

    @classmethod
    def of_rows(cls, problem, rows: np.ndarray) -> RegionBasis:
        """The basis of a fixture given as rows of ``problem.W`` (candidates, then fixed)."""
        rows = np.asarray(rows, np.int64)
        movable = rows < problem.N
        seeds = np.where(movable, rows, problem.fx.candidates[np.clip(rows - problem.N, 0, None)]
                         if problem.k else rows)
        normals = np.vstack([problem.cs.normals, problem.fx.normals]) if problem.k else problem.cs.normals
        return cls.of(problem, problem.P[rows], normals[rows], movable, seeds)

    def save(self, target) -> None:
        """Write the arrays as one ``.npz`` (uncompressed: loading is then a few copies)."""
        adj = self.adjacency.tocsr()
        np.savez(target, version=BASIS_VERSION, vertices=self.vertices, faces=self.faces,
                 points=self.points, normals=self.normals, areas=self.areas,
                 source_face=self.source_face, adj_indptr=adj.indptr, adj_indices=adj.indices,
                 allowed=self.allowed, center=self.center, torque_scale=self.torque_scale,
                 contact_points=self.contact_points, contact_normals=self.contact_normals,
                 movable=self.movable, seeds=self.seeds, file_triangles=self.file_triangles,
                 size=self.size, min_distance=self.min_distance, zones=self.zones,
                 **({} if self.brep_face is None else {"brep_face": self.brep_face}))

    def to_bytes(self) -> bytes:
        buf = io.BytesIO()
        self.save(buf)
        return buf.getvalue()

    @classmethod
    def load(cls, source, tolerances: Tolerances = DEFAULT_TOLERANCES) -> RegionBasis:
        """Read what :meth:`save` wrote (a path or a binary file object).

        Raises
        ------
        ValueError
            The file is of another :data:`BASIS_VERSION`.
        """
        with np.load(source, allow_pickle=False) as z:
            if int(z["version"]) != BASIS_VERSION:
                raise ValueError(f"region basis version {int(z['version'])}, expected {BASIS_VERSION}")
            n = len(z["faces"])
            indices = z["adj_indices"]
            adjacency = sp.csr_array((np.ones(len(indices), bool), indices, z["adj_indptr"]),
                                     shape=(n, n))
            return cls(z["vertices"], z["faces"], z["points"], z["normals"], z["areas"],
                       z["source_face"], adjacency, z["allowed"], z["center"],
                       float(z["torque_scale"]), z["contact_points"], z["contact_normals"],
                       z["movable"], z["seeds"], int(z["file_triangles"]), float(z["size"]),
                       float(z["min_distance"]), str(z["zones"]), tolerances,
                       z["brep_face"] if "brep_face" in z.files else None)

    @cached_property
    def triangles(self) -> np.ndarray:
        """(N, 3, 3) float64: the contact mesh's corners."""
        return self.vertices[self.faces]

    @cached_property
    def radii(self) -> np.ndarray:
        """(N,) float64: each centroid's distance to its triangle's farthest corner."""
        corners = self.__dict__.get("_corners")
        if corners is not None:
            return corners.circumradii(self.points)  # the same bits, no corner gathers
        return circumradii(MeshTriangles(self.vertices, self.faces), self.points)

    @cached_property
    def wrenches(self) -> np.ndarray:
        """(N, 6) float64: the candidates' wrenches."""
        return wrenches(self.points, self.normals, self.center, self.torque_scale)

    def contact_wrenches(self) -> np.ndarray:
        """(n, 6) float64: the fixture's wrenches."""
        return wrenches(self.contact_points, self.contact_normals, self.center, self.torque_scale)

    def regions(self, alpha: float) -> Regions:
        """Algorithm 3 on this basis (:func:`fixture_core.regions.contact_regions`)."""
        W = self.wrenches
        tri = TriangleWrenches(self.vertices, self.faces, self.normals, self.center,
                               self.torque_scale)
        return contact_regions(
            W, self.contact_wrenches(), self.movable, np.where(self.movable, self.seeds, -1),
            self.allowed, self.adjacency, alpha, self.points, self.min_distance, self.zones,
            self.tolerances, tri, self.contact_points)


def icr_from(found: Regions, basis: RegionBasis) -> ICR:
    """The result's :class:`ICR` from Algorithm 3's regions, with each region's extent.

    A face is whole when every candidate of it is a member whose whole triangle is in the
    zone: a locator may then go anywhere on it. ``area`` and ``max_move`` are those of
    :mod:`fixture_core.extent`.
    """
    source_face = basis.source_face
    total_per_face = np.bincount(source_face, minlength=basis.file_triangles)
    regions = [(j, np.asarray(m), bool(found.seed_whole[j]))
               for j, m in enumerate(found.members) if m is not None]
    moves = max_moves(MeshTriangles(basis.vertices, basis.faces), [m for _, m, _ in regions], [w for _, _, w in regions],
                      basis.contact_points[[j for j, _, _ in regions]], basis.size,
                      basis.points, basis.radii)
    items = []
    for (j, members, seed_whole), move in zip(regions, moves, strict=True):
        faces = np.unique(source_face[members])
        whole = members if seed_whole else members[1:]
        inside = np.bincount(source_face[whole], minlength=basis.file_triangles)[faces]
        breps = (() if basis.brep_face is None else
                 tuple(int(b) for b in np.unique(basis.brep_face[faces]) if b >= 0))
        items.append(Region(j, members, faces, faces[inside == total_per_face[faces]],
                            seed_whole, region_area(basis.areas, members, seed_whole), move,
                            breps))
    return ICR(found.alpha, found.min_quality, tuple(items), found.fixture_count, found.zones)


def regions_for(source, alpha: float) -> ICR:
    """ICRs at ``alpha`` of a fixture whose search is done: Algorithm 3 only.

    Parameters
    ----------
    source : FixtureResult or RegionBasis
        A result of :func:`fixture_core.solve` (its best fixture on its final contact set;
        candidate indices stay those of ``result.contact_set``) or of
        :func:`fixture_core.evaluate` (its contacts), or a stored :class:`RegionBasis`.
    alpha : float
        In (0, 1).

    Returns
    -------
    ICR
        In the shape of ``FixtureResult.icr`` (``to_dict()`` is the JSON of ``result.icr``).

    Raises
    ------
    InvalidParameterError
        ``alpha`` outside (0, 1), or a source without a basis.
    """
    basis = source if isinstance(source, RegionBasis) else getattr(source, "basis", None)
    if basis is None:
        raise InvalidParameterError(
            f"{type(source).__name__} carries no region basis (no form-closure fixture?)",
            parameter="source")
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float, np.floating)) \
            or not 0 < float(alpha) < 1:
        raise InvalidParameterError(f"alpha must be in (0, 1), got {alpha!r}", parameter="alpha")
    return icr_from(basis.regions(float(alpha)), basis)
