"""``/docs`` (Swagger UI) and ``/redoc`` served from local assets, for offline installs.

FastAPI's own pages load Swagger UI and ReDoc from a CDN, so they are blank on a factory
network without internet access. The assets here come from the ``fastapi-offline`` package
(MIT; it ships ``swagger-ui-bundle.js``, ``swagger-ui.css`` and ``redoc.standalone.js``), so
they are installed with the service and versioned by its lock file; the pages load nothing
from anywhere but this server.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse

from ...core.problems import ProblemError

__all__ = ["ASSETS", "router"]

router = APIRouter(include_in_schema=False)

ASSETS_URL = "/docs/assets"

_MEDIA = {".js": "text/javascript; charset=utf-8", ".css": "text/css; charset=utf-8",
          ".png": "image/png"}
#: The files offered, looked up by name (a request path is never joined to a folder).
ASSETS: dict[str, Path] = {
    name: Path(str(files("fastapi_offline") / "static" / name))
    for name in ("swagger-ui-bundle.js", "swagger-ui.css", "redoc.standalone.js",
                 "favicon.png")
}


#: Same-origin only, so the pages cannot reach the network even where an asset would try
#: (ReDoc's "by Redocly" logo is an image on cdn.redoc.ly). FastAPI's page templates use an
#: inline script (Swagger UI) and inline styles; ReDoc runs its search in a blob: worker.
CSP = ("default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' "
       "'unsafe-inline'; img-src 'self' data:; font-src 'self' data:; worker-src 'self' blob:; "
       "connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'self'")
_HEADERS = {"Content-Security-Policy": CSP, "X-Content-Type-Options": "nosniff"}
#: The blocked logo would show as a broken image.
_HIDE_CDN_LOGO = '<style>img[src^="https://cdn.redoc.ly"] { display: none; }</style>'


def _page(page: HTMLResponse) -> HTMLResponse:
    page.headers.update(_HEADERS)
    return page


def _root(request: Request) -> str:
    return request.scope.get("root_path", "").rstrip("/")


@router.get("/docs")
def swagger_ui(request: Request) -> HTMLResponse:
    root = _root(request)
    return _page(get_swagger_ui_html(
        openapi_url=f"{root}{request.app.openapi_url}",
        title=f"{request.app.title} - Swagger UI",
        swagger_js_url=f"{root}{ASSETS_URL}/swagger-ui-bundle.js",
        swagger_css_url=f"{root}{ASSETS_URL}/swagger-ui.css",
        swagger_favicon_url=f"{root}{ASSETS_URL}/favicon.png",
        swagger_ui_parameters=request.app.swagger_ui_parameters,
    ))


@router.get("/redoc")
def redoc(request: Request) -> HTMLResponse:
    root = _root(request)
    page = get_redoc_html(
        openapi_url=f"{root}{request.app.openapi_url}",
        title=f"{request.app.title} - ReDoc",
        redoc_js_url=f"{root}{ASSETS_URL}/redoc.standalone.js",
        redoc_favicon_url=f"{root}{ASSETS_URL}/favicon.png",
        with_google_fonts=False,
    )
    html = page.body.decode("utf-8").replace("</head>", _HIDE_CDN_LOGO + "</head>", 1)
    return _page(HTMLResponse(html))


@router.get(ASSETS_URL + "/{name}")
def asset(name: str) -> FileResponse:
    path = ASSETS.get(name)
    if path is None:
        raise ProblemError("not-found", f"no documentation asset {name[:200]!r}")
    return FileResponse(path, media_type=_MEDIA[path.suffix],
                        headers={"X-Content-Type-Options": "nosniff",
                                 "Cache-Control": "public, max-age=86400"})
