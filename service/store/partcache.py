"""The per-mesh cache of the solver: torque scale and upper limit, one JSON file per entry.

The core computes the default torque scale and section 2.3's upper limit from the part and
the contact-set parameters only (:mod:`fixture_core.partcache`) and takes a mapping to read
and fill. The service keeps one such mapping per mesh and contact-set parameters in
``data_dir/cache/<mesh id>-<contact_set_key>.json``, so the second job on a mesh (any seed,
restarts, kicks, alpha, contacts) skips the upper-limit optimisation.

Safe under concurrent workers without locks: an entry is written to a unique temporary name
and renamed into place, so a reader sees a whole old file, a whole new one or none; two
workers filling one entry at once both write valid entries and the last one stays. A file
that cannot be read or parsed counts as empty, and a failed write is only logged: the cache
can never fail a job.
"""

from __future__ import annotations

import json
import logging
import os
import uuid
from pathlib import Path

from fixture_core.partcache import contact_set_key

__all__ = ["cache_dir_of", "cache_path", "load_entry", "save_entry"]

log = logging.getLogger("service.worker")


def cache_dir_of(out_dir: str | Path) -> Path:
    """``data_dir/cache`` from a job's folder ``data_dir/jobs/<id>`` (both executors')."""
    return Path(out_dir).resolve().parent.parent / "cache"


def cache_path(cache_dir: Path, blob_path: str | Path, solve_kwargs: dict) -> Path:
    """The entry of this mesh (its blob's content id) and these contact-set parameters."""
    mesh = Path(blob_path).name.split(".")[0]
    return Path(cache_dir) / f"{mesh}-{contact_set_key(solve_kwargs)}.json"


def load_entry(path: Path) -> dict:
    try:
        entry = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return entry if isinstance(entry, dict) else {}


def save_entry(path: Path, entry: dict, before: dict) -> bool:
    """Write ``entry`` when it differs from ``before`` (what was read); whether it wrote."""
    if entry == before:
        return False
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps(entry, allow_nan=False, separators=(",", ":")))
        os.replace(tmp, path)
        return True
    except (OSError, ValueError) as exc:
        log.warning("the solver cache entry %s was not written: %s", path.name, exc)
        try:
            tmp.unlink()
        except OSError:
            pass
        return False
