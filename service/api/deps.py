"""FastAPI dependencies: the application's services, opened once per process.

:class:`Services` is the composition root. :func:`service.main.create_app` opens it in the
lifespan (so merely building the app, as the OpenAPI export does, touches no files) and
routes receive it, or one of its parts, through the ``*Dep`` annotations below.
"""

from __future__ import annotations

import fcntl
import logging
import os
from dataclasses import dataclass
from typing import Annotated

import anyio
from fastapi import Depends, Request

from ..core.config import Settings
from ..core.db import Database, PostgresDatabase, open_database
from ..core.disk import DiskReserve, WriteProbe
from ..core.metrics import ServiceMetrics
from ..core.viewlinks import ViewSigner, load_secret
from ..executors import Executor, make_executor
from ..executors.inspect import Inspector
from ..jobs import JobQueue, JobStatus
from ..quotas import Quotas
from ..storage import MeshStore
from ..webhooks import AllowList, WebhookSender, load_server_secret

__all__ = [
    "DispatcherDep", "MeshStoreDep", "QueueDep", "Services", "ServicesDep", "SettingsDep",
    "owner_of",
]

log = logging.getLogger("service")


@dataclass
class Services:
    """Everything a request handler may need, for one data directory."""

    settings: Settings
    db: Database | PostgresDatabase
    store: MeshStore
    queue: JobQueue
    dispatcher: Executor  # the executor (the local pool or Dask): see service.executors
    metrics: ServiceMetrics
    parse_limiter: anyio.CapacityLimiter
    lock_fd: int | None
    inspector: Inspector | None = None
    #: Whether API keys are configured (read once: the key file is not read per request).
    keys_configured: bool = False
    probe: WriteProbe | None = None
    reserve: DiskReserve | None = None
    #: Signs and checks the jobs' ``view_url`` tokens (:mod:`service.core.viewlinks`).
    view_signer: ViewSigner | None = None
    #: Regions at a new alpha and evaluations running at once in this process (numpy in
    #: the thread pool: a slot each, so that a burst cannot take every thread).
    analysis_limiter: anyio.CapacityLimiter | None = None
    #: Posts the webhook outbox (see service.webhooks); its allow-list checks callback_url.
    webhooks: WebhookSender | None = None
    webhook_allow: AllowList | None = None

    @classmethod
    def open(cls, settings: Settings) -> Services:
        """Create the data directory layout, lock it, migrate the database, start workers.

        Raises
        ------
        RuntimeError
            When another service process already uses this SQLite data directory: two
            dispatchers on one SQLite queue would run jobs twice. With PostgreSQL the
            directory is not locked: replicas share it on purpose and claim jobs with row
            locks.
        """
        for path in (settings.data_dir, settings.blob_dir, settings.jobs_dir, settings.tmp_dir):
            path.mkdir(parents=True, exist_ok=True)
        lock_fd = None
        if not settings.uses_postgres:
            lock_fd = os.open(settings.data_dir / "service.lock", os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(lock_fd)
                raise RuntimeError(
                    f"another fixture service is running on data directory {settings.data_dir}"
                ) from None
        db = open_database(settings)
        db.migrate()
        metrics = ServiceMetrics()
        quotas = Quotas.from_settings(settings)
        store = MeshStore(db, settings.blob_dir, quotas)
        queue = JobQueue(db, settings.queue_limit, quotas,
                         inline_max=settings.result_inline_max_bytes,
                         public_base_url=settings.public_base_url)
        dispatcher = make_executor(settings, queue, store, metrics)
        services = cls(settings, db, store, queue, dispatcher, metrics,
                       anyio.CapacityLimiter(max(1, settings.workers)), lock_fd)
        services.inspector = Inspector(settings)
        services.analysis_limiter = anyio.CapacityLimiter(settings.analysis_concurrency)
        services.keys_configured = bool(settings.api_key_hashes())
        services.view_signer = ViewSigner(
            load_secret(settings.view_secret, settings.data_dir), settings.view_link_ttl_s,
            settings.view_secret_previous.encode() or None)
        services.probe = WriteProbe(settings.tmp_dir, db)
        services.reserve = DiskReserve(settings.data_dir / "disk-reserve",
                                       settings.disk_reserve_bytes)
        services.reserve.ensure()
        services._register_gauges()
        # Before the dispatcher: its recovery may end jobs, and their deliveries wake it.
        services.webhooks = WebhookSender(
            settings, db, load_server_secret(settings.webhook_secret, settings.data_dir),
            metrics)
        services.webhook_allow = services.webhooks.allow
        queue.on_webhook = services.webhooks.wake
        services.webhooks.start()
        dispatcher.start()
        log.info("data directory %s, %s store, executor %s, %d workers (%s)",
                 settings.data_dir.resolve(), db.dialect.name, settings.executor,
                 settings.workers, settings.start_method)
        return services

    def _register_gauges(self) -> None:
        def jobs_by_status():
            return {(("status", s.value),): n for s, n in self.queue.counts().items()}

        def queue_depth():
            return self.queue.counts()[JobStatus.queued]

        m = self.metrics
        m.add_gauge("fixture_jobs", "Jobs in the database by status", jobs_by_status)
        m.add_gauge("fixture_queue_depth", "Jobs waiting for a worker", queue_depth)
        m.add_gauge("fixture_queue_limit", "Queued jobs beyond which submissions get 503",
                    lambda: self.settings.queue_limit)
        m.add_gauge("fixture_workers", "Worker slots", lambda: self.settings.workers)
        m.add_gauge("fixture_workers_busy", "Worker slots running a job",
                    lambda: self.dispatcher.busy)

        def deliveries_by_status():
            rows = self.db.connect().execute(
                "SELECT status, COUNT(*) FROM webhook_deliveries GROUP BY status")
            counts = dict.fromkeys(("pending", "delivered", "failed"), 0)
            counts.update({status: n for status, n in rows})
            return {(("status", s),): n for s, n in counts.items()}

        m.add_gauge("fixture_webhook_deliveries", "Webhook deliveries by status",
                    deliveries_by_status)

    def unwritable(self, cached: bool = True, database: bool = True) -> str | None:
        """What keeps the data folder (and the database) from taking writes now, or ``None``.

        When they take writes and the delete reserve was given up, it is made again.
        """
        failure = self.probe.failure(cached, database)
        if failure is None and self.reserve.size and not self.reserve.held:
            self.reserve.ensure()
        return failure

    def close(self) -> None:
        if self.inspector is not None:
            self.inspector.close()
        self.dispatcher.stop()
        if self.webhooks is not None:
            self.webhooks.stop()
        self.db.close()
        if self.lock_fd is not None:
            os.close(self.lock_fd)  # releases the data-directory lock


# The getters are ``async`` on purpose: FastAPI runs a plain ``def`` dependency in its thread
# pool, so every request (the polling hot path included) paid a thread hop and a GIL
# hand-off for an attribute lookup.
def owner_of(request: Request) -> str:
    """The tenant of this request: the key's owner id, ``''`` when no keys are configured.

    Set by :class:`~service.api.middleware.RequestContextMiddleware`; every store call takes
    it explicitly (there is no ambient "everyone").
    """
    return request.scope["state"]["owner"]


async def get_services(request: Request) -> Services:
    return request.app.state.services


async def get_settings(request: Request) -> Settings:
    return request.app.state.services.settings


async def get_store(request: Request) -> MeshStore:
    return request.app.state.services.store


async def get_queue(request: Request) -> JobQueue:
    return request.app.state.services.queue


async def get_dispatcher(request: Request) -> Executor:
    return request.app.state.services.dispatcher


ServicesDep = Annotated[Services, Depends(get_services)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
MeshStoreDep = Annotated[MeshStore, Depends(get_store)]
QueueDep = Annotated[JobQueue, Depends(get_queue)]
DispatcherDep = Annotated[Executor, Depends(get_dispatcher)]
