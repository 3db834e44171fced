"""A data directory from before access control (schema 1) keeps working after the upgrade.

Everything in it becomes the anonymous tenant's (owner ``''``), which is what a service
without keys uses, so nothing already accepted is lost or hidden by the upgrade.
"""

from __future__ import annotations

import sqlite3

from service.core.db import SCHEMA_VERSION, Database
from service.jobs import JobQueue
from service.storage import MeshStore

SCHEMA_1 = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE meshes (id TEXT PRIMARY KEY, bytes INTEGER NOT NULL, triangles INTEGER NOT NULL,
    format TEXT NOT NULL, summary TEXT NOT NULL, units TEXT, filename TEXT,
    created_at REAL NOT NULL);
CREATE TABLE jobs (seq INTEGER PRIMARY KEY AUTOINCREMENT, id TEXT NOT NULL UNIQUE,
    mesh_id TEXT NOT NULL, params TEXT NOT NULL, time_limit_s REAL NOT NULL,
    status TEXT NOT NULL, progress TEXT, created_at REAL NOT NULL, started_at REAL,
    finished_at REAL, attempts INTEGER NOT NULL DEFAULT 0, error TEXT, result TEXT,
    idempotency_key TEXT UNIQUE, request_hash TEXT);
INSERT INTO meta VALUES ('schema_version', '1');
INSERT INTO meshes VALUES ('ab', 84, 1, 'binary', '{"triangles": 1}', 'mm', 'a.stl', 1.0);
INSERT INTO jobs (id, mesh_id, params, time_limit_s, status, created_at)
    VALUES ('j1', 'ab', '{}', 10, 'succeeded', 2.0);
"""


def test_schema_1_is_migrated_to_the_anonymous_tenant(tmp_path):
    path = tmp_path / "fixture.sqlite3"
    conn = sqlite3.connect(path)
    conn.executescript(SCHEMA_1)
    conn.close()
    db = Database(path)
    db.migrate()
    db.migrate()  # idempotent
    try:
        version = db.connect().execute(
            "SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0]
        assert int(version) == SCHEMA_VERSION
        # As a request of a service without keys (the anonymous tenant, owner ""):
        mesh = MeshStore(db, tmp_path / "blobs").get("ab", owner="")
        assert mesh is not None and mesh.units == "mm" and mesh.filename == "a.stl"
        job = JobQueue(db, 10).get("j1", owner="")
        assert job is not None and job.status.value == "succeeded"
        # Some key's tenant sees none of it:
        assert MeshStore(db, tmp_path / "blobs").get("ab", owner="0123456789abcdef") is None
        assert JobQueue(db, 10).get("j1", owner="0123456789abcdef") is None
        assert JobQueue(db, 10).list_jobs(owner="0123456789abcdef") == []
    finally:
        db.close()
