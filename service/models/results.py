"""A solve's result, progress, problems, regions at a new alpha and evaluations."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
)

from .common import ContactsTried, FixtureWarning, Units
from .meshes import BoundingBox

__all__ = ["BudgetStats", "Certificate", "Contact", "Evaluation", "FieldError", "Fixture", "FixtureResult", "Frame", "ICR", "Iterations", "JobRegions", "JobRegionsList", "MeshSummary", "Optimised", "Problem", "ProblemType", "Progress", "Region", "Stats", "TorqueBox", "UpperBoundInfo", "WeakestTwist"]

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
