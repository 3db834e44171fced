"""fixture_core: form-closure fixtures and independent contact regions on triangle meshes.

An implementation of Roa & Suarez (2007), "Determining fixturing points for complex objects",
with the closed forms of ``shared/notes/geometry.md``. Entry point: :func:`solve`.
"""

from .contacts import ContactSet, build_contact_set
from .errors import (
    FixtureError,
    InvalidMeshError,
    InvalidParameterError,
    LimitExceededError,
    MultipleBodiesError,
    NoFormClosureError,
    SnapError,
    SolveCancelled,
)
from .evaluate import Evaluation, evaluate
from .formats import Tessellation, read_mesh
from .icr import RegionBasis, regions_for
from .notices import FixtureWarning
from .params import JobEstimate, JobLimits, PartMeasure, check_job, validate_params
from .part import Part, load_part
from .quality import hull_quality, quality, simplex_quality
from .result import FixtureResult
from .solver import solve
from .stl import parse_stl
from .tolerances import DEFAULT_TOLERANCES, Tolerances

__all__ = [
    "ContactSet",
    "DEFAULT_TOLERANCES",
    "Evaluation",
    "FixtureError",
    "FixtureResult",
    "FixtureWarning",
    "InvalidMeshError",
    "InvalidParameterError",
    "MultipleBodiesError",
    "JobEstimate",
    "JobLimits",
    "LimitExceededError",
    "NoFormClosureError",
    "Part",
    "PartMeasure",
    "Tessellation",
    "RegionBasis",
    "SnapError",
    "SolveCancelled",
    "Tolerances",
    "build_contact_set",
    "check_job",
    "evaluate",
    "hull_quality",
    "load_part",
    "parse_stl",
    "quality",
    "read_mesh",
    "regions_for",
    "simplex_quality",
    "solve",
    "validate_params",
]
