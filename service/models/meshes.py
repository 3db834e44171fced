"""An uploaded mesh as the API describes it (bodies, B-rep faces, tessellation)."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import (
    BaseModel,
    Field,
)

from .common import FixtureWarning, Units

__all__ = ["BodyInfo", "BoundingBox", "BrepFace", "FaceRange", "Mesh", "Tessellation"]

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


