"""Exception tree of fixture_core.

Every error the library raises on purpose derives from :class:`FixtureError`. Each subclass
has a stable ``code`` (the service turns it into a problem ``type``) and a message that names
the offending values, so that a user can fix the input without reading the source.
"""

from __future__ import annotations

__all__ = [
    "FixtureError",
    "InvalidMeshError",
    "InvalidParameterError",
    "MultipleBodiesError",
    "LimitExceededError",
    "NoFormClosureError",
    "SnapError",
    "SolveCancelled",
]


class FixtureError(Exception):
    """Base of every error raised by fixture_core on purpose."""

    code = "fixture-error"

    def __init__(self, message: str, **details):
        super().__init__(message)
        self.message = message
        self.details = details

    def to_dict(self) -> dict:
        return {"code": self.code, "message": self.message, **self.details}


class InvalidMeshError(FixtureError):
    """The input is not a usable triangle mesh.

    ``reason`` is one of ``empty``, ``truncated``, ``not_stl``, ``count_mismatch``,
    ``non_finite``, ``degenerate``, ``too_many_triangles``.
    """

    code = "invalid-mesh"

    def __init__(self, message: str, reason: str, **details):
        super().__init__(message, reason=reason, **details)
        self.reason = reason


class InvalidParameterError(FixtureError):
    """A solver parameter is out of range or inconsistent with the mesh."""

    code = "invalid-parameter"

    def __init__(self, message: str, parameter: str, **details):
        super().__init__(message, parameter=parameter, **details)
        self.parameter = parameter


class MultipleBodiesError(FixtureError):
    """The file holds several bodies and the call did not say which to solve.

    ``bodies`` lists each (largest first, at most 100): ``index``, ``triangles``, ``faces``
    (first and last file index, count), ``watertight``, ``volume``, ``area``,
    ``bounding_box``, ``center_of_mass``; ``count`` is the number of bodies. Pass
    ``body=<index>`` to solve one, or ``bodies="rigid"`` for a rigid assembly.
    """

    code = "multiple-bodies"

    def __init__(self, message: str, count: int, bodies: list, **details):
        super().__init__(message, count=count, bodies=bodies, parameter="body", **details)
        self.count = count
        self.bodies = bodies


class LimitExceededError(InvalidParameterError):
    """A job is predicted to cost more than a limit allows (``fixture_core.params``).

    ``limit`` names the limit, ``limit_value`` is its value and ``predicted`` the job's
    predicted value; ``parameter`` is the one to change.
    """

    code = "limit-exceeded"

    def __init__(self, message: str, limit: str, limit_value, predicted, parameter: str,
                 **details):
        super().__init__(message, parameter=parameter, limit=limit, limit_value=limit_value,
                         predicted=predicted, **details)
        self.limit = limit
        self.limit_value = limit_value
        self.predicted = predicted


class SnapError(InvalidParameterError):
    """A fixed contact given as a point lies too far from the surface."""

    code = "snap-too-far"


class NoFormClosureError(FixtureError):
    """No form-closure fixture exists with the allowed candidates.

    ``certificate`` is a 6-vector ``e`` with ``W e >= 0`` for every allowed candidate wrench
    ``W`` (a supporting hyperplane through the origin), or the free twist when the candidate
    wrenches do not span R^6.
    """

    code = "no-form-closure"

    def __init__(self, message: str, certificate=None, kind: str = "", **details):
        cert = None if certificate is None else [float(x) for x in certificate]
        super().__init__(message, certificate=cert, kind=kind, **details)
        self.certificate = cert
        self.kind = kind


class SolveCancelled(FixtureError):
    """The progress callback asked the solver to stop."""

    code = "cancelled"
