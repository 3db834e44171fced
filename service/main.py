"""The application factory: :func:`create_app` builds the FastAPI app for given settings.

Nothing touches the data directory until the app starts (the lifespan opens
:class:`service.api.deps.Services`), so building an app is free: the OpenAPI export and the
drift test do exactly that.
"""

from __future__ import annotations

import gc
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware

from . import __version__
from .api.deps import Services
from .api.errors import install_problem_handler, problem_openapi
from .api.middleware import RequestContextMiddleware
from .api.routes import (
    docs,
    evaluations,
    events,
    exports,
    health,
    jobs,
    meshes,
    regions,
    solve,
    view,
    webhooks,
)
from .core.config import Settings

__all__ = ["create_app"]

DESCRIPTION = """\
Form-closure fixtures and independent contact regions (Roa & Suarez 2007) for parts given as
STL, STEP (with B-rep faces), OBJ, PLY, 3MF or GLB.

Upload a part (`POST /v1/meshes`), submit a job (`POST /v1/jobs`, optionally with a
`callback_url` for a signed webhook at its end), poll it (`GET /v1/jobs/{id}`) and read
`result.fixture` and `result.icr`; ask for the regions at another alpha
(`POST /v1/jobs/{id}/regions`) or evaluate a fixture you have (`POST /v1/evaluations`).
Errors are RFC 9457
`application/problem+json`; each `type` is documented at `GET /problems/{code}`.
"""

#: Headers a browser client must be able to read from cross-origin responses.
EXPOSED_HEADERS = ["Location", "Retry-After", "Link", "Idempotent-Replayed", "X-Request-ID"]


def summaries_from_descriptions(spec: dict) -> dict:
    """Give every operation FastAPI titled from its name the first paragraph of its docstring.

    FastAPI would title-case the route name ("Createjob"), which is what generated clients
    and the docs page show.
    """
    for path_item in spec.get("paths", {}).values():
        for operation in path_item.values():
            name = operation.get("operationId", "")
            generated = name.replace("_", " ").title()
            text = operation.get("description", "").strip()
            if operation.get("summary") == generated and text:
                first = text.split("\n\n")[0]
                operation["summary"] = " ".join(first.split()).rstrip(".").replace("``", "`")
    return spec


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the app; ``settings`` defaults to :class:`Settings` read from the environment."""
    settings = settings if settings is not None else Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        services = Services.open(settings)
        # Everything loaded at start-up (numpy, trimesh, the app) is long-lived: moving it
        # out of the collector's generations keeps full collections short, so they do not
        # show up as latency spikes on polls.
        gc.collect()
        gc.freeze()
        app.state.services = services
        try:
            yield
        finally:
            services.close()

    app = FastAPI(
        title="fixture-service",
        version=__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        # /docs and /redoc come from service.api.routes.docs: local assets, no CDN.
        docs_url=None,
        redoc_url=None,
        # FastAPI's native OpenTelemetry hooks look up the global providers on every request;
        # the service exports its own Prometheus /metrics and logs, so they stay off.
        telemetry={"tracing": False, "metrics": False, "logs": False},
    )
    app.state.public_base_url = settings.public_base_url.rstrip("/")
    install_problem_handler(app)
    # Added before CORS, so that CORS is the outer layer: preflights need no key, and 401 and
    # 429 answers carry the CORS headers a browser needs to read them.
    app.add_middleware(RequestContextMiddleware, settings=settings)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["*"],
            allow_headers=["*"],
            expose_headers=EXPOSED_HEADERS,
        )
    for module in (meshes, jobs, regions, evaluations, solve, health, events, exports, view,
                   docs, webhooks):
        app.include_router(module.router)

    def openapi() -> dict:
        if app.openapi_schema is None:
            app.openapi_schema = view.document_token(
                problem_openapi(summaries_from_descriptions(FastAPI.openapi(app))))
        return app.openapi_schema

    app.openapi = openapi
    return app
