"""Shared types of the API's bodies: units, ids, warnings, the strict base model."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    FiniteFloat,
    StrictInt,
)

from fixture_core import params as P
from fixture_core.notices import CODES

__all__ = ["ContactsTried", "FaceIndex", "FixtureWarning", "MeshId", "Units", "Vec3"]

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


