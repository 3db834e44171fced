"""``/v1/jobs/{id}/result.glb``, ``result.ply`` and ``regions.csv``: a result for CAD and PLM.

The files are built on request by :mod:`fixture_core.export` from the job's stored result and
its contact mesh (``contact-mesh.stl`` in the job's folder, triangle k = candidate k).
"""

from __future__ import annotations

import json
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import Response

import fixture_core as fc
from fixture_core import export

from ...core.problems import ProblemError
from ...jobs import JobRecord, JobStatus
from ..deps import Services, ServicesDep
from ..errors import problem_responses

router = APIRouter(prefix="/v1/jobs", tags=["exports"])


def _succeeded(services: Services, job_id: str) -> tuple[JobRecord, Path]:
    """The job and its contact mesh file; 404 unknown job, 409 not succeeded."""
    job = services.queue.require(job_id)
    if job.status is not JobStatus.succeeded:
        raise ProblemError("result-not-available",
                           f"job {job_id} is {job.status.value}, not succeeded",
                           job_id=job_id, job_status=job.status.value)
    path = services.settings.jobs_dir / job_id / "contact-mesh.stl"
    if not path.is_file() or job.result_json is None:
        raise ProblemError("not-found", f"the contact mesh of job {job_id} is missing")
    return job, path


def _load(services: Services, job_id: str):
    """The job, its result dict and its contact-mesh triangles (file order)."""
    job, path = _succeeded(services, job_id)
    return job, json.loads(job.result_json), fc.parse_stl(path.read_bytes())


def _download(media_type: str, what: str) -> dict:
    return {200: {"content": {media_type: {"schema": {"type": "string", "format": "binary"}}},
                  "description": what},
            **problem_responses("job-not-found", "result-not-available")}


def _attachment(job_id: str, name: str) -> dict:
    return {"Content-Disposition": f'attachment; filename="{job_id}-{name}"'}


@router.get(
    "/{job_id}/result.glb",
    operation_id="downloadResultGlb",
    name="downloadResultGlb",
    response_class=Response,
    responses=_download("model/gltf-binary",
                        "Binary glTF: node contact_mesh (triangle k = candidate k, vertex "
                        "colours per triangle: each region in its contact's colour, grey "
                        "elsewhere), nodes contact_<i> (sphere at the point) and "
                        "contact_<i>_arrow (tip at the point, along the inward normal)"),
)
def result_glb(job_id: str, services: ServicesDep) -> Response:
    """The fixture as glTF 2.0 (GLB) for CAD and PLM viewers: regions coloured, contacts marked."""
    _, result, tris = _load(services, job_id)
    return Response(export.to_glb(result, tris), media_type="model/gltf-binary",
                    headers=_attachment(job_id, "result.glb"))


@router.get(
    "/{job_id}/result.ply",
    operation_id="downloadResultPly",
    name="downloadResultPly",
    response_class=Response,
    responses=_download("application/ply",
                        "Binary PLY of the contact mesh with per-face RGBA (triangle k = "
                        "candidate k)"),
)
def result_ply(job_id: str, services: ServicesDep) -> Response:
    """The contact mesh coloured by region (each contact's colour; grey outside the regions)."""
    _, result, tris = _load(services, job_id)
    return Response(export.to_ply(result, tris), media_type="application/ply",
                    headers=_attachment(job_id, "result.ply"))


@router.get(
    "/{job_id}/regions.csv",
    operation_id="downloadRegionsCsv",
    name="downloadRegionsCsv",
    response_class=Response,
    responses=_download("text/csv",
                        "Header contact,candidate,face,x,y,z; one row per region candidate "
                        "(face: the uploaded file's triangle holding it; x, y, z: its "
                        "centroid)"),
)
def regions_csv(job_id: str, services: ServicesDep) -> Response:
    """Every candidate of every independent contact region, one CSV row each."""
    job, result, tris = _load(services, job_id)
    file_triangles = None
    if any(len(r["faces"]) > 1 for r in result["icr"]["regions"]):
        blob = services.store.blob_path(job.mesh_id)
        if not blob.is_file():
            raise ProblemError("not-found", f"the mesh {job.mesh_id} of job {job_id} was "
                                            f"deleted: its faces are needed for the CSV")
        file_triangles = fc.parse_stl(blob.read_bytes())
    text = export.regions_csv(result, tris, file_triangles=file_triangles)
    return Response(text, media_type="text/csv; charset=utf-8",
                    headers=_attachment(job_id, "regions.csv"))
