"""Jobs as the API shows them, their webhook deliveries, and health."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import (
    BaseModel,
    Field,
)

from ..job_types import JobStatus
from .requests import JobSettings
from .results import FixtureResult, Problem, Progress

__all__ = ["Health", "Job", "JobList", "JobSummary", "Readiness", "WebhookDelivery", "WebhookSecret"]

class WebhookDelivery(BaseModel):
    """The delivery of a job's end to its ``callback_url``."""

    url: str
    status: Literal["waiting", "pending", "delivered", "failed"] = Field(
        description="waiting: the job has not ended; pending: being sent or retried; "
                    "delivered: a 2xx answer came; failed: given up after "
                    "webhook_max_attempts sends")
    id: str | None = Field(description="The webhook-id header, the same on every retry "
                                       "(null while waiting)")
    event: Literal["job.succeeded", "job.failed", "job.cancelled"] | None = Field(
        description="The payload's type (null while waiting)")
    attempts: int = Field(description="Sends so far")
    last_status_code: int | None = Field(description="HTTP status of the last answer")
    last_error: str | None = Field(description="Why the last send failed (null after a 2xx)")
    next_attempt_at: datetime | None = Field(description="When it is sent next (pending)")
    delivered_at: datetime | None


class WebhookSecret(BaseModel):
    """The secret that signs the caller's webhooks."""

    secret: str = Field(description="whsec_<base64>: HMAC-SHA256 key, base64 after the prefix")
    signature: str = Field(description="How deliveries are signed")


class JobSummary(BaseModel):
    """A job without its result (list entries)."""

    id: str
    mesh_id: str
    params: JobSettings
    status: JobStatus
    progress: Progress | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    attempts: int
    error: Problem | None
    callback_url: str | None = Field(default=None,
                                     description="Where the job's end is posted (webhook)")


class Job(JobSummary):
    result_bytes: int | None = Field(
        description="Size of the result's JSON in bytes (succeeded jobs; else null)")
    result_url: str | None = Field(
        description="GET it for the result as a file, whatever its size (succeeded jobs; "
                    "else null)")
    view_url: str | None = Field(
        description="A link to this job's web view and its downloads that works without an "
                    "API key: a signed token (?token=) that opens this job only and expires "
                    "after the service's view_link_ttl_s (7 days by default). Each response "
                    "carries a fresh one; rotating the view secret revokes them all")
    result: FixtureResult | None = Field(
        description="The result, embedded when it is at most the service's "
                    "result_inline_max_bytes (1 MiB by default); null for a larger one: "
                    "fetch result_url")
    webhook: WebhookDelivery | None = Field(
        default=None, description="The delivery to callback_url (null without one)")


class JobList(BaseModel):
    items: list[JobSummary]
    next_cursor: str | None = Field(description="Pass as ?cursor= for the next page")


class Health(BaseModel):
    status: Literal["ok"]


class Readiness(BaseModel):
    status: Literal["ready", "not ready"]
    checks: dict[str, str]


