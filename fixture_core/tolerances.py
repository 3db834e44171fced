"""Numerical tolerances, in one place.

Lengths are relative to the part size (the bounding-box diagonal), because parts arrive in
millimetres, metres or inches; wrench-space tolerances are absolute because wrenches are
normalised (unit force, torque divided by the torque scale).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Tolerances", "DEFAULT_TOLERANCES"]


@dataclass(frozen=True)
class Tolerances:
    """Tolerances of the whole pipeline.

    Attributes
    ----------
    area_rel : float
        Triangles with area below ``area_rel * size**2`` are dropped as degenerate.
    sliver_rel : float
        Triangles whose smallest height is below ``sliver_rel * size`` keep their place in
        the mesh but offer no contact: their normals are rounding noise (nist_ctc05.stl has
        80 such facets, some with reversed stored normals).
    merge_rel : float
        Vertices closer than ``merge_rel * size`` are merged when the mesh is built.
    snap_rel : float
        A fixed contact given as a point may lie at most ``snap_rel * size`` from the surface.
    barycentric : float
        A barycentric coordinate must exceed this for "strictly inside" (form closure).
    singular : float
        Reciprocal condition number below which a 7x7 contact matrix counts as singular.
    improve : float
        Relative quality gain that counts as an improvement in Algorithm 2, so that
        rounding noise cannot make it cycle.
    feasibility : float
        Margin of the infeasibility linear program, in wrench units.
    """

    area_rel: float = 1e-12
    sliver_rel: float = 1e-6
    merge_rel: float = 1e-9
    snap_rel: float = 0.02
    barycentric: float = 1e-12
    singular: float = 1e-12
    improve: float = 1e-9
    feasibility: float = 1e-9

    def area(self, size: float) -> float:
        return self.area_rel * size * size

    def merge(self, size: float) -> float:
        return self.merge_rel * size

    def snap(self, size: float) -> float:
        return self.snap_rel * size


DEFAULT_TOLERANCES = Tolerances()
