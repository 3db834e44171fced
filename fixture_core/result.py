"""The one result object of :func:`fixture_core.solve` and its JSON shape.

``to_dict()`` is exactly what the HTTP API returns as a job's ``result``; field names are a
contract with PLM integrations, so extend it, never rename.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .contacts import ContactSet
from .part import Part

__all__ = ["Contact", "Fixture", "Region", "ICR", "Frame", "FixtureResult"]


def _floats(v) -> list[float]:
    return [float(x) for x in np.asarray(v).ravel()]


@dataclass(frozen=True)
class Contact:
    """One contact: ``normal`` points into the part (the direction a locator pushes).

    ``brep_face`` is the STEP B-rep face of ``face`` (None for other formats).
    """

    candidate: int
    face: int
    point: tuple
    normal: tuple
    fixed: bool
    brep_face: int | None = None

    def to_dict(self) -> dict:
        return {
            "candidate": int(self.candidate),
            "face": int(self.face),
            "brep_face": None if self.brep_face is None else int(self.brep_face),
            "point": _floats(self.point),
            "normal": _floats(self.normal),
            "fixed": bool(self.fixed),
        }


@dataclass(frozen=True)
class Fixture:
    contacts: tuple
    quality: float
    form_closure: bool

    def to_dict(self) -> dict:
        return {
            "contacts": [c.to_dict() for c in self.contacts],
            "quality": float(self.quality),
            "form_closure": bool(self.form_closure),
        }


@dataclass(frozen=True)
class Region:
    """ICR of one movable contact.

    ``candidates`` index the contact mesh, the contact's own triangle first; ``faces`` are the
    input faces they lie in (sorted, unique). The guarantee covers every point of every
    candidate triangle listed, except the first when ``seed_whole`` is false: of that one
    only the contact point itself (its centroid) is guaranteed. A face listed in ``faces`` may
    be only partly covered when the contact mesh refined it; ``whole_faces`` lists the faces
    that are covered entirely, so a locator may go anywhere on them.

    ``area`` (model units squared) is the exact area of what the region guarantees, and
    ``max_move`` the largest distance from the contact within which every surface point is
    in the region: how far the locator may move (:mod:`fixture_core.extent`; 0 when
    ``seed_whole`` is false; ``None`` in JSON when unbounded).
    ``brep_faces`` are the STEP B-rep faces of ``faces`` (sorted, unique; empty for
    other formats).
    """

    contact: int
    candidates: np.ndarray
    faces: np.ndarray
    whole_faces: np.ndarray
    seed_whole: bool = True
    area: float = 0.0
    max_move: float = 0.0
    brep_faces: tuple = ()

    def to_dict(self) -> dict:
        return {
            "contact": int(self.contact),
            "candidates": [int(x) for x in self.candidates],
            "faces": [int(x) for x in self.faces],
            "whole_faces": [int(x) for x in self.whole_faces],
            "seed_whole": bool(self.seed_whole),
            "size": int(len(self.candidates)),
            "area": float(self.area),
            "max_move": float(self.max_move) if np.isfinite(self.max_move) else None,
            "brep_faces": [int(x) for x in self.brep_faces],
        }


@dataclass(frozen=True)
class ICR:
    alpha: float
    min_quality: float
    regions: tuple
    fixture_count: int
    zones: str = "proven"

    def to_dict(self) -> dict:
        return {
            "alpha": float(self.alpha),
            "min_quality": float(self.min_quality),
            "regions": [r.to_dict() for r in self.regions],
            "fixture_count": int(self.fixture_count),
            "zones": self.zones,
        }


@dataclass(frozen=True)
class Frame:
    center_of_mass: tuple
    torque_scale: float
    candidate_count: int
    max_edge: float
    reference: str = "center_of_mass"
    units: str | None = None

    def to_dict(self) -> dict:
        return {
            "center_of_mass": _floats(self.center_of_mass),
            "torque_scale": float(self.torque_scale),
            "candidate_count": int(self.candidate_count),
            "max_edge": None if not np.isfinite(self.max_edge) else float(self.max_edge),
            "reference": self.reference,
            "units": self.units,
        }


@dataclass(frozen=True)
class FixtureResult:
    """Everything :func:`fixture_core.solve` found.

    Attributes
    ----------
    fixture, initial_fixture : Fixture
        The best optimised fixture and the Algorithm 1 fixture it started from.
    alternatives : tuple of Fixture
        Distinct runners-up from other starts, best first.
    icr : ICR
    upper_bound : float or None
        Section 2.3's limit; ``quality_ratio`` is ``quality / upper_bound``.
    frame : Frame
    warnings : tuple of FixtureWarning
        Each with a ``code`` (see :data:`fixture_core.notices.CODES`).
    stats : dict
        ``iterations`` and ``seconds`` per phase, and details of each phase.
    weakest_twist : dict
        The motion the whole surface resists worst (smallest singular vector).
    part : Part
    contact_set : ContactSet
        ``candidate`` indices refer to its triangles; export with ``contact_set.to_trimesh()``.
    contacts_tried : tuple of dict
        ``{"contacts": n, "quality": q}`` for each contact count solved, in order: one entry,
        or with ``contacts="auto"`` every count it tried (from 7 up to the first that reaches
        ``min_quality``, or up to 12).
    basis : fixture_core.icr.RegionBasis or None
        What Algorithm 3 needs to compute the regions again at another alpha
        (:func:`fixture_core.regions_for`): the final contact set and the best fixture.
    """

    fixture: Fixture
    initial_fixture: Fixture
    alternatives: tuple
    icr: ICR
    upper_bound: float | None
    frame: Frame
    warnings: tuple
    stats: dict
    weakest_twist: dict
    part: Part = field(repr=False)
    contact_set: ContactSet = field(repr=False)
    contacts_tried: tuple = ()
    basis: object = field(default=None, repr=False, compare=False)

    @property
    def quality(self) -> float:
        return self.fixture.quality

    @property
    def quality_ratio(self) -> float | None:
        if not self.upper_bound:
            return None
        return float(self.fixture.quality / self.upper_bound)

    def to_dict(self) -> dict:
        """Plain JSON types, in the shape the HTTP API returns."""
        return {
            "fixture": self.fixture.to_dict(),
            "initial_fixture": self.initial_fixture.to_dict(),
            "alternatives": [a.to_dict() for a in self.alternatives],
            "icr": self.icr.to_dict(),
            "upper_bound": None if self.upper_bound is None else float(self.upper_bound),
            "quality_ratio": self.quality_ratio,
            "frame": self.frame.to_dict(),
            "warnings": [w.to_dict() for w in self.warnings],
            "stats": self.stats,
            "weakest_twist": self.weakest_twist,
            "mesh": self.part.summary(brep_table=False),
            "contacts_tried": [dict(t) for t in self.contacts_tried],
        }
