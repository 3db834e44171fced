"""``/v1/meshes``: upload, describe, download and delete meshes (STL, STEP, OBJ, PLY, 3MF,
GLB)."""

from __future__ import annotations

import functools
import math
from typing import Annotated, get_args

from anyio import to_thread
from fastapi import APIRouter, Query, Request
from fastapi.responses import FileResponse, JSONResponse, Response

from ...core.problems import ProblemError, field_error, validation_problem
from ...models import Mesh, Units
from ...storage import MeshRecord, mesh_id_of
from ...uploads import ReceivedFile, receive_upload
from ...validation import check_units
from ..deps import MeshStoreDep, Services, ServicesDep, owner_of
from ..errors import problem_responses
from ..files import HeldFileResponse, binary_media_type
from ..views import mesh_body, resource_url

router = APIRouter(prefix="/v1/meshes", tags=["meshes"])

_BINARY = {"schema": {"type": "string", "format": "binary"}}
#: The raw upload types the spec declares (a subset of RAW_TYPES): one per format, so that
#: a generated client has one body variant each.
DECLARED_RAW_TYPES = ("application/octet-stream", "model/stl", "model/step", "model/obj",
                      "model/ply", "model/3mf", "model/gltf-binary")
TOLERANCE_DOC = ("STEP only: the tessellation's linear deflection (largest distance between "
                 "triangles and the B-rep surface) in the file's length unit; default 0.001 "
                 "times the part's bounding-box diagonal, accepted from 1e-5 to 0.05 times "
                 "it. Another tolerance is another tessellation, hence another mesh id")
#: Media type of each stored format's original bytes.
FORMAT_MEDIA_TYPES = {"binary": "model/stl", "ascii": "model/stl", "step": "model/step",
                      "obj": "model/obj", "ply": "model/ply", "3mf": "model/3mf",
                      "glb": "model/gltf-binary"}
_EXTENSION = {"binary": "stl", "ascii": "stl", "step": "step", "obj": "obj", "ply": "ply",
              "3mf": "3mf", "glb": "glb"}
#: The upload bodies are read from the raw request stream, so they are described by hand.
UPLOAD_BODY = {
    "required": True,
    "content": {
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "required": ["file"],
                "properties": {
                    "file": {"type": "string", "format": "binary",
                             "description": "The part: STL (binary or ASCII), STEP (.stp, "
                                            ".step), OBJ, PLY, 3MF or GLB; the format is "
                                            "read from the bytes, the file name and the "
                                            "part's Content-Type"},
                    "units": {"type": "string", "enum": list(get_args(Units))},
                    "tolerance": {"type": "number", "exclusiveMinimum": 0,
                                  "description": TOLERANCE_DOC},
                },
            }
        },
        # The raw body: the other STL types in RAW_STL_TYPES (and curl's default form type)
        # are accepted too, but declaring them makes code generators emit duplicate or
        # broken body variants.
        **{t: _BINARY for t in DECLARED_RAW_TYPES},
    },
}


async def receive_stl(request: Request, services: Services, units_query: str | None,
                      form_fields: frozenset[str] = frozenset({"units"}),
                      tolerance_query: float | None = None,
                      ) -> tuple[ReceivedFile, str | None]:
    """Stream the request's file (any supported format) to disk and settle its declared
    units and STEP tolerance.

    Returns the upload (with its other form fields, e.g. ``params`` of ``/v1/solve``, and
    ``tolerance`` set) and the units from the query or the form (they must agree when both
    are given; so must the tolerances).
    """
    settings = services.settings
    upload = await receive_upload(request, settings.tmp_dir, settings.max_upload_bytes,
                                  form_fields=form_fields | {"tolerance"},
                                  max_parts=settings.max_form_fields)
    try:
        units = check_units(units_query, "query")
        form_units = check_units(upload.fields.get("units"), "form")
        if units is not None and form_units is not None and units != form_units:
            raise validation_problem([field_error(
                ["units"], f"the query says {units!r} and the form says {form_units!r}",
                location="form")])
        form_tol = _tolerance(upload.fields.get("tolerance"))
        if tolerance_query is not None and form_tol is not None and tolerance_query != form_tol:
            raise validation_problem([field_error(
                ["tolerance"], f"the query says {tolerance_query!r} and the form says "
                               f"{form_tol!r}", location="form")])
        upload.tolerance = tolerance_query if tolerance_query is not None else form_tol
    except BaseException:
        upload.discard()
        raise
    return upload, units or form_units


def _tolerance(text: str | None) -> float | None:
    if text is None or not text.strip():
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise validation_problem([field_error(
            ["tolerance"], f"tolerance must be a positive number, got {text!r}",
            location="form")])
    return value


async def store_stl(services: Services, upload: ReceivedFile, units: str | None, owner: str
                    ) -> tuple[MeshRecord, bool]:
    """Validate a received file and move it into the store; returns (mesh, created).

    Units the file states (STEP, 3MF) are the mesh's units; declared units must agree.
    """
    try:
        # Parsing (and STEP tessellation) is CPU and memory work: it runs in a one-shot
        # process (at most `workers` at once), so the API process only moves the bytes and
        # never holds a parsed mesh.
        summary, fmt = await services.inspector.inspect(
            upload.path, services.settings.max_triangles, upload.filename, upload.media_type,
            upload.tolerance)
        file_units = summary.get("units")
        if units is not None and file_units is not None and units != file_units:
            raise validation_problem([field_error(
                ["units"], f"the file states its length unit as {file_units!r}, but "
                           f"{units!r} was declared", location="query")])
        units = units or file_units
        upload.mesh_id = mesh_id_of(upload.sha256, upload.tolerance)
        mesh, created = await to_thread.run_sync(
            functools.partial(services.store.commit, upload, summary, fmt, units, owner=owner))
    except BaseException:
        upload.discard()
        raise
    if created:
        services.metrics.uploads.inc()
        services.metrics.upload_bytes.inc(upload.size)
    return mesh, created


@router.post(
    "",
    operation_id="uploadMesh",
    name="uploadMesh",
    summary="Upload a part: STL, STEP, OBJ, PLY, 3MF or GLB (multipart field 'file' or raw "
            "body)",
    status_code=201,
    response_model=Mesh,
    openapi_extra={"requestBody": UPLOAD_BODY},
    responses={
        200: {"model": Mesh, "description": "These bytes were uploaded before: the same mesh"},
        201: {"description": "Stored; Location is the mesh's URL"},
        **problem_responses("bad-request", "mesh-units-conflict", "payload-too-large",
                            "unsupported-media-type", "invalid-mesh", "validation-error",
                            "invalid-parameter"),
    },
)
async def upload_mesh(
    request: Request,
    services: ServicesDep,
    units: Annotated[Units | None, Query(
        description="Units of the coordinates (echoed); a STEP or 3MF file states its own, "
                    "which a declared unit must match")] = None,
    tolerance: Annotated[float | None, Query(gt=0, allow_inf_nan=False,
                                             description=TOLERANCE_DOC)] = None,
) -> Response:
    """Store a part; its id is the SHA-256 of the bytes, so re-uploading is harmless.

    STL (binary or ASCII), STEP (``.stp``/``.step``, ``model/step``), OBJ, PLY, 3MF and GLB
    are read; the format comes from the bytes' signature, then the file name, then the
    Content-Type. A STEP file is tessellated with Open CASCADE at ``tolerance`` and every
    triangle keeps its B-rep face (``brep_faces`` lists them).

    ``422 invalid-mesh`` names the defect (``reason``): empty, truncated, not_stl,
    count_mismatch, non_finite, degenerate, too_many_triangles, unreadable (a STEP, OBJ,
    PLY, 3MF or GLB file its reader refused), wrong_format (the name or type promises a
    format the bytes are not) or unsupported_format (IGES, ...).
    """
    upload, units = await receive_stl(request, services, units, tolerance_query=tolerance)
    mesh, created = await store_stl(services, upload, units, owner_of(request))
    location = resource_url(request, f"/v1/meshes/{mesh.id}")
    return JSONResponse(mesh_body(mesh), status_code=201 if created else 200,
                        headers={"Location": location})


@router.get(
    "/{mesh_id}",
    operation_id="getMesh",
    name="getMesh",
    response_model=Mesh,
    responses=problem_responses("mesh-not-found"),
)
async def get_mesh(mesh_id: str, request: Request, store: MeshStoreDep) -> JSONResponse:
    """What loading the file found: triangle counts, watertightness, bounding box, ..."""
    # On the event loop like GET /v1/jobs/{id}: one WAL read by primary key.
    return JSONResponse(mesh_body(store.require(mesh_id, owner=owner_of(request))))


@router.get(
    "/{mesh_id}/stl",
    operation_id="downloadMeshStl",
    name="downloadMeshStl",
    response_class=FileResponse,
    responses={200: {"content": {"model/stl": _BINARY},
                      "description": "The uploaded bytes (served as model/step, model/obj, "
                                     "... for meshes uploaded in those formats)"},
               **problem_responses("mesh-not-found")},
)
def download_mesh(mesh_id: str, request: Request, store: MeshStoreDep) -> FileResponse:
    """The original file, byte for byte, whatever its format."""
    mesh = store.require(mesh_id, owner=owner_of(request))
    # Held open from here on: a DELETE racing this download cannot cut it or make it a 500.
    return HeldFileResponse(store.blob_path(mesh.id),
                            ProblemError("mesh-not-found", f"no mesh with id {mesh_id!r}",
                                         mesh_id=mesh_id),
                            media_type=binary_media_type(
                                request.headers.get("accept"),
                                FORMAT_MEDIA_TYPES.get(mesh.format, "model/stl")),
                            filename=mesh.filename
                            or f"{mesh.id}.{_EXTENSION.get(mesh.format, 'stl')}")


@router.get(
    "/{mesh_id}/triangles.stl",
    operation_id="downloadMeshTriangles",
    name="downloadMeshTriangles",
    summary="The mesh's triangles as STL, facet k being face k",
    response_class=FileResponse,
    responses={200: {"content": {"model/stl": _BINARY},
                     "description": "For an STL upload its own bytes; for STEP, OBJ, PLY, "
                                    "3MF and GLB the stored tessellation (float32), in the "
                                    "file order that face indices refer to"},
               **problem_responses("mesh-not-found")},
)
def download_mesh_triangles(mesh_id: str, request: Request, store: MeshStoreDep
                            ) -> FileResponse:
    """The triangles face indices refer to, as STL: what a viewer draws to pick faces."""
    mesh = store.require(mesh_id, owner=owner_of(request))
    return HeldFileResponse(store.triangles_stl_path(mesh.id),
                            ProblemError("mesh-not-found", f"no mesh with id {mesh_id!r}",
                                         mesh_id=mesh_id),
                            media_type=binary_media_type(request.headers.get("accept"),
                                                         "model/stl"),
                            filename=f"{mesh.id}-triangles.stl")


@router.delete(
    "/{mesh_id}",
    operation_id="deleteMesh",
    name="deleteMesh",
    status_code=204,
    response_class=Response,
    responses=problem_responses("mesh-not-found", "mesh-in-use"),
)
def delete_mesh(mesh_id: str, request: Request, services: ServicesDep) -> Response:
    """Delete a mesh; refused (409) while a job on it is queued or running.

    Finished jobs on the mesh keep their results and contact meshes. Works on a full disk:
    the service gives up its reserve file for it.
    """
    services.reserve.freeing(services.store.delete, mesh_id, owner=owner_of(request))
    return Response(status_code=204)

