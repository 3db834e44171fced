"""A job's artefacts: every file a client can download about a finished job.

The worker that ran the successful attempt writes them into the job's folder
(``<data_dir>/jobs/<job id>/``) before it reports the result; the API only serves them as
files (:class:`starlette.responses.FileResponse`: ``ETag``, ``Last-Modified``, ``Range``,
``Content-Length``). They depend on nothing but the job's own attempt, so they outlive the
mesh they were computed from, and they go with the job (retention removes the folder).

This module is imported by the API process and by workers alike: names, media types and the
one way of writing a file (whole or not at all). It builds nothing itself.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ARTEFACTS", "Artefact", "BASIS_FILE", "REGION_ARTEFACTS", "artefact_path", "job_dir",
           "regions_dir", "write_atomic"]

#: The arrays Algorithm 3 needs again for a new alpha (``fixture_core.RegionBasis.save``):
#: written by the worker beside the downloads, read by ``POST /v1/jobs/{id}/regions``; not
#: itself a download.
BASIS_FILE = "regions-basis.npz"


@dataclass(frozen=True)
class Artefact:
    """One downloadable file of a succeeded job."""

    name: str
    media_type: str
    description: str


ARTEFACTS: dict[str, Artefact] = {a.name: a for a in [
    Artefact("result.json", "application/json",
             "The result (fixture_core's FixtureResult.to_dict()), byte for byte what "
             "GET /v1/jobs/{id} embeds as 'result' when it is small enough"),
    Artefact("contact-mesh.stl", "model/stl",
             "The refined contact mesh as binary STL; triangle k is candidate k of the result"),
    Artefact("contact-mesh.ply", "application/ply",
             "The refined contact mesh as binary PLY (same triangles and order as the STL)"),
    Artefact("result.glb", "model/gltf-binary",
             "Binary glTF: node contact_mesh (triangle k = candidate k, vertex colours per "
             "triangle: each region in its contact's colour, grey elsewhere), nodes "
             "contact_<i> (sphere at the point) and contact_<i>_arrow (tip at the point, "
             "along the inward normal)"),
    Artefact("result.ply", "application/ply",
             "Binary PLY of the contact mesh with per-face RGBA (triangle k = candidate k)"),
    Artefact("regions.csv", "text/csv; charset=utf-8",
             "Header contact,candidate,face,x,y,z; one row per region candidate (face: the "
             "uploaded file's triangle holding it; x, y, z: its centroid)"),
    Artefact("source-faces.csv", "text/csv; charset=utf-8",
             "Header candidate,face; one row per contact-mesh triangle, in order: the "
             "uploaded file's triangle that candidate lies in"),
]}


#: The files of one set of regions computed at a new alpha, in ``regions/<id>/`` of the job.
REGION_ARTEFACTS: dict[str, Artefact] = {a.name: a for a in [
    Artefact("regions.json", "application/json",
             "The regions at this alpha: id, alpha, and icr in the shape of a result's icr"),
    Artefact("regions.csv", "text/csv; charset=utf-8",
             "Header contact,candidate,face,x,y,z; one row per region candidate, as the "
             "job's regions.csv"),
]}


def regions_dir(jobs_dir: Path | str, job_id: str, regions_id: str | None = None) -> Path:
    """The folder of a job's regions at new alphas (of one set when ``regions_id`` is given)."""
    base = job_dir(jobs_dir, job_id) / "regions"
    return base if regions_id is None else base / regions_id


def job_dir(jobs_dir: Path | str, job_id: str) -> Path:
    """The folder of one job's artefacts."""
    return Path(jobs_dir) / job_id


def artefact_path(jobs_dir: Path | str, job_id: str, name: str) -> Path:
    """Where artefact ``name`` of job ``job_id`` lives (it may not exist)."""
    if name not in ARTEFACTS:
        raise KeyError(f"no artefact {name!r}")
    return job_dir(jobs_dir, job_id) / name


def write_atomic(path: Path | str, content: bytes | str | Iterable[bytes | str]) -> int:
    """Write ``content`` to ``path`` whole or not at all; returns the bytes written.

    The data goes to a temporary name of this process (two attempts of one job never share
    one) and is renamed into place, so a reader sees the old file, the new file or none,
    never half of one. ``content`` may be an iterable of pieces (a large CSV is written
    region by region without being held). On any failure the temporary is removed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pieces = [content] if isinstance(content, bytes | str) else content
    written = 0
    try:
        with open(tmp, "wb") as fh:
            for piece in pieces:
                data = piece.encode() if isinstance(piece, str) else piece
                fh.write(data)
                written += len(data)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return written
