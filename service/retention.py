"""Retention: what the service deletes by itself, and when.

Finished jobs older than ``result_retention_s`` go with their folders; then meshes that no
job references and nobody has held since before the same cut-off; and upload temporaries
left by a crash mid-upload. The executors call :func:`sweep` at each housekeeping.
"""

from __future__ import annotations

import logging
import shutil
import time
from pathlib import Path

__all__ = ["TMP_MAX_AGE_S", "sweep"]

log = logging.getLogger("service.retention")

#: Upload temporaries older than this were left by a crash mid-upload.
TMP_MAX_AGE_S = 3600.0


def sweep(settings, queue, store, now: float | None = None) -> tuple[list[str], list[str]]:
    """One retention pass; returns the ids of the jobs and meshes deleted."""
    now = time.time() if now is None else now
    jobs, meshes = [], []
    if settings.result_retention_s > 0:
        cutoff = now - settings.result_retention_s
        jobs = queue.purge_finished(cutoff)
        for job_id in jobs:
            shutil.rmtree(settings.jobs_dir / job_id, ignore_errors=True)
        meshes = store.purge_unreferenced(cutoff)
        if jobs or meshes:
            log.info("retention: purged %d finished jobs and %d unreferenced meshes",
                     len(jobs), len(meshes),
                     extra={"purged_jobs": len(jobs), "purged_meshes": len(meshes)})
    for path in Path(settings.tmp_dir).glob("upload-*"):
        try:
            if path.stat().st_mtime < now - TMP_MAX_AGE_S:
                path.unlink()
        except OSError:
            pass  # gone meanwhile, or a read-only disk: the next sweep tries again
    return jobs, meshes
