"""The SQLite database: connections, transactions and the schema.

One file under the data directory holds meshes and the job queue. It runs in WAL mode so
that the pollers' reads never wait for the dispatcher's writes, with ``synchronous=NORMAL``:
a committed transaction survives the process being killed (only a power cut can lose the
last ones), which is what the restart guarantee needs.

Connections are per thread. The API's request handlers run in a thread pool and the
dispatcher in its own thread; each gets its own connection on first use, and all of them
are closed by :meth:`Database.close`.
"""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["Database", "SCHEMA_VERSION"]

SCHEMA_VERSION = 2

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS meshes (
    id         TEXT PRIMARY KEY,          -- SHA-256 of the uploaded bytes, lower-case hex
    bytes      INTEGER NOT NULL,
    triangles  INTEGER NOT NULL,          -- triangles in the file: the range of face indices
    format     TEXT NOT NULL,             -- 'binary' or 'ascii'
    summary    TEXT NOT NULL,             -- JSON of fixture_core's Part.summary()
    units      TEXT,                      -- as declared by the client, never guessed
    filename   TEXT,
    created_at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS jobs (
    seq             INTEGER PRIMARY KEY AUTOINCREMENT,  -- queue and listing order
    id              TEXT NOT NULL UNIQUE,
    mesh_id         TEXT NOT NULL,
    params          TEXT NOT NULL,        -- JSON, defaults filled in
    time_limit_s    REAL NOT NULL,
    status          TEXT NOT NULL,
    progress        TEXT,                 -- JSON
    created_at      REAL NOT NULL,
    started_at      REAL,
    finished_at     REAL,
    attempts        INTEGER NOT NULL DEFAULT 0,
    error           TEXT,                 -- JSON problem details
    result          TEXT,                 -- JSON, fixture_core's FixtureResult.to_dict()
    idempotency_key TEXT UNIQUE,          -- '<owner>:<key>' when keys are configured
    request_hash    TEXT,
    owner           TEXT NOT NULL DEFAULT ''  -- see mesh_owners
);
CREATE INDEX IF NOT EXISTS jobs_status_seq ON jobs (status, seq);
CREATE INDEX IF NOT EXISTS jobs_mesh_seq ON jobs (mesh_id, seq);
-- Meshes are content-addressed, so two tenants uploading the same bytes share one blob and
-- one meshes row; each tenant's access (and what they declared) is a row here. The owner is
-- a prefix of the API key's SHA-256, '' when no keys are configured.
CREATE TABLE IF NOT EXISTS mesh_owners (
    mesh_id    TEXT NOT NULL REFERENCES meshes (id) ON DELETE CASCADE,
    owner      TEXT NOT NULL,
    units      TEXT,
    filename   TEXT,
    created_at REAL NOT NULL,
    PRIMARY KEY (mesh_id, owner)
);
"""

#: Version 1 -> 2: owners of jobs and meshes (everything existing belongs to owner '').
_MIGRATE_1_2 = [
    "ALTER TABLE jobs ADD COLUMN owner TEXT NOT NULL DEFAULT ''",
    "INSERT OR IGNORE INTO mesh_owners (mesh_id, owner, units, filename, created_at) "
    "SELECT id, '', units, filename, created_at FROM meshes",
]
_INDEXES = "CREATE INDEX IF NOT EXISTS jobs_owner_seq ON jobs (owner, seq);"



class Database:
    """A SQLite file shared by the API threads and the dispatcher thread.

    Parameters
    ----------
    path : Path
        The database file; its directory must exist.
    busy_timeout_s : float
        How long a writer waits for another writer before ``database is locked``.
    """

    def __init__(self, path: Path, busy_timeout_s: float = 10.0):
        self.path = Path(path)
        self.busy_timeout_s = busy_timeout_s
        self._local = threading.local()
        self._all: list[sqlite3.Connection] = []
        self._lock = threading.Lock()
        self._closed = False

    def connect(self) -> sqlite3.Connection:
        """This thread's connection, opened on first use."""
        conn = getattr(self._local, "conn", None)
        if conn is None:
            if self._closed:
                raise RuntimeError("the database is closed")
            # isolation_level=None: no implicit transactions; transaction() issues BEGIN.
            # check_same_thread=False only so that close() may close it from another thread.
            conn = sqlite3.connect(
                self.path,
                timeout=self.busy_timeout_s,
                isolation_level=None,
                check_same_thread=False,
            )
            conn.row_factory = sqlite3.Row
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=NORMAL")
            conn.execute("PRAGMA foreign_keys=ON")
            self._local.conn = conn
            with self._lock:
                self._all.append(conn)
        return conn

    @contextmanager
    def transaction(self, immediate: bool = True) -> Iterator[sqlite3.Connection]:
        """A transaction on this thread's connection, committed on success.

        ``immediate`` takes the write lock at the start, so that a read-check-write sequence
        (queue limit, idempotency key, mesh in use) cannot interleave with another writer.
        """
        conn = self.connect()
        conn.execute("BEGIN IMMEDIATE" if immediate else "BEGIN")
        try:
            yield conn
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        else:
            conn.execute("COMMIT")

    def migrate(self) -> None:
        """Create the tables when missing and check the schema version."""
        conn = self.connect()
        conn.executescript(_SCHEMA)
        with self.transaction() as tx:
            row = tx.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
            if row is None:
                tx.execute(
                    "INSERT INTO meta (key, value) VALUES ('schema_version', ?)",
                    (str(SCHEMA_VERSION),),
                )
            elif int(row["value"]) == 1:
                for statement in _MIGRATE_1_2:
                    tx.execute(statement)
                tx.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'",
                           (str(SCHEMA_VERSION),))
            elif int(row["value"]) != SCHEMA_VERSION:
                raise RuntimeError(
                    f"{self.path} has schema version {row['value']}, this service expects "
                    f"{SCHEMA_VERSION}"
                )
        conn.executescript(_INDEXES)

    def check_writable(self) -> None:
        """Raise unless a write transaction can be taken and committed now (for /readyz)."""
        with self.transaction() as tx:
            tx.execute(
                "INSERT INTO meta (key, value) VALUES ('ready_probe', '1') "
                "ON CONFLICT(key) DO UPDATE SET value = excluded.value"
            )

    def close(self) -> None:
        """Close every thread's connection."""
        with self._lock:
            self._closed = True
            conns, self._all = self._all, []
        for conn in conns:
            try:
                conn.close()
            except sqlite3.Error:
                pass
