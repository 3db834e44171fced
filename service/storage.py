"""Meshes: content-addressed blobs on disk and their rows in the database.

A mesh's id is the SHA-256 of its bytes, so the same upload twice is the same mesh, and the
blob lives at ``blobs/<first two hex>/<id>.stl`` (the uploaded bytes, whatever their format).
A file of another format than STL also has its tessellation stored beside it, at
``<id>.tess.npz`` (:func:`fixture_core.formats.save_tessellation`), written at upload by the
inspection: jobs read that, so a stored mesh keeps its face indices even if the STEP
tessellator changes. A STEP upload with an explicit ``tolerance`` is another tessellation
of the same bytes, so its id is the SHA-256 of ``"<SHA-256 of the bytes>;tolerance=<value>"``.
A blob is written by renaming a finished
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
from .job_types import require_owner
from .quotas import Quotas, check_stored_bytes
from .uploads import ReceivedFile

__all__ = ["MeshRecord", "MeshStore", "inspect_stl", "inspect_upload", "mesh_geometry",
           "mesh_id_of"]

#: Suffix of the stored tessellation of a non-STL upload, and of the same triangles as a
#: binary STL (facet k is face k: what the web page draws and a client may download).
TESSELLATION_SUFFIX = ".tess.npz"
TESSELLATION_STL_SUFFIX = ".tess.stl"


def mesh_id_of(sha256: str, tolerance: float | None) -> str:
    """The mesh id of an upload: its SHA-256, or for an explicit STEP tolerance a hash of
    that and the tolerance (another tessellation of the same bytes is another mesh)."""
    if tolerance is None:
        return sha256
    import hashlib

    return hashlib.sha256(f"{sha256};tolerance={float(tolerance)!r}".encode()).hexdigest()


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
    summary = part.summary()
    # What fixture_core.check_job needs to predict a job's size without the mesh.
    summary["measure"] = fc.PartMeasure.of(part).to_dict()
    return summary, stl_format(path)


def inspect_upload(path: Path, max_triangles: int, filename: str | None = None,
                   media_type: str | None = None, tolerance: float | None = None
                   ) -> tuple[dict, str]:
    """Read an upload of any supported format, summarise it, and store its tessellation.

    STL goes through :func:`inspect_stl` unchanged. Any other format is read by
    :func:`fixture_core.formats.read_mesh`, and its tessellation is written to
    ``<path>.tess.npz`` for :meth:`MeshStore.commit` to move beside the blob.

    Returns
    -------
    summary : dict
    format : str
        ``binary`` or ``ascii`` (STL), else the format's name (``step``, ``obj``, ...).
    """
    import fixture_core as fc
    from fixture_core.formats import detect_file_format, read_mesh, save_tessellation

    fmt = detect_file_format(path, filename, media_type)
    if fmt == "stl" and tolerance is None:
        return inspect_stl(path, max_triangles)
    # (An STL with a tolerance is refused by read_mesh, naming the parameter.)
    read = read_mesh(path, filename=filename, format=fmt, linear_deflection=tolerance,
                     max_triangles=max_triangles)
    part = fc.load_part(read)
    summary = part.summary()
    summary["measure"] = fc.PartMeasure.of(part).to_dict()
    save_tessellation(read, os.fspath(path) + TESSELLATION_SUFFIX)
    _write_binary_stl(read.triangles, os.fspath(path) + TESSELLATION_STL_SUFFIX)
    return summary, read.format


def _write_binary_stl(triangles, path: str) -> None:
    import numpy as np

    records = np.zeros(len(triangles), [("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)),
                                        ("attr", "<u2")])
    tri = np.asarray(triangles, np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    records["normal"] = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    records["vertices"] = tri
    with open(path, "wb") as fh:
        fh.write(b"fixture-service tessellation: facet k is face k".ljust(80, b" "))
        fh.write(np.uint32(len(records)).tobytes())
        fh.write(records.tobytes())


def _file_triangles(path: Path, buf, max_triangles: int | None):
    """Chunks of a stored mesh's triangles: its tessellation, or the STL itself."""
    if os.fspath(path).endswith(TESSELLATION_SUFFIX):
        from fixture_core.formats import read_tessellation

        yield read_tessellation(path).triangles
        return
    from fixture_core.stl import iter_triangles

    yield from iter_triangles(buf, max_triangles=max_triangles)


def mesh_geometry(path: Path, summary: dict, points: list, max_triangles: int | None = None):
    """A stored mesh's :class:`fixture_core.PartMeasure` and its distances to ``points``.

    Blocking (run it in a worker thread). The measure comes from the summary stored at
    upload; only meshes stored before it was kept, and jobs with fixed points, read the
    file, memory-mapped and a chunk of 65,536 triangles at a time (about 5 MB), so that no
    request holds a whole mesh.

    Returns
    -------
    measure : fixture_core.PartMeasure
    distances : (len(points),) float64
        Distance from each point to the nearest non-degenerate triangle of the file.
    """
    import mmap

    import numpy as np

    import fixture_core as fc
    from fixture_core.params import surface_distance

    stored = summary.get("measure")
    measure = fc.PartMeasure(**stored) if stored else None
    if measure is not None and not points:
        return measure, np.zeros(0)
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
        if measure is None:
            n, area, edge_sq = 0, 0.0, 0.0
            lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
            for tri in _file_triangles(path, buf, max_triangles):
                m = fc.PartMeasure.of_triangles(tri)
                n, area, edge_sq = n + m.triangles, area + m.area, edge_sq + m.edge_sq
                pts = tri.reshape(-1, 3)
                lo, hi = np.minimum(lo, pts.min(0)), np.maximum(hi, pts.max(0))
            measure = fc.PartMeasure(n, area, edge_sq, float(np.linalg.norm(hi - lo)))
        if not points:
            return measure, np.zeros(0)
        min_area = fc.DEFAULT_TOLERANCES.area(measure.size)
        distances = surface_distance(np.asarray(points, np.float64),
                                     _file_triangles(path, buf, max_triangles), min_area)
    return measure, distances


class MeshStore:
    """Mesh rows plus blob files.

    Parameters
    ----------
    db : Database
    blob_dir : Path
    """

    def __init__(self, db: Database, blob_dir: Path, quotas: Quotas | None = None):
        self.db = db
        self.blob_dir = Path(blob_dir)
        self.quotas = quotas if quotas is not None else Quotas()
        # Serialises "row + blob" changes: a delete must not unlink a blob that a concurrent
        # upload of the same bytes has just re-created. One API process per data directory
        # (the data-directory lock taken in service.api.deps guarantees it), so a thread lock suffices.
        self._lock = threading.Lock()

    def blob_path(self, mesh_id: str) -> Path:
        """The uploaded bytes."""
        return self.blob_dir / mesh_id[:2] / f"{mesh_id}.stl"

    def tessellation_path(self, mesh_id: str, suffix: str = TESSELLATION_SUFFIX) -> Path:
        return self.blob_dir / mesh_id[:2] / f"{mesh_id}{suffix}"

    def triangles_stl_path(self, mesh_id: str) -> Path:
        """The mesh's triangles in file order as a binary STL: the blob itself for an STL."""
        tess = self.tessellation_path(mesh_id, TESSELLATION_STL_SUFFIX)
        return tess if tess.exists() else self.blob_path(mesh_id)

    def geometry_path(self, mesh_id: str) -> Path:
        """What a job loads: the stored tessellation of a non-STL mesh, else the STL."""
        tess = self.tessellation_path(mesh_id)
        return tess if tess.exists() else self.blob_path(mesh_id)

    def _unlink_blob(self, mesh_id: str) -> None:
        for path in (self.blob_path(mesh_id), self.tessellation_path(mesh_id),
                     self.tessellation_path(mesh_id, TESSELLATION_STL_SUFFIX)):
            try:
                os.unlink(path)
            except FileNotFoundError:
                pass

    def get(self, mesh_id: str, *, owner: str) -> MeshRecord | None:
        """The mesh, as ``owner`` sees it (their declared units, file name and time).

        Another tenant's mesh is ``None``, exactly like one that does not exist.
        """
        row = self.db.connect().execute(
            "SELECT m.id, m.bytes, m.triangles, m.format, m.summary, o.units, o.filename,"
            " o.created_at FROM meshes m JOIN mesh_owners o ON o.mesh_id = m.id "
            "WHERE m.id = ? AND o.owner = ?", (mesh_id, require_owner(owner, "mesh"))).fetchone()
        return None if row is None else MeshRecord.from_row(row)

    def require(self, mesh_id: str, *, owner: str) -> MeshRecord:
        mesh = self.get(mesh_id, owner=owner)
        if mesh is None:
            raise ProblemError("mesh-not-found", f"no mesh with id {mesh_id!r}", mesh_id=mesh_id)
        return mesh

    def commit(
        self, upload: ReceivedFile, summary: dict, fmt: str, units: str | None, *, owner: str
    ) -> tuple[MeshRecord, bool]:
        """Store a validated upload; returns the mesh and whether it is new *to the caller*.

        Re-uploading known bytes returns the stored mesh. Declared ``units`` are kept from
        the caller's first upload that declares any; declaring other units later is a
        ``409``. Bytes another tenant uploaded before are new to this caller (``True``):
        the answer does not reveal that someone else has the same file.

        Nothing is half-stored: the blob is renamed into place and the rows are inserted in
        one transaction; when that fails the blob is removed again (unless it was there
        before).
        """
        mesh_id = upload.mesh_id
        owner = require_owner(owner, "mesh")
        with self._lock:
            exists = self.db.connect().execute(
                "SELECT 1 FROM meshes WHERE id = ?", (mesh_id,)).fetchone() is not None
            mine = self._owner_row(mesh_id, owner) if exists else None
            if mine is not None:
                upload.discard()
                if units is None or mine["units"] == units:
                    return self._as_owner(mesh_id, owner), False
                if mine["units"] is not None:
                    raise ProblemError(
                        "mesh-units-conflict",
                        f"mesh {mesh_id} was uploaded with units {mine['units']!r}, "
                        f"not {units!r}",
                        mesh_id=mesh_id,
                        units=mine["units"],
                    )
                with self.db.transaction() as tx:
                    tx.execute("UPDATE mesh_owners SET units = ? WHERE mesh_id = ? AND owner = ?",
                               (units, mesh_id, owner))
                return self._as_owner(mesh_id, owner), False
            try:
                # New to this tenant, so it counts against its quota even when another
                # tenant's copy of the bytes is already stored.
                check_stored_bytes(self.db.connect(), owner, upload.size, self.quotas)
            except ProblemError:
                upload.discard()
                raise
            now = time.time()
            if exists:
                upload.discard()
                with self.db.transaction() as tx:
                    tx.execute(
                        "INSERT INTO mesh_owners (mesh_id, owner, units, filename, created_at)"
                        " VALUES (?, ?, ?, ?, ?)", (mesh_id, owner, units, upload.filename, now))
                return self._as_owner(mesh_id, owner), True
            target = self.blob_path(mesh_id)
            target.parent.mkdir(parents=True, exist_ok=True)
            for suffix in (TESSELLATION_STL_SUFFIX, TESSELLATION_SUFFIX):
                # First the tessellation, then the blob: a blob without its tessellation
                # would be solved from the raw bytes.
                src = Path(os.fspath(upload.path) + suffix)
                if src.exists():
                    os.replace(src, self.tessellation_path(mesh_id, suffix))
            os.replace(upload.path, target)
            record = MeshRecord(
                id=mesh_id,
                bytes=upload.size,
                triangles=int(summary["triangles"]),
                format=fmt,
                summary=summary,
                units=units,
                filename=upload.filename,
                created_at=now,
            )
            try:
                with self.db.transaction() as tx:
                    # DO NOTHING: another API replica (shared PostgreSQL store) may have
                    # stored the same bytes a moment ago; its blob is this blob.
                    tx.execute(
                        "INSERT INTO meshes (id, bytes, triangles, format, summary, units,"
                        " filename, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?) "
                        "ON CONFLICT (id) DO NOTHING",
                        (record.id, record.bytes, record.triangles, record.format,
                         json.dumps(summary), units, record.filename, record.created_at),
                    )
                    tx.execute(
                        "INSERT INTO mesh_owners (mesh_id, owner, units, filename, created_at)"
                        " VALUES (?, ?, ?, ?, ?) ON CONFLICT (mesh_id, owner) DO NOTHING",
                        (mesh_id, owner, units, upload.filename, now))
            except BaseException:
                # No row, so no blob either: a blob without a row would never be served,
                # and never cleaned up.
                self._unlink_blob(mesh_id)
                raise
            return record, True

    def _owner_row(self, mesh_id: str, owner: str):
        return self.db.connect().execute(
            "SELECT * FROM mesh_owners WHERE mesh_id = ? AND owner = ?", (mesh_id, owner)
        ).fetchone()

    def _as_owner(self, mesh_id: str, owner: str) -> MeshRecord:
        return self.require(mesh_id, owner=owner)

    def delete(self, mesh_id: str, *, owner: str) -> None:
        """Delete ``owner``'s mesh; ``409`` while a job of theirs on it is queued or running.

        The blob and the mesh row go when no tenant holds the mesh any more.
        """
        owner = require_owner(owner, "mesh")
        with self._lock:
            with self.db.transaction() as tx:
                found = tx.execute("SELECT 1 FROM mesh_owners WHERE mesh_id = ? AND "
                                   "owner = ?", (mesh_id, owner))
                if found.fetchone() is None:
                    raise ProblemError(
                        "mesh-not-found", f"no mesh with id {mesh_id!r}", mesh_id=mesh_id
                    )
                active = tx.execute(
                    "SELECT id FROM jobs WHERE mesh_id = ? AND status IN ('queued', 'running')"
                    " AND owner = ? ORDER BY seq", (mesh_id, owner)).fetchall()
                if active:
                    ids = [row["id"] for row in active]
                    raise ProblemError(
                        "mesh-in-use",
                        f"mesh {mesh_id} has {len(ids)} queued or running job(s); cancel them "
                        f"or wait for them to finish",
                        mesh_id=mesh_id,
                        jobs=ids,
                    )
                tx.execute("DELETE FROM mesh_owners WHERE mesh_id = ? AND owner = ?",
                           (mesh_id, owner))
                if tx.execute("SELECT 1 FROM mesh_owners WHERE mesh_id = ?",
                              (mesh_id,)).fetchone() is not None:
                    return  # another tenant still has it
                tx.execute("DELETE FROM meshes WHERE id = ?", (mesh_id,))
            self._unlink_blob(mesh_id)
            self._drop_cache(mesh_id)

    def _drop_cache(self, mesh_id: str) -> None:
        """Remove the solver cache entries of a mesh whose blob is gone
        (:mod:`service.store.partcache`: ``data_dir/cache/<mesh id>-<key>.json``)."""
        for entry in (self.blob_dir.parent / "cache").glob(f"{mesh_id}-*.json"):
            try:
                entry.unlink()
            except OSError:
                pass

    def purge_unreferenced(self, older_than: float) -> list[str]:
        """Retention: drop meshes held since before ``older_than`` that no job references.

        Per tenant: a tenant's hold on a mesh goes when it is older than the cut-off and no
        job of that tenant refers to it; a mesh nobody holds any more loses its row and blob.
        A mesh with a job (of anyone) on it is kept. Returns the ids whose blobs were deleted.
        """
        with self._lock:
            with self.db.transaction() as tx:
                tx.execute(
                    "DELETE FROM mesh_owners WHERE created_at < ? AND NOT EXISTS (SELECT 1 FROM "
                    "jobs j WHERE j.mesh_id = mesh_owners.mesh_id AND j.owner = "
                    "mesh_owners.owner)", (older_than,))
                rows = tx.execute(
                    "SELECT id FROM meshes m WHERE created_at < ? AND NOT EXISTS (SELECT 1 FROM "
                    "mesh_owners o WHERE o.mesh_id = m.id) AND NOT EXISTS (SELECT 1 FROM jobs j"
                    " WHERE j.mesh_id = m.id)", (older_than,)).fetchall()
                ids = [r["id"] for r in rows]
                tx.executemany("DELETE FROM meshes WHERE id = ?", [(i,) for i in ids])
            for mesh_id in ids:
                self._unlink_blob(mesh_id)
                self._drop_cache(mesh_id)
        return ids
