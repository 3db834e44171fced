"""Request bodies: a job's settings, fixed and forbidden contacts, regions at a new alpha, an
evaluation."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    Discriminator,
    Field,
    FiniteFloat,
    PlainValidator,
    StrictBool,
    StrictInt,
    Tag,
    WithJsonSchema,
    model_validator,
)

from fixture_core import params as P

from .common import MAX_FIXED, FaceIndex, MeshId, Vec3, _Strict

__all__ = ["Box", "BrepIndex", "Cone", "Contacts", "EvaluationCreate", "FixedBrepFace", "FixedBrepFaces", "FixedFace", "FixedItem", "FixedPoint", "Forbidden", "JobCreate", "JobSettings", "RegionsCreate", "Sphere", "error_location"]

class FixedFace(_Strict):
    face: FaceIndex


class FixedPoint(_Strict):
    point: Vec3 = Field(description="Snapped to the nearest surface point")


BrepIndex = Annotated[StrictInt, Field(ge=0, description="B-rep face index of a STEP mesh "
                                                         "(the mesh's brep_faces)")]


class FixedBrepFace(_Strict):
    """A contact on a STEP B-rep face: at the centroid of the face's non-sliver triangle
    nearest to the face's area-weighted centroid (as ``{"face": f}`` for that triangle)."""

    brep_face: BrepIndex


class FixedBrepFaces(_Strict):
    """One contact on each listed B-rep face, as ``{"brep_face": k}`` items in this order."""

    brep_faces: list[BrepIndex] = Field(min_length=1, max_length=MAX_FIXED)


class Box(_Strict):
    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _ordered(self):
        if any(lo > hi for lo, hi in zip(self.min, self.max, strict=True)):
            raise ValueError("min must not exceed max on any axis")
        return self


class Sphere(_Strict):
    center: Vec3
    radius: Annotated[FiniteFloat, Field(gt=0)]


class Cone(_Strict):
    """An *allowed* approach cone: contacts only where the inward normal is within the angle."""

    direction: Vec3
    angle_deg: Annotated[FiniteFloat, Field(gt=P.CONE_ANGLE_DEG[0], le=P.CONE_ANGLE_DEG[1])]

    @model_validator(mode="after")
    def _nonzero(self):
        if not P.direction_ok(self.direction):
            raise ValueError(f"direction must be at least {P.MIN_DIRECTION_NORM:g} long "
                             f"(the zero vector, or too short to normalise)")
        return self


class Forbidden(_Strict):
    """Where contacts may not go; ``cones``, when given, restrict contacts to those cones."""

    faces: list[FaceIndex] = Field(default_factory=list, max_length=P.MAX_FORBIDDEN_FACES)
    boxes: list[Box] = Field(default_factory=list, max_length=P.MAX_FORBIDDEN_SHAPES)
    spheres: list[Sphere] = Field(default_factory=list, max_length=P.MAX_FORBIDDEN_SHAPES)
    cones: list[Cone] = Field(default_factory=list, max_length=P.MAX_FORBIDDEN_SHAPES)
    brep_faces: list[BrepIndex] = Field(
        default_factory=list, max_length=P.MAX_FORBIDDEN_FACES,
        description="STEP meshes: B-rep faces whose every triangle is forbidden")
    brep_face: BrepIndex | None = Field(default=None, description="One more such B-rep face")


def _fixed_kind(value) -> str | None:
    if isinstance(value, dict):
        for key in ("point", "face", "brep_face", "brep_faces"):
            if key in value:
                return key
        return None
    if isinstance(value, BaseModel):
        return {FixedPoint: "point", FixedBrepFace: "brep_face",
                FixedBrepFaces: "brep_faces"}.get(type(value), "face")
    return "index"


_FIXED_TAGS = frozenset({"index", "face", "point", "brep_face", "brep_faces"})


def error_location(loc) -> list:
    """A pydantic error location without the ``fixed`` union's tags.

    ``("fixed", 1, "face", "face")`` becomes ``["fixed", 1, "face"]``: the client wrote no
    tag, so the reported field must not contain one.
    """
    out: list = []
    for i, part in enumerate(loc):
        if (part in _FIXED_TAGS and i >= 2 and loc[i - 2] in ("fixed", "contacts")
                and isinstance(loc[i - 1], int)):
            continue
        out.append(part)
    return out

FixedItem = Annotated[
    Annotated[FaceIndex, Tag("index")] | Annotated[FixedFace, Tag("face")]
    | Annotated[FixedPoint, Tag("point")] | Annotated[FixedBrepFace, Tag("brep_face")]
    | Annotated[FixedBrepFaces, Tag("brep_faces")],
    Discriminator(
        _fixed_kind,
        custom_error_type="fixed_contact",
        custom_error_message='a fixed contact is a face index, {"face": i}, '
                             '{"point": [x, y, z]}, {"brep_face": k} or {"brep_faces": [...]}',
    ),
]


def _contacts(value):
    # One validator rather than a union, so that an error names the field "contacts" itself.
    if isinstance(value, str) and value == "auto":
        return value
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f'contacts must be an integer or "auto", got {value!r}')
    if not P.CONTACTS[0] <= value <= P.CONTACTS[1]:
        raise ValueError(f'contacts must be in [{P.CONTACTS[0]}, {P.CONTACTS[1]}] or "auto", got {value}')
    return value


Contacts = Annotated[int | str, PlainValidator(_contacts), WithJsonSchema({
    "anyOf": [{"type": "integer", "minimum": P.CONTACTS[0], "maximum": P.CONTACTS[1]},
              {"type": "string", "enum": ["auto"]}],
    "default": 7,
    "description": 'Number of contacts; "auto": the smallest count from 7 to 12 whose '
                   "quality reaches min_quality (or the best), each listed in the result's "
                   "contacts_tried",
})]


class JobSettings(_Strict):
    """Solver parameters of a job (``fixture_core.solve``) and its time limit."""

    contacts: Contacts = 7
    fixed: list[FixedItem] = Field(
        default_factory=list, max_length=MAX_FIXED,
        description="Contacts fixed beforehand: face indices, {face}, {point} (a point "
                    "must lie within the snap tolerance, 2% of the part size, of the surface), "
                    "or on STEP meshes {brep_face} and {brep_faces} (one contact per B-rep "
                    "face)",
    )
    forbidden: Forbidden | None = None
    min_distance: Annotated[FiniteFloat, Field(
        ge=0, description="Least distance between contacts; at most the part size")] = 0.0
    alpha: Annotated[FiniteFloat, Field(gt=P.ALPHA[0], lt=P.ALPHA[1], description="ICR quality ratio")] = 0.75
    restarts: Annotated[StrictInt, Field(
        ge=P.RESTARTS[0], le=P.RESTARTS[1],
        description="Seeded starts (Algorithm 1 or the best of random subsets, then "
                    "Algorithm 2) before the kicks")] = P.DEFAULT_RESTARTS
    kicks: Annotated[StrictInt, Field(
        ge=P.KICKS[0], le=P.KICKS[1],
        description="Iterated-local-search rounds on the best starts (0: none)")] = P.DEFAULT_KICKS
    alternatives: Annotated[StrictInt, Field(ge=P.ALTERNATIVES[0], le=P.ALTERNATIVES[1])] = 0
    seed: Annotated[StrictInt, Field(ge=P.SEED[0], le=P.SEED[1])] = 0
    method: Literal[P.METHODS] = "exact"
    torque_scale: Annotated[FiniteFloat, Field(
        gt=0, description="Within 0.001-1000 x the part size")] | None = None
    target_candidates: Annotated[StrictInt, Field(
        ge=P.TARGET_CANDIDATES[0], le=P.TARGET_CANDIDATES[1],
        description="Also bounded by the predicted job size (job_max_candidates, ...)")] = 20_000
    max_edge: Annotated[FiniteFloat, Field(
        gt=0, description="At least job_min_max_edge_rel x the part size")] | None = None
    upper_bound: StrictBool = True
    min_quality: Annotated[FiniteFloat, Field(ge=0)] = 0.05
    zones: Literal[P.ZONES] = Field(
        default="paper",
        description="ICR zones with fixed contacts: section 3.4's (default; checked at run time, "
        "the proven ones as the fallback) or the proven ones. icr.zones says which were used")
    body: Annotated[StrictInt, Field(ge=P.BODY[0], le=P.BODY[1])] | None = Field(
        default=None,
        description="Solve this body of a file with several (index in the mesh's "
                    "body_details, largest first: by volume when every body is closed, else "
                    "by area); the other bodies' faces are forbidden and the wrenches are "
                    "about this body's centre of mass")
    bodies: Literal[P.BODY_MODES] = Field(
        default="one",
        description="'one': a file with several bodies is refused (422 multiple-bodies, "
                    "listing them) unless body is given; 'rigid': all bodies are fixtured as "
                    "one rigid assembly")
    time_limit_s: Annotated[FiniteFloat, Field(gt=0)] | None = Field(
        default=None, description="Wall-clock limit; default and maximum are service settings"
    )
    callback_url: Annotated[str, Field(min_length=1, max_length=2048)] | None = Field(
        default=None,
        description="When the job ends (succeeded, failed or cancelled), its summary is "
                    "POSTed here, signed the Standard Webhooks way (webhook-id, "
                    "webhook-timestamp, webhook-signature; secret: GET /v1/webhooks/secret) "
                    "and retried with back-off until a 2xx answer. Must match the service's "
                    "webhook_allow setting (this machine only by default); never stored in "
                    "params")
    time_budget_s: Annotated[FiniteFloat, Field(
        gt=P.TIME_BUDGET[0], le=P.TIME_BUDGET[1])] | None = Field(
        default=None,
        description="Seconds for the solve: the search (starts, kicks) runs until a deadline "
                    "that leaves time for the regions and the upper limit, instead of "
                    "stopping after restarts and kicks; stats.budget says whether it was "
                    "reached. Must be below time_limit_s. The result then depends on the "
                    "machine's speed, not only on seed")


class JobCreate(JobSettings):
    """Body of ``POST /v1/jobs``."""

    mesh_id: MeshId


class RegionsCreate(_Strict):
    """Body of ``POST /v1/jobs/{id}/regions``."""

    alpha: Annotated[FiniteFloat, Field(
        gt=P.ALPHA[0], lt=P.ALPHA[1],
        description="ICR quality ratio: every fixture drawn from the regions has at least "
                    "alpha x the fixture's quality")]


class EvaluationCreate(_Strict):
    """Body of ``POST /v1/evaluations``: a fixture to check on an uploaded mesh."""

    mesh_id: MeshId
    contacts: list[FixedItem] = Field(
        min_length=P.CONTACTS[0], max_length=P.CONTACTS[1],
        description="The fixture: face indices (the face's centroid), {face} or {point} "
                    "(snapped to the surface, at most the snap tolerance, 2% of the part "
                    "size, away)")
    alpha: Annotated[FiniteFloat, Field(gt=P.ALPHA[0], lt=P.ALPHA[1],
                                        description="ICR quality ratio")] = 0.75
    optimise: StrictBool = Field(
        default=False, description="Also run Algorithm 2 from these contacts (all movable)")
    forbidden: Forbidden | None = None
    min_distance: Annotated[FiniteFloat, Field(ge=0)] = 0.0
    torque_scale: Annotated[FiniteFloat, Field(gt=0)] | None = None
    target_candidates: Annotated[StrictInt, Field(
        ge=P.TARGET_CANDIDATES[0], le=P.TARGET_CANDIDATES[1])] = 20_000
    max_edge: Annotated[FiniteFloat, Field(gt=0)] | None = None
    upper_bound: StrictBool = True
    zones: Literal[P.ZONES] = "paper"
    body: Annotated[StrictInt, Field(ge=P.BODY[0], le=P.BODY[1])] | None = None
    bodies: Literal[P.BODY_MODES] = "one"
    seed: Annotated[StrictInt, Field(ge=P.SEED[0], le=P.SEED[1])] = 0


