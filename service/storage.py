"""Meshes: content-addressed STL blobs on disk and their rows in the database.

A mesh's id is the SHA-256 of its bytes, so the same upload twice is the same mesh, and the
blob lives at ``blobs/<first two hex>/<id>.stl``. A blob is written by renaming a finished
temporary file into place, so a reader never sees half a file, and a crash leaves at most a
stray temporary (swept at start-up).

The STL is validated here, at upload, with ``fixture_core.load_part``: that both refuses bad
files with the parser's reason and yields the summary stored with the mesh (the triangle
count bounds every face index a job may name).
"""

from __future__ import annotations

import json
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from .core.db import Database
from .core.problems import ProblemError
from .uploads import ReceivedFile

__all__ = ["MeshRecord", "MeshStore", "inspect_stl"]


@dataclass(frozen=True)
class MeshRecord:
    """A stored mesh: the row of ``meshes`` with its summary decoded."""

    id: str
    bytes: int
    triangles: int
    format: str
    summary: dict
    units: str | None
    filename: str | None
    created_at: float

    @classmethod
    def from_row(cls, row) -> MeshRecord:
        return cls(
            id=row["id"],
            bytes=row["bytes"],
            triangles=row["triangles"],
            format=row["format"],
            summary=json.loads(row["summary"]),
            units=row["units"],
            filename=row["filename"],
            created_at=row["created_at"],
        )


def stl_format(path: Path) -> str:
    """``"binary"`` when the size matches the header's triangle count, else ``"ascii"``.

    The same size test as ``fixture_core.parse_stl``; only called on files it accepted.
    """
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(84)
    if len(head) == 84 and 84 + 50 * int.from_bytes(head[80:84], "little") == size:
        return "binary"
    return "ascii"


def inspect_stl(path: Path, max_triangles: int) -> tuple[dict, str]:
    """Validate an STL file and summarise it; blocking, so run it in a worker thread.

    Returns
    -------
    summary : dict
        ``fixture_core.Part.summary()``.
    format : str

    Raises
    ------
    fixture_core.InvalidMeshError
    """
    import fixture_core as fc

    part = fc.load_part(os.fspath(path), max_triangles=max_triangles)
    return part.summary(), stl_format(path)


class MeshStore:
    """Mesh rows plus blob files.

    Parameters
    ----------
    db : Database
    blob_dir : Path
    """

    def __init__(self, db: Database, blob_dir: Path):
        self.db = db
        self.blob_dir = Path(blob_dir)
        # Serialises "row + blob" changes: a delete must not unlink a blob that a concurrent
        # upload of the same bytes has just re-created. One API process per data directory
        # (the start-up lock in service.main guarantees it), so a thread lock suffices.
        self._lock = threading.Lock()

    def blob_path(self, mesh_id: str) -> Path:
        return self.blob_dir / mesh_id[:2] / f"{mesh_id}.stl"

    def get(self, mesh_id: str) -> MeshRecord | None:
        row = self.db.connect().execute("SELECT * FROM meshes WHERE id = ?", (mesh_id,)).fetchone()
        return None if row is None else MeshRecord.from_row(row)

    def require(self, mesh_id: str) -> MeshRecord:
        mesh = self.get(mesh_id)
        if mesh is None:
            raise ProblemError("mesh-not-found", f"no mesh with id {mesh_id!r}", mesh_id=mesh_id)
        return mesh

    def commit(
        self, upload: ReceivedFile, summary: dict, fmt: str, units: str | None
    ) -> tuple[MeshRecord, bool]:
        """Store a validated upload; returns the mesh and whether it is new.

        Re-uploading known bytes returns the stored mesh. Declared ``units`` are kept from
        the first upload that declares any; declaring other units later is a ``409``.
        """
        mesh_id = upload.sha256
        with self._lock:
            existing = self.get(mesh_id)
            if existing is not None:
                upload.discard()
                if units is None or existing.units == units:
                    return existing, False
                if existing.units is not None:
                    raise ProblemError(
                        "mesh-units-conflict",
                        f"mesh {mesh_id} was uploaded with units {existing.units!r}, "
                        f"not {units!r}",
                        mesh_id=mesh_id,
                        units=existing.units,
                    )
                with self.db.transaction() as tx:
                    tx.execute("UPDATE meshes SET units = ? WHERE id = ?", (units, mesh_id))
                return self.require(mesh_id), False
            target = self.blob_path(mesh_id)
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(upload.path, target)
            record = MeshRecord(
                id=mesh_id,
                bytes=upload.size,
                triangles=int(summary["triangles"]),
                format=fmt,
                summary=summary,
                units=units,
                filename=upload.filename,
                created_at=time.time(),
            )
            with self.db.transaction() as tx:
                tx.execute(
                    "INSERT INTO meshes (id, bytes, triangles, format, summary, units, filename,"
                    " created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                    (record.id, record.bytes, record.triangles, record.format,
                     json.dumps(summary), units, record.filename, record.created_at),
                )
            return record, True

    def delete(self, mesh_id: str) -> None:
        """Delete a mesh and its blob; ``409`` while a job on it is queued or running."""
        with self._lock:
            with self.db.transaction() as tx:
                if tx.execute("SELECT 1 FROM meshes WHERE id = ?", (mesh_id,)).fetchone() is None:
                    raise ProblemError(
                        "mesh-not-found", f"no mesh with id {mesh_id!r}", mesh_id=mesh_id
                    )
                active = tx.execute(
                    "SELECT id FROM jobs WHERE mesh_id = ? AND status IN ('queued', 'running')"
                    " ORDER BY seq",
                    (mesh_id,),
                ).fetchall()
                if active:
                    ids = [row["id"] for row in active]
                    raise ProblemError(
                        "mesh-in-use",
                        f"mesh {mesh_id} has {len(ids)} queued or running job(s); cancel them "
                        f"or wait for them to finish",
                        mesh_id=mesh_id,
                        jobs=ids,
                    )
                tx.execute("DELETE FROM meshes WHERE id = ?", (mesh_id,))
            try:
                os.unlink(self.blob_path(mesh_id))
            except FileNotFoundError:
                pass
