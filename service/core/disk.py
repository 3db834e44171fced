"""A full or read-only data folder: noticing it, and keeping room to delete.

Three pieces, all for issue 11's full-disk run, where a tenant could not free space
(``DELETE`` answered 507 forty times of forty: SQLite needs room in its WAL to delete):

- :func:`is_disk_full` and :func:`is_unwritable` classify an exception from a write;
- :class:`WriteProbe` says whether the data folder and database take writes now (for
  ``/readyz``, and to answer submissions ``503`` before they fail half-way), cached briefly;
- :class:`DiskReserve` keeps a file of a few MiB in the data folder and gives it up when a
  delete meets a full disk, so the delete can run; it is made again when space is back.
"""

from __future__ import annotations

import errno
import logging
import os
import sqlite3
import threading
import time
from pathlib import Path

__all__ = ["DiskReserve", "WriteProbe", "is_disk_full", "is_unwritable"]

log = logging.getLogger("service.disk")

_FULL = (errno.ENOSPC, errno.EDQUOT)
_UNWRITABLE = (errno.EROFS, errno.EACCES, errno.EPERM, errno.EIO)


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` says the disk (or the database's disk) is full."""
    if isinstance(exc, OSError) and exc.errno in _FULL:
        return True
    if isinstance(exc, sqlite3.OperationalError):
        return "full" in str(exc).lower()
    return type(exc).__name__ == "DiskFull"  # psycopg


def is_unwritable(exc: BaseException) -> bool:
    """Whether ``exc`` is a write the data folder refused: full, read-only, or failing."""
    if is_disk_full(exc):
        return True
    if isinstance(exc, OSError) and not isinstance(exc, ConnectionError):
        return exc.errno in _UNWRITABLE
    if isinstance(exc, sqlite3.OperationalError):
        text = str(exc).lower()
        return "readonly" in text or "read-only" in text or "disk i/o" in text
    return False


class WriteProbe:
    """Whether a small file can be written, synced and removed in ``folder`` now.

    Parameters
    ----------
    folder : Path
        Where the probe file goes (the data folder's ``tmp``).
    db : Database or PostgresDatabase
        Its ``check_writable()`` is part of the probe.
    ttl_s : float
        How long an answer is reused: submissions ask on every request.
    """

    def __init__(self, folder: Path, db, ttl_s: float = 1.0):
        self.folder, self.db, self.ttl_s = Path(folder), db, ttl_s
        self._lock = threading.Lock()
        self._at = -float("inf")
        self._failure: str | None = None

    def failure(self, cached: bool = True, database: bool = True) -> str | None:
        """``None`` when writable, else what failed (for a problem's detail).

        ``database=False`` probes the folder only (and is what is cached): a submission's
        own database write reports a locked or failing database more precisely.
        """
        with self._lock:
            fresh = cached and time.monotonic() - self._at < self.ttl_s
            failure = self._failure
        if not fresh:
            failure = self._probe()
            with self._lock:
                self._at, self._failure = time.monotonic(), failure
        if failure is None and database:
            failure = self._probe_database()
        return failure

    def _probe(self) -> str | None:
        path = self.folder / f"write-probe-{os.getpid()}-{threading.get_ident()}"
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            try:
                os.write(fd, b"\0" * 4096)
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError as exc:
            return f"the data folder cannot be written ({errno.errorcode.get(exc.errno, exc)})"
        finally:
            try:
                path.unlink()
            except OSError:
                pass
        return None

    def _probe_database(self) -> str | None:
        try:
            self.db.check_writable()
        except Exception as exc:  # any failure here means "cannot take writes now"
            return f"the database cannot be written ({type(exc).__name__}: {exc})"
        return None


class DiskReserve:
    """A file of ``size`` bytes kept in the data folder as room for deletes.

    Parameters
    ----------
    path : Path
    size : int
        Bytes; ``0`` turns the reserve off.
    """

    def __init__(self, path: Path, size: int):
        self.path, self.size = Path(path), size
        self._lock = threading.Lock()

    @property
    def held(self) -> bool:
        try:
            return self.path.stat().st_size >= self.size
        except OSError:
            return False

    def ensure(self) -> bool:
        """Make the reserve if it is missing and there is room; whether it is held now."""
        if self.size <= 0:
            return False
        with self._lock:
            if self.held:
                return True
            try:
                fs = os.statvfs(self.path.parent)
            except OSError:
                return False
            if fs.f_bavail * fs.f_frsize < 4 * self.size:
                return False  # taking the last room back would fill the disk again
            tmp = self.path.with_suffix(".tmp")
            try:
                with open(tmp, "wb") as fh:
                    # Written, not truncated to length: a sparse file would reserve nothing.
                    chunk = b"\0" * (1 << 20)
                    left = self.size
                    while left > 0:
                        left -= fh.write(chunk[:min(left, len(chunk))])
                    fh.flush()
                    os.fsync(fh.fileno())
                os.replace(tmp, self.path)
                return True
            except OSError:
                try:
                    tmp.unlink()
                except OSError:
                    pass
                return False

    def release(self) -> bool:
        """Give the reserve up; whether there was one to give."""
        with self._lock:
            try:
                self.path.unlink()
            except FileNotFoundError:
                return False
            log.warning("the data folder is full: released the %d-byte reserve so that a "
                        "delete can run; it is made again when there is room", self.size)
            return True

    def freeing(self, action, *args, **kwargs):
        """Run ``action``; when it meets a full disk, release the reserve and run it again."""
        try:
            return action(*args, **kwargs)
        except Exception as exc:
            if not is_disk_full(exc) or not self.release():
                raise
            return action(*args, **kwargs)
