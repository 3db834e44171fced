"""Request and response bodies of the API (pydantic models, hence the OpenAPI schemas).

Request models validate everything that can be checked without the mesh; the checks that
need the mesh (face indices in range, ...) are in :mod:`service.validation`. Response models
document the bodies; the routes build the bodies with :mod:`service.api.views`.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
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
from fixture_core.notices import CODES

from .job_types import JobStatus

__all__ = [
    "BrepFace", "Cone", "ContactsTried", "FixedBrepFace", "FixedBrepFaces", "FixedFace",
    "FixedPoint", "FixtureWarning", "Forbidden", "Health",
    "Job", "JobCreate", "JobList", "JobSettings", "JobSummary", "Mesh", "Problem", "ProblemType",
    "Progress", "Readiness", "Sphere", "Box", "Units", "WebhookDelivery", "WebhookSecret",
    "error_location",
    "Evaluation", "EvaluationCreate", "JobRegions", "JobRegionsList", "RegionsCreate",
]

#: Every range below is read from fixture_core.params, the one place a parameter's limits
#: are written (tests/test_service_limits.py checks the OpenAPI document against it).
MAX_CONTACTS = P.MAX_CONTACTS
MAX_FIXED = P.MAX_FIXED

Units = Literal["um", "mm", "cm", "m", "in", "ft"]
MeshId = Annotated[str, Field(pattern=r"^[0-9a-f]{64}$", description="SHA-256 of the STL bytes")]
Vec3 = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]
FaceIndex = Annotated[StrictInt, Field(ge=0, description="Triangle index in the uploaded file")]


class _Strict(BaseModel):
    # Unknown fields are errors: a typo ("restart") must not silently fall back to a default.
    model_config = ConfigDict(extra="forbid")


class FixtureWarning(BaseModel):
    """A warning: a stable ``code`` to act on, a message, and the values it names."""

    model_config = ConfigDict(extra="allow")

    code: str = Field(description="One of: " + ", ".join(CODES) + " (more may be added)")
    message: str


class ContactsTried(BaseModel):
    contacts: int
    quality: float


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


class BoundingBox(BaseModel):
    min: list[float]
    max: list[float]


class FaceRange(BaseModel):
    first: int = Field(description="Smallest file triangle index of the body")
    last: int = Field(description="Largest file triangle index of the body")
    count: int
    contiguous: bool = Field(description="Whether the body is exactly the faces first..last")


class BodyInfo(BaseModel):
    """One connected component of the file (faces that share a vertex)."""

    index: int = Field(description="The job parameter body that solves it (0 is the largest)")
    triangles: int
    faces: FaceRange
    watertight: bool
    volume: float | None = Field(description="Enclosed volume; null for an open body")
    area: float
    bounding_box: BoundingBox
    center_of_mass: list[float] = Field(
        description="Of the solid when watertight, else the area-weighted surface centroid")


class BrepFace(BaseModel):
    """One B-rep face of a STEP mesh and its analytic surface."""

    index: int = Field(description="What contacts' brep_face, regions' brep_faces and the "
                                   "job parameters fixed/forbidden brep_face(s) refer to")
    type: str = Field(description="plane, cylinder, cone, sphere, torus, or other (a "
                                  "free-form surface)")
    parameters: dict[str, Any] = Field(
        description="The surface's parameters as cascadio gives them, lengths in the file's "
                    "unit: plane origin/normal/x_dir/extent_x/extent_y; cylinder origin/"
                    "axis/radius/extent_angle/extent_height; cone apex/axis/semi_angle/"
                    "ref_radius/...; sphere center/radius/...; torus center/axis/"
                    "major_radius/minor_radius/...")
    area: float = Field(description="Area of its triangles")
    triangles: int = Field(description="Triangles of the tessellation on it")


class Tessellation(BaseModel):
    """How a STEP file was tessellated."""

    linear_deflection: float = Field(description="In the file's unit (the upload's "
                                                 "tolerance, or its default)")
    angular_deflection: float = Field(description="Radians")


class Mesh(BaseModel):
    """A stored part and what loading it found."""

    id: str = Field(description="SHA-256 of the file's bytes (for a STEP upload with an "
                                "explicit tolerance: of '<that>;tolerance=<value>')")
    bytes: int
    format: Literal["binary", "ascii", "step", "obj", "ply", "3mf", "glb"] = Field(
        description="binary or ascii: an STL; otherwise the file's format")
    filename: str | None
    units: Units | None = Field(description="As the file states it (STEP, 3MF), else as "
                                            "declared by the client; null if neither")
    file_units: Units | None = Field(default=None, description="The length unit the file "
                                     "states (STEP, 3MF); null for STL, OBJ, PLY, GLB")
    brep_faces: list[BrepFace] | None = Field(
        default=None, description="STEP: every B-rep face; face indices of the tessellation "
                                  "(file order) map to them. Null for other formats")
    tessellation: Tessellation | None = Field(default=None, description="STEP only")
    created_at: datetime
    triangles: int = Field(description="Triangles in the file: face indices are 0..triangles-1")
    triangles_dropped: int
    dropped_degenerate: int
    dropped_duplicate: int
    watertight: bool
    winding_repaired: bool
    bounding_box: BoundingBox
    volume: float | None
    center_of_mass: list[float]
    bodies: int = Field(description="Connected components; more than one needs the job "
                                    "parameter body or bodies='rigid'")
    body_details: list[BodyInfo] | None = Field(
        description="Each body, largest first (at most 100); null for meshes stored before "
                    "bodies were listed")
    warnings: list[FixtureWarning]


class Progress(BaseModel):
    phase: str | None = Field(description="load, contact_set, feasibility, search, optimize, "
                                          "regions, upper_bound, artefacts")
    iteration: int | None
    best_quality: float | None
    updated_at: datetime | None
    worker_pid: int | None = Field(description="Process id of the worker running this attempt")


class FieldError(BaseModel):
    """One invalid field of a ``validation-error`` problem."""

    location: str = Field(description="Where the field is: body, query, header, path or form")
    field: str = Field(description="Dotted path of the field, e.g. fixed.1.face")
    pointer: str = Field(description="JSON Pointer (RFC 6901) to the field, as a URI fragment")
    detail: str


class Problem(BaseModel):
    """RFC 9457 problem details; problem types may add members."""

    model_config = ConfigDict(extra="allow")

    type: str
    title: str
    status: int | None = None
    detail: str
    instance: str | None = None
    request_id: str | None = Field(default=None, description="X-Request-ID of the request")
    errors: list[FieldError] | None = Field(
        default=None, description="The invalid fields (validation-error problems)")


class ProblemType(BaseModel):
    """Documentation of one problem ``type`` (``GET /problems/{code}``)."""

    type: str = Field(description="The URI that problem bodies carry as their type")
    title: str
    status: int | None = Field(
        description="The HTTP status of problems of this type; null for those that only "
                    "appear inside a job's error (e.g. worker-crashed)")
    description: str


class Contact(BaseModel):
    candidate: int = Field(description="Triangle index in the job's contact mesh")
    face: int = Field(description="Triangle index in the uploaded file")
    brep_face: int | None = Field(default=None, description="STEP meshes: the B-rep face "
                                  "of that triangle; null for other formats")
    point: list[float]
    normal: list[float] = Field(description="Unit normal pointing into the part")
    fixed: bool


class Fixture(BaseModel):
    contacts: list[Contact]
    quality: float
    form_closure: bool


class Region(BaseModel):
    contact: int
    candidates: list[int] = Field(
        description="Contact-mesh triangles of the region, the contact's own first; a locator "
                    "anywhere on any of them keeps the guarantee (on the first only at the "
                    "contact point when seed_whole is false)")
    faces: list[int] = Field(description="Input faces (file order) the region touches")
    whole_faces: list[int] = Field(
        description="Input faces covered entirely: a locator may go anywhere on them")
    seed_whole: bool = Field(
        description="Whether the contact's own triangle is guaranteed everywhere; false on a "
                    "contact mesh too coarse for the zone (a warning says so)")
    size: int
    area: float | None = Field(
        default=None,
        description="Area of what the region guarantees (its triangles; without the "
                    "contact's own when seed_whole is false), in model units squared")
    max_move: float | None = Field(
        default=None,
        description="How far the locator may move: every surface point closer than this to "
                    "the contact (straight-line distance) lies in the region; 0 when "
                    "seed_whole is false, null when unbounded")
    brep_faces: list[int] = Field(default_factory=list, description="STEP meshes: the B-rep "
                                  "faces of faces (sorted); empty for other formats")


class ICR(BaseModel):
    alpha: float
    min_quality: float
    regions: list[Region]
    fixture_count: int
    zones: str = Field(description='The zones used: "paper" (section 3.4, contacts fixed) or '
                       '"proven" (no fixed contacts, more than 7 contacts, asked, or the fallback)')


class Frame(BaseModel):
    center_of_mass: list[float]
    torque_scale: float
    candidate_count: int
    max_edge: float | None
    reference: str
    units: Units | None = Field(default=None, description="The length unit the file states "
                                "(STEP, 3MF) of every coordinate; null when unknown")


class Iterations(BaseModel):
    """Iterations of the search per restart, and of the later phases."""

    model_config = ConfigDict(extra="allow")

    search: list[int] = Field(description="Algorithm 1 swaps, per restart")
    optimize: list[int] = Field(description="Algorithm 2 swaps, per restart")
    search_restarts: list[int]
    search_alternatives: list[int]
    kicks: int | None = Field(default=None, description="Iterated-local-search rounds run")
    kicks_improved: int | None = None
    region_refinement_rounds: int | None = None


class TorqueBox(BaseModel):
    min: list[float]
    max: list[float]


class UpperBoundInfo(BaseModel):
    """How ``upper_bound`` was computed (section 2.3), or why it was not."""

    model_config = ConfigDict(extra="allow")

    method: str
    starts: int | None = None
    torque_box: TorqueBox | None = None
    source: Literal["computed", "cache"] | None = Field(
        default=None,
        description="computed: solved for this job; cache: an earlier job's limit on the same "
                    "mesh and contact-set parameters, reused (the per-mesh cache)")
    torque_box_of: Literal["candidates", "allowed surface"] | None = Field(
        default=None,
        description="The torques the box bounds: the candidates' (the library without a "
                    "cache), or every point of the allowed triangles (with the cache: the "
                    "same box for every search, containing the candidates')")


class BudgetStats(BaseModel):
    """How the search ended: the time budget, whether its deadline stopped the search, and
    the effort spent (also without a budget)."""

    model_config = ConfigDict(extra="allow")

    seconds: float | None = Field(description="time_budget_s; null without one")
    reached: bool = Field(description="Whether the deadline stopped the search")
    starts: int = Field(description="Starts of the search run (restarts, and the new starts "
                                    "made when the best runs stagnated)")
    kicks: int = Field(description="Kicks (iterated-local-search rounds) run")
    reserve_seconds: float | None = Field(
        default=None, description="Seconds the search left for the regions, the upper limit "
                                  "and the growth to more contacts (estimated)")


class Stats(BaseModel):
    """How the solve went: iterations, seconds per phase, and the settings it ran with."""

    model_config = ConfigDict(extra="allow")

    iterations: Iterations
    seconds: dict[str, float] = Field(
        description="Wall-clock seconds per phase (load, contact_set, feasibility, search, "
                    "optimize, diagnose, regions, upper_bound) and total")
    method: str
    restarts: int
    kicks: int
    seed: int
    candidates_allowed: int = Field(description="Candidates not excluded by forbidden")
    fixed_snap_distance: list[float] | None = Field(
        default=None, description="Per fixed contact, the distance it was snapped to the surface")
    upper_bound: UpperBoundInfo | None = None
    coarse_to_fine: bool | None = None
    quality_history: list[float] | None = Field(
        default=None, description="Best quality after each improvement")
    budget: BudgetStats | None = Field(
        default=None, description="Time budget and search effort (results before it: null)")
    failed_restarts: list[dict[str, Any]] = Field(
        default_factory=list,
        description="{restart, stage, error} for each start of the search that raised and was "
                    "skipped (the others went on)")


class WeakestTwist(BaseModel):
    """The motion the allowed contacts resist least (a rotation about an axis, or a
    translation), and how strongly they resist it."""

    model_config = ConfigDict(extra="allow")

    kind: Literal["rotation", "translation"]
    axis: list[float] | None = Field(default=None, description="Unit axis (rotation)")
    point: list[float] | None = Field(default=None, description="A point on the axis (rotation)")
    direction: list[float] | None = Field(default=None,
                                          description="Unit direction (translation)")
    rotation_share: float
    strength: float
    relative_strength: float


class MeshSummary(BaseModel):
    """What loading the part found (the mesh body's fields without the file's)."""

    model_config = ConfigDict(extra="allow")

    triangles: int
    triangles_dropped: int
    dropped_degenerate: int
    dropped_duplicate: int
    watertight: bool
    winding_repaired: bool
    bodies: int
    bounding_box: BoundingBox
    volume: float | None
    center_of_mass: list[float]
    warnings: list[FixtureWarning]


class FixtureResult(BaseModel):
    """``fixture_core.FixtureResult.to_dict()``, unchanged; the core may add members."""

    model_config = ConfigDict(extra="allow")

    fixture: Fixture
    initial_fixture: Fixture
    alternatives: list[Fixture]
    icr: ICR
    upper_bound: float | None
    quality_ratio: float | None
    frame: Frame
    warnings: list[FixtureWarning] = Field(
        description="Objects {code, message, ...}; see the README for every code")
    stats: Stats
    weakest_twist: WeakestTwist
    mesh: MeshSummary
    contacts_tried: list[ContactsTried] = Field(
        default_factory=list,
        description='Quality for each contact count solved (with contacts="auto", every '
                    "count tried)")


class WebhookDelivery(BaseModel):
    """The delivery of a job's end to its ``callback_url``."""

    url: str
    status: Literal["waiting", "pending", "delivered", "failed"] = Field(
        description="waiting: the job has not ended; pending: being sent or retried; "
                    "delivered: a 2xx answer came; failed: given up after "
                    "webhook_max_attempts sends")
    id: str | None = Field(description="The webhook-id header, the same on every retry "
                                       "(null while waiting)")
    event: Literal["job.succeeded", "job.failed", "job.cancelled"] | None = Field(
        description="The payload's type (null while waiting)")
    attempts: int = Field(description="Sends so far")
    last_status_code: int | None = Field(description="HTTP status of the last answer")
    last_error: str | None = Field(description="Why the last send failed (null after a 2xx)")
    next_attempt_at: datetime | None = Field(description="When it is sent next (pending)")
    delivered_at: datetime | None


class WebhookSecret(BaseModel):
    """The secret that signs the caller's webhooks."""

    secret: str = Field(description="whsec_<base64>: HMAC-SHA256 key, base64 after the prefix")
    signature: str = Field(description="How deliveries are signed")


class JobSummary(BaseModel):
    """A job without its result (list entries)."""

    id: str
    mesh_id: str
    params: JobSettings
    status: JobStatus
    progress: Progress | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    attempts: int
    error: Problem | None
    callback_url: str | None = Field(default=None,
                                     description="Where the job's end is posted (webhook)")


class Job(JobSummary):
    result_bytes: int | None = Field(
        description="Size of the result's JSON in bytes (succeeded jobs; else null)")
    result_url: str | None = Field(
        description="GET it for the result as a file, whatever its size (succeeded jobs; "
                    "else null)")
    view_url: str | None = Field(
        description="A link to this job's web view and its downloads that works without an "
                    "API key: a signed token (?token=) that opens this job only and expires "
                    "after the service's view_link_ttl_s (7 days by default). Each response "
                    "carries a fresh one; rotating the view secret revokes them all")
    result: FixtureResult | None = Field(
        description="The result, embedded when it is at most the service's "
                    "result_inline_max_bytes (1 MiB by default); null for a larger one: "
                    "fetch result_url")
    webhook: WebhookDelivery | None = Field(
        default=None, description="The delivery to callback_url (null without one)")


class JobList(BaseModel):
    items: list[JobSummary]
    next_cursor: str | None = Field(description="Pass as ?cursor= for the next page")


class Health(BaseModel):
    status: Literal["ok"]


class Readiness(BaseModel):
    status: Literal["ready", "not ready"]
    checks: dict[str, str]


class RegionsCreate(_Strict):
    """Body of ``POST /v1/jobs/{id}/regions``."""

    alpha: Annotated[FiniteFloat, Field(
        gt=P.ALPHA[0], lt=P.ALPHA[1],
        description="ICR quality ratio: every fixture drawn from the regions has at least "
                    "alpha x the fixture's quality")]


class JobRegions(BaseModel):
    """The regions of a succeeded job's fixture at another alpha (Algorithm 3 only)."""

    id: str = Field(description="The alpha's shortest decimal form: /regions/{id} names them")
    job_id: str
    alpha: float
    icr: ICR = Field(description="In the shape of the result's icr, on the job's contact mesh")
    seconds: float = Field(description="Server time spent computing them")
    url: str
    regions_csv_url: str


class JobRegionsList(BaseModel):
    items: list[dict[str, Any]] = Field(description="{id, alpha, url} of each set computed")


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


class Certificate(BaseModel):
    """Why a fixture is not form closure: ``w . vector >= 0`` for every contact wrench."""

    model_config = ConfigDict(extra="allow")

    kind: str
    vector: list[float]
    margin: float
    twist: dict[str, Any] = Field(description="The motion the certificate describes")


class Optimised(BaseModel):
    fixture: Fixture
    icr: ICR
    moved: list[bool] = Field(description="Per given contact, whether Algorithm 2 moved it")
    iterations: int
    quality_ratio: float | None


class Evaluation(BaseModel):
    """``fixture_core.evaluate(...).to_dict()``."""

    model_config = ConfigDict(extra="allow")

    form_closure: bool
    quality: float
    upper_bound: float | None
    quality_ratio: float | None
    certificate: Certificate | None = Field(description="Without form closure")
    weakest_twist: WeakestTwist
    fixture: Fixture
    snap_distance: list[float]
    icr: ICR | None = Field(description="The regions around the given contacts; null "
                                        "without form closure")
    optimised: Optimised | None
    frame: Frame
    stats: dict[str, Any]
    mesh: MeshSummary
