"""Warnings as objects: a stable ``code`` a client can act on, a message, and the values.

Every warning fixture_core gives (on a :class:`~fixture_core.Part` or a
:class:`~fixture_core.FixtureResult`) is a :class:`FixtureWarning`; its JSON form is
``{"code": ..., "message": ..., **details}``. Codes are a contract, like result fields: add
new ones, never rename.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["CODES", "FixtureWarning", "as_dict", "warning"]

#: Every code, and when it is given.
CODES = {
    # The mesh (Part.warnings, also in the result's mesh summary and warnings).
    "degenerate_faces": "zero-area triangles were dropped (never offered as contacts)",
    "duplicate_faces": "triangles repeating an earlier one were dropped",
    "open_mesh": "the mesh is not watertight: the reference point is the surface centroid",
    "winding_repaired": "some triangles were flipped to make the winding consistent/outward",
    "multiple_bodies": "the mesh has several disconnected bodies: a solve needs body or "
                       "bodies='rigid'",
    "body_selected": "one body of a file with several was solved (body=<index>)",
    "rigid_assembly": "the bodies of a file were fixtured as one rigid assembly",
    "units_assumed": "the file's length unit is unknown: the coordinates' unit is assumed",
    # The fixture's quality is below min_quality; the cause the solver found.
    "nearly_symmetric": "the part barely resists some twist at all (a sphere, a cylinder)",
    "too_few_contacts": "a short solve with more contacts reaches min_quality",
    "constrained": "the same solve without some of the user's constraints is far better",
    "low_quality": "the quality is below min_quality and none of the causes above was found",
    # The regions and the fixed contacts.
    "partial_seed_region": "a contact's own triangle is larger than its zone",
    "seeds_trimmed": "a contact's own triangle comes nearer than min_distance to another "
                     "region, so on it only the contact point is kept",
    "paper_zones_fallback": "section 3.4's zones failed their run-time check; the proven "
                            "zones were used",
    "fixed_snapped": "a fixed contact given as a point was moved onto the surface",
    # The search itself.
    "restart_failed": "a restart of the search raised an error; the others went on",
    # A warning stored as plain text before warnings had codes.
    "legacy": "a warning recorded before warnings were objects (message only)",
}

#: Old plain-text warnings, by a phrase they contain, and their codes.
_LEGACY = (("degenerate", "degenerate_faces"), ("duplicate", "duplicate_faces"),
           ("not watertight", "open_mesh"), ("winding", "winding_repaired"),
           ("disconnected bodies", "multiple_bodies"), ("nearly symmetric", "nearly_symmetric"),
           ("regions of contacts", "partial_seed_region"), ("was snapped", "fixed_snapped"))


@dataclass(frozen=True)
class FixtureWarning:
    """One warning.

    Attributes
    ----------
    code : str
        One of :data:`CODES`.
    message : str
        For people; names the values.
    details : dict
        Plain-JSON values the message names (counts, qualities, face indices, ...).
    """

    code: str
    message: str
    details: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"code": self.code, "message": self.message, **self.details}

    def __str__(self) -> str:
        return self.message


def warning(code: str, message: str, **details) -> FixtureWarning:
    """A :class:`FixtureWarning`; ``code`` must be one of :data:`CODES`."""
    if code not in CODES:
        raise ValueError(f"unknown warning code {code!r}")
    return FixtureWarning(code, message, details)


def as_dict(w) -> dict:
    """JSON form of a warning: a :class:`FixtureWarning`, its dict, or an old plain string.

    Strings (stored before warnings had codes) get the code their text implies, else
    ``legacy``.
    """
    if isinstance(w, FixtureWarning):
        return w.to_dict()
    if isinstance(w, dict):
        return w
    text = str(w)
    code = next((c for phrase, c in _LEGACY if phrase in text), "legacy")
    return {"code": code, "message": text}
