"""Per-tenant quotas: queued jobs, running jobs and stored bytes.

A tenant is an API key's owner id (``''`` for everyone when no keys are configured). The
limits keep one tenant from filling the instance for the others: queued jobs and stored
bytes are refused with ``429 quota-exceeded`` (naming the quota, the limit and the usage,
with ``Retry-After``); running jobs are a limit of the dispatcher, which also takes the next
job from the tenant with the fewest running jobs (see :meth:`service.jobs.JobQueue.claim_next`).
"""

from __future__ import annotations

from dataclasses import dataclass

from .core.problems import ProblemError

__all__ = ["Quotas", "check_stored_bytes", "quota_problem", "stored_bytes"]


@dataclass(frozen=True)
class Quotas:
    """Per-tenant limits; ``0`` turns one off.

    Attributes
    ----------
    queued_jobs : int
        Queued (not yet running) jobs a tenant may have.
    running_jobs : int
        Jobs of one tenant running at once.
    stored_bytes : int
        Bytes a tenant may keep: its meshes' files and its jobs' results.
    """

    queued_jobs: int = 200
    running_jobs: int = 0
    stored_bytes: int = 10 * 1024**3

    @classmethod
    def from_settings(cls, settings) -> Quotas:
        return cls(settings.tenant_queued_jobs, settings.tenant_running_jobs,
                   settings.tenant_stored_bytes)


def quota_problem(quota: str, limit: int, usage: int, detail: str, retry_after_s: int):
    """The ``429`` for a used-up quota."""
    return ProblemError("quota-exceeded", detail, headers={"Retry-After": str(retry_after_s)},
                        quota=quota, limit=limit, usage=usage, retry_after_s=retry_after_s)


def stored_bytes(conn, owner: str) -> int:
    """Bytes held for ``owner``: each of its meshes' files, and its jobs' files.

    A job's files are everything its worker wrote (``artefact_bytes``); a job finished
    before workers wrote them holds its stored result (``result_bytes``). Sizes only: no
    result column is read.
    """
    meshes = conn.execute(
        "SELECT COALESCE(SUM(m.bytes), 0) FROM meshes m JOIN mesh_owners o ON o.mesh_id = m.id "
        "WHERE o.owner = ?", (owner,)).fetchone()[0]
    results = conn.execute(
        "SELECT COALESCE(SUM(COALESCE(artefact_bytes, result_bytes, 0)), 0) FROM jobs "
        "WHERE owner = ?", (owner,)).fetchone()[0]
    return int(meshes) + int(results)


def check_stored_bytes(conn, owner: str, adding: int, quotas: Quotas) -> None:
    """Refuse (429) when ``adding`` more bytes would take ``owner`` past its quota."""
    if not quotas.stored_bytes:
        return
    usage = stored_bytes(conn, owner)
    if usage + adding > quotas.stored_bytes:
        raise quota_problem(
            "stored_bytes", quotas.stored_bytes, usage,
            f"storing {adding} more bytes would exceed this key's storage quota: "
            f"{usage} of {quotas.stored_bytes} bytes are used; delete meshes or jobs "
            f"(DELETE /v1/meshes/{{id}}) to make room", retry_after_s=60)
