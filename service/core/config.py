"""Service settings: the one place where configuration is read.

Every value has an embedded default, so ``python -m service`` works with no set-up at all.
Each can be overridden by an environment variable named ``FIXTURE_<FIELD>`` (for example
``FIXTURE_DATA_DIR=/var/lib/fixture``) or by a ``.env`` file in the working directory. Tests
construct :class:`Settings` directly and pass it to :func:`service.main.create_app`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from fixture_core import params as fc_params

__all__ = ["INSPECT_BYTES_PER_TRIANGLE", "Settings", "WORKER_MEMORY_SHARE", "machine_memory_bytes"]


def _cpu_count() -> int:
    return os.cpu_count() or 1


#: Share of the machine's memory that the solver workers may use between them, by default.
WORKER_MEMORY_SHARE = 0.8
#: Bytes that ``load_part`` allocates per triangle at its peak (714-957 B measured on
#: 66k-1.3M triangles, ``bench/bench_job_size.py``): what an upload's inspection costs.
INSPECT_BYTES_PER_TRIANGLE = 1000


def machine_memory_bytes() -> int:
    """Memory this process may use: ``MemTotal``, or a smaller cgroup limit (containers)."""
    total = 0
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemTotal:"):
                    total = int(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    if not total:
        try:
            total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        except (ValueError, OSError, AttributeError):
            total = 0
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if text.isdigit() and 0 < int(text) < (total or 2**62):
            total = int(text)
    return total


class Settings(BaseSettings):
    """Configuration of one service instance.

    Attributes
    ----------
    data_dir : Path
        Holds the SQLite database (``fixture.sqlite3``, WAL mode), the content-addressed STL
        blobs (``blobs/``), per-job outputs (``jobs/``) and upload temporaries (``tmp/``).
    host, port : str, int
        Where ``python -m service`` listens.
    workers : int
        Solver processes running at once (one job each). Defaults to the number of cores.
    max_upload_bytes : int
        Largest accepted STL file; larger uploads get ``413`` while they are being read.
    max_triangles : int
        Largest accepted triangle count (checked before the triangles are allocated).
        Default: ``upload_memory_bytes`` divided by what inspecting a triangle costs
        (:data:`INSPECT_BYTES_PER_TRIANGLE`, 1000 bytes), so that an upload's inspection in
        the API process stays within its budget.
    upload_memory_bytes : int
        Memory the inspection of one upload may allocate in the API process (up to
        ``workers`` uploads are inspected at once); sets the default of ``max_triangles``.
    queue_limit : int
        Queued (not yet running) jobs beyond which submissions get ``503``.
    job_time_default_s, job_time_max_s : float
        Per-job wall-clock limit when the job does not set ``time_limit_s``, and the largest
        ``time_limit_s`` a job may ask for. The worker process is killed when it runs over.
    max_attempts : int
        How many times a job is started before it is given up. A job is restarted only when
        the service itself stopped while it ran; a crashed worker fails its job at once
        (with the Dask executor a lost Dask worker also costs an attempt).
    result_retention_s : float
        Finished jobs (with their results and contact meshes) older than this are deleted.
        ``0`` keeps them forever.
    cors_origins : list of str
        Origins allowed by CORS (``*`` for any). Comma-separated or a JSON list in the
        environment. Empty disables CORS.
    start_method : {"forkserver", "spawn"}
        How worker processes are started. Never ``fork``: the API process has threads.
    log_level : str
        uvicorn's log level.
    log_format : {"json", "text"}
        ``json``: one JSON object per line (time, level, logger, message, request id, ...).
    api_keys : list of str
        Accepted API keys (comma-separated or a JSON list in the environment). When any key
        is configured (here or in ``api_key_file``), every ``/v1`` route needs one, as
        ``Authorization: Bearer <key>`` or ``X-API-Key``. Only their SHA-256 is kept.
    api_key_file : Path or None
        A file of SHA-256 hex digests of accepted keys, one a line (``#`` comments allowed).
    metrics_require_key : bool
        ``/metrics`` needs a key too when keys are configured (the default: its counters
        describe every tenant's jobs). ``false`` opens it to an in-cluster scraper.
    allow_remote_without_keys : bool
        Needed to listen on a non-loopback address with no keys configured.
    rate_limit_per_s, rate_limit_burst : float, int
        Token bucket per key (or per anonymous client) on ``/v1``: refill rate and size.
        ``0`` disables rate limiting.
    max_json_bytes : int
        Largest JSON request body (``POST /v1/jobs``); enforced while reading (``413``).
    max_json_depth : int
        Deepest nesting of arrays and objects accepted in a JSON body.
    max_form_fields : int
        Most parts in a multipart upload.
    result_inline_max_bytes : int
        Largest result (bytes of JSON) that ``GET /v1/jobs/{id}`` embeds as ``result``, and
        that is kept in the job store. A larger one stays in the job's folder only: the job
        then carries ``result: null``, ``result_bytes`` and ``result_url``
        (``GET /v1/jobs/{id}/result``, which serves every result whatever its size). Applies
        to jobs finishing after it is set.
    worker_memory_bytes : int
        Address-space limit (``RLIMIT_AS``) of each worker process; a job that needs more
        fails as ``out-of-memory``. Default: :data:`WORKER_MEMORY_SHARE` (0.8) of the
        machine's memory (``MemTotal``, or the cgroup limit when lower) divided by
        ``workers``. ``0`` for none (not recommended: one job can take the machine).
    job_max_candidates : int
        Jobs whose predicted contact mesh has more triangles are refused (``422
        limit-exceeded``) before they are accepted (``fixture_core.params.check_job``).
    job_max_result_bytes : int
        Jobs whose predicted result (at worst: every region holds every candidate) is
        larger are refused before they are accepted.
    job_max_memory_bytes : int or None
        Jobs whose predicted worker memory is larger are refused before they are accepted.
        Default: ``worker_memory_bytes`` (so a job the worker could not hold is refused up
        front instead of failing as ``out-of-memory``); ``0`` for no check.
    job_min_max_edge_rel : float
        ``max_edge`` must be at least this times the part size (bounding-box diagonal).
    db_busy_timeout_s : float
        How long a database write waits for another writer before answering ``503``.
    housekeeping_s : float
        How often the retention purge and the temporary-file sweep run, and (PostgreSQL)
        how often a replica looks for attempts whose lease ran out.
    lease_s : float
        How long a claimed attempt stays its replica's without a renewal (renewed every
        third of it). When a replica dies without stopping, the others re-queue its running
        jobs once their leases run out, at their next housekeeping.
    database_url : str
        Empty (the default): SQLite in ``data_dir``. ``postgresql://user:pw@host:5432/db``:
        the job store in PostgreSQL, shared by every API replica that has the same URL (the
        data-directory lock is then not taken: replicas share ``data_dir`` on purpose).
    disk_reserve_bytes : int
        A file this large is kept in ``data_dir`` and given up when a delete meets a full
        disk, so that tenants can always free space; ``0`` for none.
    tenant_queued_jobs, tenant_running_jobs, tenant_stored_bytes : int
        Per-key quotas (one tenant for everyone when no keys are configured): queued jobs
        (``429 quota-exceeded`` past it), jobs running at once (the dispatcher then takes
        other tenants' jobs first; ``0``: as many as there are workers) and bytes stored
        (meshes and results; ``429`` for the upload that would exceed it). The dispatcher
        always takes the next job from the tenant with the fewest running jobs.
    connection_idle_s : float
        A connection that owes the server bytes (headers or a body) and sends none for this
        long is closed. Responses being streamed are never cut.
    header_timeout_s : float
        A request's headers must be complete this long after its first byte.
    max_connections : int
        Open connections at most (lowered to fit the descriptor limit, less a reserve);
        one more gets ``503`` and is closed, and the open ones keep being served.
    public_base_url : str
        The service's URL as clients reach it (``https://fixtures.example/api``), for
        ``Location`` headers. Empty (the default): ``Location`` is a relative URL. The
        ``Host`` header is never used for it.
    trusted_proxies : list of str
        Addresses of reverse proxies whose ``X-Forwarded-For`` / ``X-Forwarded-Proto`` are
        believed (comma-separated or a JSON list). Empty (the default): none, so a client
        cannot pick its own address (and rate-limit bucket) with a header.
    auth_failure_rate_per_s, auth_failure_burst : float, int
        Failed API-key checks allowed per client address: a token bucket, ``429`` with
        ``Retry-After`` past it, so keys cannot be guessed at line rate. Active only when
        keys are configured; ``0`` disables it.
    analysis_concurrency : int
        New-alpha region computations (``POST /v1/jobs/{id}/regions``) and evaluations
        (``POST /v1/evaluations``) that run at once in the API process's thread pool; more
        wait for a slot. Regions are tens of milliseconds of numpy on a job's stored arrays;
        an evaluation builds a contact set (and the upper limit), like a small solve.
    webhook_allow : list of str
        Where a job's ``callback_url`` may point (comma-separated or a JSON list): networks
        (``10.0.0.0/8``; any host whose addresses all lie in them), host names or
        ``*.domain`` patterns and URL prefixes (``https://plm.example/hooks/``; those hosts
        when they resolve to public addresses only). Default: this machine only
        (``127.0.0.0/8``, ``::1/128``, ``localhost``). Checked at job creation (``422``)
        and again at every send, against the resolved addresses.
    webhook_secret : str
        The server's webhook secret, ``whsec_<base64 of 24-64 bytes>``. Empty (the
        default): one is generated on first start and kept in ``<data_dir>/webhook-secret``.
        Without API keys it signs every delivery; with keys each tenant's secret is derived
        from it (``GET /v1/webhooks/secret``), so changing it rotates them all.
    webhook_max_attempts : int
        Sends of one delivery before it is given up (``failed``).
    webhook_backoff_s, webhook_backoff_max_s : float
        Wait after the first failed send, doubled after each further one up to the maximum,
        each scaled by a random factor in [0.5, 1] (jitter).
    webhook_timeout_s : float
        Deadline of one send: connecting, sending and reading the answer, all together.
    webhook_poll_s : float
        Longest sleep of the sender between looks at the outbox (a job's end wakes it at
        once in the same process; other replicas' ends are seen within this).
    webhook_concurrency : int
        Sends in flight at once.
    executor : str
        Where solves run: ``local`` (the default: ``workers`` processes of this machine) or
        a Dask scheduler address (``tcp://host:8786``). With Dask, ``data_dir`` must be one
        volume shared by every API replica and every Dask worker (blobs in, results out).
    view_secret : str
        Secret that signs the ``view_url`` links of jobs (HMAC-SHA256). Empty (the default):
        a random one is generated once and kept in ``data_dir/view-secret``. Changing it (or
        deleting that file and restarting) revokes every link handed out.
    view_secret_previous : str
        A former ``view_secret`` whose links are still accepted, for a rotation without
        breaking links at once; remove it to revoke them. Empty: none.
    view_link_ttl_s : float
        How long a ``view_url`` stays valid after it is handed out (default 7 days).
    """

    model_config = SettingsConfigDict(
        env_prefix="FIXTURE_", env_file=".env", extra="ignore", frozen=True
    )

    data_dir: Path = Path("./data")
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    workers: int = Field(default_factory=_cpu_count, ge=1, le=256)
    max_upload_bytes: int = Field(default=100 * 1024 * 1024, ge=84)
    max_triangles: int = Field(default=None, ge=1)
    upload_memory_bytes: int = Field(default=1024 * 1024 * 1024, ge=1024 * 1024)
    queue_limit: int = Field(default=1000, ge=1)
    job_time_default_s: float = Field(default=600.0, gt=0)
    job_time_max_s: float = Field(default=3600.0, gt=0)
    max_attempts: int = Field(default=3, ge=1)
    result_retention_s: float = Field(default=30 * 24 * 3600.0, ge=0)
    cors_origins: Annotated[list[str], NoDecode] = Field(default_factory=list)
    start_method: Literal["forkserver", "spawn"] = "forkserver"
    log_level: Literal["critical", "error", "warning", "info", "debug", "trace"] = "info"
    log_format: Literal["json", "text"] = "json"
    api_keys: Annotated[list[str], NoDecode] = Field(default_factory=list, repr=False)
    api_key_file: Path | None = None
    metrics_require_key: bool = True
    allow_remote_without_keys: bool = False
    rate_limit_per_s: float = Field(default=0.0, ge=0)
    rate_limit_burst: int = Field(default=100, ge=1)
    max_json_bytes: int = Field(default=1024 * 1024, ge=1024)
    max_json_depth: int = Field(default=32, ge=2, le=500)
    max_form_fields: int = Field(default=8, ge=1, le=1000)
    result_inline_max_bytes: int = Field(default=1024 * 1024, ge=0)
    worker_memory_bytes: int = Field(default=None, ge=0)
    job_max_candidates: int = Field(default=fc_params.DEFAULT_LIMITS.max_candidates, ge=7)
    job_max_result_bytes: int = Field(default=fc_params.DEFAULT_LIMITS.max_result_bytes,
                                      ge=64 * 1024)
    job_max_memory_bytes: int | None = Field(default=None, ge=0)
    job_min_max_edge_rel: float = Field(default=fc_params.DEFAULT_LIMITS.min_max_edge_rel,
                                        gt=0, lt=1)
    db_busy_timeout_s: float = Field(default=10.0, gt=0)
    housekeeping_s: float = Field(default=60.0, gt=0)
    lease_s: float = Field(default=30.0, ge=1.0)
    database_url: str = Field(default="", repr=False)
    executor: str = "local"
    disk_reserve_bytes: int = Field(default=16 * 1024 * 1024, ge=0)
    tenant_queued_jobs: int = Field(default=200, ge=0)
    tenant_running_jobs: int = Field(default=0, ge=0)
    tenant_stored_bytes: int = Field(default=10 * 1024**3, ge=0)
    connection_idle_s: float = Field(default=15.0, gt=0)
    header_timeout_s: float = Field(default=30.0, gt=0)
    max_connections: int = Field(default=2000, ge=1)
    public_base_url: str = ""
    trusted_proxies: Annotated[list[str], NoDecode] = Field(default_factory=list)
    auth_failure_rate_per_s: float = Field(default=1.0, ge=0)
    auth_failure_burst: int = Field(default=20, ge=1)
    view_secret: str = Field(default="", repr=False)
    view_secret_previous: str = Field(default="", repr=False)
    view_link_ttl_s: float = Field(default=7 * 24 * 3600.0, gt=0)
    analysis_concurrency: int = Field(default=2, ge=1, le=64)
    webhook_allow: Annotated[list[str], NoDecode] = Field(
        default_factory=lambda: ["127.0.0.0/8", "::1/128", "localhost"])
    webhook_secret: str = Field(default="", repr=False)
    webhook_max_attempts: int = Field(default=8, ge=1, le=100)
    webhook_backoff_s: float = Field(default=5.0, gt=0)
    webhook_backoff_max_s: float = Field(default=3600.0, gt=0)
    webhook_timeout_s: float = Field(default=10.0, gt=0, le=300)
    webhook_poll_s: float = Field(default=2.0, gt=0)
    webhook_concurrency: int = Field(default=4, ge=1, le=64)

    @field_validator("cors_origins", "api_keys", "trusted_proxies", "webhook_allow",
                     mode="before")
    @classmethod
    def _split_origins(cls, value):
        # Environment variables are strings: accept "a,b" as well as a JSON list.
        if isinstance(value, str):
            text = value.strip()
            if text.startswith("["):
                import json

                return json.loads(text)
            return [part.strip() for part in text.split(",") if part.strip()]
        return value

    @field_validator("public_base_url")
    @classmethod
    def _check_public_base_url(cls, value: str) -> str:
        if value and not value.startswith(("http://", "https://")):
            raise ValueError(f"public_base_url must be empty or an http(s) URL, not {value!r}")
        return value

    @field_validator("webhook_allow")
    @classmethod
    def _check_webhook_allow(cls, value: list[str]) -> list[str]:
        from ..webhooks.targets import AllowList

        AllowList.parse(value)  # a bad entry is a start-up error naming it
        return value

    @field_validator("webhook_secret")
    @classmethod
    def _check_webhook_secret(cls, value: str) -> str:
        if value:
            from ..webhooks.signing import decode_secret

            decode_secret(value)
        return value

    @field_validator("executor")
    @classmethod
    def _check_executor(cls, value: str) -> str:
        if value != "local" and "://" not in value:
            raise ValueError(f"executor must be 'local' or a Dask scheduler address "
                             f"(tcp://host:8786), not {value!r}")
        return value

    @field_validator("database_url")
    @classmethod
    def _check_database_url(cls, value: str) -> str:
        if value and not value.startswith(("postgresql://", "postgres://")):
            raise ValueError("database_url must be empty (SQLite in data_dir) or "
                             "postgresql://...")
        return value

    @property
    def uses_postgres(self) -> bool:
        return bool(self.database_url)

    @model_validator(mode="before")
    @classmethod
    def _derived_defaults(cls, data):
        # Defaults that depend on other settings (workers) and on the machine; an explicit
        # value, from the environment or the constructor, always wins.
        if not isinstance(data, dict):
            return data
        data = dict(data)
        if data.get("worker_memory_bytes") in (None, ""):
            workers = data.get("workers")
            try:
                workers = max(1, int(workers)) if workers not in (None, "") else _cpu_count()
            except (TypeError, ValueError):
                workers = _cpu_count()  # the field's own validation reports it
            data["worker_memory_bytes"] = int(WORKER_MEMORY_SHARE * machine_memory_bytes()
                                              / workers)
        if data.get("max_triangles") in (None, ""):
            budget = data.get("upload_memory_bytes")
            try:
                budget = int(budget) if budget not in (None, "") else 1024**3
            except (TypeError, ValueError):
                budget = 1024**3
            data["max_triangles"] = max(1, budget // INSPECT_BYTES_PER_TRIANGLE)
        return data

    def job_limits(self) -> fc_params.JobLimits:
        """The limits every job is checked against, in the API and again in the worker."""
        memory = (self.worker_memory_bytes if self.job_max_memory_bytes is None
                  else self.job_max_memory_bytes)
        return fc_params.JobLimits(
            max_candidates=self.job_max_candidates,
            max_result_bytes=self.job_max_result_bytes,
            max_memory_bytes=memory,
            min_max_edge_rel=self.job_min_max_edge_rel,
        )

    @model_validator(mode="after")
    def _check_times(self):
        if self.job_time_default_s > self.job_time_max_s:
            raise ValueError(
                f"job_time_default_s ({self.job_time_default_s}) exceeds "
                f"job_time_max_s ({self.job_time_max_s})"
            )
        return self

    def api_key_hashes(self) -> frozenset[str]:
        """SHA-256 hex digests of every accepted key (``api_keys`` and ``api_key_file``)."""
        import hashlib

        hashes = {hashlib.sha256(k.encode()).hexdigest() for k in self.api_keys if k}
        if self.api_key_file is not None:
            for line in Path(self.api_key_file).read_text().splitlines():
                line = line.split("#", 1)[0].strip().lower()
                if not line:
                    continue
                if len(line) != 64 or any(c not in "0123456789abcdef" for c in line):
                    raise ValueError(f"{self.api_key_file}: not a SHA-256 hex digest: "
                                     f"{line[:8]}...")
                hashes.add(line)
        return frozenset(hashes)

    # Derived paths: not settings of their own, so that one data_dir moves everything.
    @property
    def db_path(self) -> Path:
        return self.data_dir / "fixture.sqlite3"

    @property
    def blob_dir(self) -> Path:
        return self.data_dir / "blobs"

    @property
    def jobs_dir(self) -> Path:
        return self.data_dir / "jobs"

    @property
    def tmp_dir(self) -> Path:
        # Under data_dir, not /tmp, so that the final rename stays on one filesystem.
        return self.data_dir / "tmp"
