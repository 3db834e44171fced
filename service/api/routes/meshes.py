"""``/v1/meshes``: upload, describe, download and delete STL files."""

from __future__ import annotations

import functools
from typing import Annotated, get_args

from anyio import to_thread
from fastapi import APIRouter, Query, Request
from fastapi.responses import FileResponse, JSONResponse, Response

from ...core.problems import ProblemError, field_error, validation_problem
from ...models import Mesh, Units
from ...storage import MeshRecord
from ...uploads import ReceivedFile, receive_upload
from ...validation import check_units
from ..deps import MeshStoreDep, Services, ServicesDep, owner_of
from ..errors import problem_responses
from ..files import HeldFileResponse, binary_media_type
from ..views import mesh_body, resource_url

router = APIRouter(prefix="/v1/meshes", tags=["meshes"])

_BINARY = {"schema": {"type": "string", "format": "binary"}}
#: The raw upload types the spec declares (a subset of RAW_STL_TYPES).
DECLARED_RAW_TYPES = ("application/octet-stream", "model/stl")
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
                             "description": "The STL file, binary or ASCII"},
                    "units": {"type": "string", "enum": list(get_args(Units))},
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
                      form_fields: frozenset[str] = frozenset({"units"})
                      ) -> tuple[ReceivedFile, str | None]:
    """Stream the request's STL to disk and settle its declared units.

    Returns the upload (with its other form fields, e.g. ``params`` of ``/v1/solve``) and
    the units from the query or the form (they must agree when both are given).
    """
    settings = services.settings
    upload = await receive_upload(request, settings.tmp_dir, settings.max_upload_bytes,
                                  form_fields=form_fields, max_parts=settings.max_form_fields)
    try:
        units = check_units(units_query, "query")
        form_units = check_units(upload.fields.get("units"), "form")
        if units is not None and form_units is not None and units != form_units:
            raise validation_problem([field_error(
                ["units"], f"the query says {units!r} and the form says {form_units!r}",
                location="form")])
    except BaseException:
        upload.discard()
        raise
    return upload, units or form_units


async def store_stl(services: Services, upload: ReceivedFile, units: str | None, owner: str
                    ) -> tuple[MeshRecord, bool]:
    """Validate a received STL and move it into the store; returns (mesh, created)."""
    try:
        # Parsing is CPU and memory work: it runs in a one-shot process (at most `workers` at
        # once), so the API process only moves the bytes and never holds a parsed mesh.
        summary, fmt = await services.inspector.inspect(upload.path,
                                                        services.settings.max_triangles)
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
    summary="Upload an STL (multipart field 'file' or raw body)",
    status_code=201,
    response_model=Mesh,
    openapi_extra={"requestBody": UPLOAD_BODY},
    responses={
        200: {"model": Mesh, "description": "These bytes were uploaded before: the same mesh"},
        201: {"description": "Stored; Location is the mesh's URL"},
        **problem_responses("bad-request", "mesh-units-conflict", "payload-too-large",
                            "unsupported-media-type", "invalid-mesh"),
    },
)
async def upload_mesh(
    request: Request,
    services: ServicesDep,
    units: Annotated[Units | None, Query(description="Units of the coordinates (echoed)")] = None,
) -> Response:
    """Store an STL; its id is the SHA-256 of the bytes, so re-uploading is harmless.

    ``422 invalid-mesh`` names the defect (``reason``): empty, truncated, not_stl,
    count_mismatch, non_finite, degenerate or too_many_triangles.
    """
    upload, units = await receive_stl(request, services, units)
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
    responses={200: {"content": {"model/stl": _BINARY}, "description": "The uploaded bytes"},
               **problem_responses("mesh-not-found")},
)
def download_mesh(mesh_id: str, request: Request, store: MeshStoreDep) -> FileResponse:
    """The original file, byte for byte."""
    mesh = store.require(mesh_id, owner=owner_of(request))
    # Held open from here on: a DELETE racing this download cannot cut it or make it a 500.
    return HeldFileResponse(store.blob_path(mesh.id),
                            ProblemError("mesh-not-found", f"no mesh with id {mesh_id!r}",
                                         mesh_id=mesh_id),
                            media_type=binary_media_type(request.headers.get("accept"),
                                                         "model/stl"),
                            filename=mesh.filename or f"{mesh.id}.stl")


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

