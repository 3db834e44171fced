"""The web page: ``GET /`` (upload, solve, look) and ``GET /v1/jobs/{id}/view`` (one job).

Both answer the same single HTML page from ``service/static``; the page reads the job id
from its own URL. ``/static/...`` serves the page's script, style and the vendored three.js
(see ``service/static/vendor/README.md``). Nothing is built at run time and the page loads
nothing from the network.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, HTMLResponse

from ...core.problems import ProblemError
from ...core.viewlinks import VIEW_PATH, VIEW_POST
from ..deps import QueueDep, owner_of
from ..errors import _PROBLEM_REF, PROBLEM_JSON, problem_responses

router = APIRouter(tags=["web"])

STATIC_DIR = (Path(__file__).resolve().parents[2] / "static").resolve()

_TYPES = {".js": "text/javascript; charset=utf-8", ".css": "text/css; charset=utf-8",
          ".html": "text/html; charset=utf-8", ".md": "text/markdown; charset=utf-8",
          ".txt": "text/plain; charset=utf-8", "": "text/plain; charset=utf-8"}

#: Same-origin only: no inline script, no remote anything. three.js compiles shaders, which
#: needs no 'unsafe-eval'; blob: is for the screenshots the page may offer.
CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; "
       "connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'self'")

#: A view link carries its token in the URL: no Referer takes it to another site.
_PAGE_HEADERS = {"Content-Security-Policy": CSP, "X-Content-Type-Options": "nosniff",
                 "Cache-Control": "no-cache", "Referrer-Policy": "same-origin"}

_HTML = {200: {"content": {"text/html": {"schema": {"type": "string"}}},
               "description": "The single-page viewer"}}


def _page() -> HTMLResponse:
    html = (STATIC_DIR / "index.html").read_text(encoding="utf-8")
    return HTMLResponse(html, headers=_PAGE_HEADERS)


@router.get("/", operation_id="webPage", name="webPage", response_class=HTMLResponse,
            responses=_HTML)
def web_page() -> HTMLResponse:
    """The web front-end: upload an STL, set the job, watch it solve, see the fixture in 3-D."""
    return _page()


@router.get(
    "/v1/jobs/{job_id}/view",
    operation_id="viewJob",
    name="viewJob",
    response_class=HTMLResponse,
    responses={**_HTML, **problem_responses("job-not-found")},
)
def view_job(job_id: str, request: Request, queue: QueueDep) -> HTMLResponse:
    """The web viewer opened on one job (a link for a PLM record); follows it live if unfinished."""
    queue.require(job_id, owner=owner_of(request))
    return _page()


def _static_files() -> dict[str, Path]:
    # The page's files are fixed at install time: looking a request path up in this table
    # (never joining it to a folder) leaves nothing for a NUL byte, an overlong name or
    # ".." to reach the filesystem with.
    return {p.relative_to(STATIC_DIR).as_posix(): p
            for p in STATIC_DIR.rglob("*") if p.is_file()}


STATIC_FILES = _static_files()


@router.get("/static/{path:path}", include_in_schema=False)
def static_file(path: str) -> FileResponse:
    target = STATIC_FILES.get(path)
    if target is None:
        shown = path if len(path) <= 200 else path[:200] + "..."
        raise ProblemError("not-found", f"no static file {shown!r}")
    media_type = _TYPES.get(target.suffix, "application/octet-stream")
    return FileResponse(target, media_type=media_type,
                        headers={"X-Content-Type-Options": "nosniff",
                                 "Cache-Control": "public, max-age=300"})


TOKEN_PARAMETER = {
    "name": "token", "in": "query", "required": False,
    "schema": {"type": "string"},
    "description": "The token of the job's view_url: opens this job's view, JSON, events and "
                   "downloads without an API key (only this job's; until it expires)",
}


def document_token(spec: dict) -> dict:
    """Declare the ``token`` query parameter, and what it may answer, on the operations a
    view token opens (:data:`service.core.viewlinks.VIEW_PATH` for GET,
    :data:`~service.core.viewlinks.VIEW_POST` for the alpha slider's POST)."""
    problem = {PROBLEM_JSON: {"schema": {"$ref": _PROBLEM_REF}}}
    for path, item in spec.get("paths", {}).items():
        if "{job_id}" not in path:
            continue
        for method, pattern in (("get", VIEW_PATH), ("post", VIEW_POST)):
            operation = item.get(method)
            if operation is not None and pattern.match(path.replace("{job_id}", "x")):
                _declare_token(operation, problem)
    return spec


def _declare_token(operation: dict, problem: dict) -> None:
    params = operation.setdefault("parameters", [])
    if not any(p.get("name") == "token" for p in params):
        params.append(dict(TOKEN_PARAMETER))
    responses = operation.setdefault("responses", {})
    responses["401"] = {"description": "Unauthorized: keys are configured and no valid key "
                                       "was sent, or the view token is altered, expired "
                                       "or revoked", "content": problem}
    responses["403"] = {"description": "The view token is another job's", "content": problem}
