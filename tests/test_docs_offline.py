"""``/docs`` and ``/redoc`` render in chromium with the network cut off (issue 14).

Every request that does not go to the server's own origin is aborted (and recorded), as on a
factory network without internet access; the pages must still list the API's operations.
Chromium as in ``tests/test_web_browser.py``: Debian's, never a Playwright download.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import pytest

from tests.service_support.fixtures import service_fixture

pytestmark = pytest.mark.e2e

CHROMIUM = Path(os.environ.get("FIXTURE_TEST_CHROMIUM", "/usr/bin/chromium"))
BROWSER_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update",
                "--disable-sync"]
#: A bound on waits for the pages to render; it only stops a hung test.
RENDER_TIMEOUT_MS = 60_000

try:
    from playwright.sync_api import sync_playwright
except ImportError:  # pragma: no cover - the test extra installs it
    sync_playwright = None

if sync_playwright is None:
    pytest.skip("the playwright package is not installed (pip install -e '.[test]')",
                allow_module_level=True)
if not CHROMIUM.is_file():
    pytest.skip(f"no chromium at {CHROMIUM}: `make test` installs Debian's chromium when run "
                "as root with apt-get; otherwise `apt-get install chromium`",
                allow_module_level=True)

service = service_fixture(workers=1)


@pytest.fixture(scope="module")
def offline_page(service):
    """A chromium page that can reach the service's origin and nothing else."""
    profile = tempfile.mkdtemp(prefix="fixture-chromium-docs-")
    blocked: list[str] = []
    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            profile, executable_path=str(CHROMIUM), headless=True, args=BROWSER_ARGS,
            viewport={"width": 1280, "height": 900})
        origin = service.base_url

        def route(r):
            url = r.request.url
            if url == origin or url.startswith(origin + "/"):
                r.continue_()
            else:
                blocked.append(url)
                r.abort("internetdisconnected")

        context.route("**/*", route)
        page = context.new_page()
        try:
            yield page, blocked
        finally:
            context.close()


def test_swagger_ui_lists_the_operations_offline(offline_page, service):
    page, blocked = offline_page
    loaded: list[str] = []
    page.on("requestfinished", lambda req: loaded.append(req.url))
    response = page.goto(service.base_url + "/docs")
    assert response.status == 200
    # Swagger UI renders one block per operation, with its operationId in the DOM id.
    page.wait_for_selector("#operations-meshes-uploadMesh", timeout=RENDER_TIMEOUT_MS)
    for op in ("jobs-createJob", "jobs-getJob", "jobs-cancelJob", "solve-solve",
               "exports-downloadRegionsCsv"):
        assert page.locator(f"#operations-{op}").count() == 1, op
    text = page.inner_text("body")
    assert "/v1/jobs/{job_id}:cancel" in text
    assert "Queue a solver job on an uploaded mesh" in text  # a real summary
    assert blocked == [], f"the page tried to reach the network: {blocked}"
    assert any(u.endswith("/docs/assets/swagger-ui-bundle.js") for u in loaded)
    assert any(u.endswith("/openapi.json") for u in loaded)


def test_redoc_lists_the_operations_offline(offline_page, service):
    page, blocked = offline_page
    response = page.goto(service.base_url + "/redoc")
    assert response.status == 200
    # ReDoc lists each operation in its menu and as a section heading.
    page.locator("h2", has_text="Queue a solver job on an uploaded mesh").wait_for(
        timeout=RENDER_TIMEOUT_MS)
    for summary in ("Upload a part: STL, STEP, OBJ, PLY, 3MF or GLB (multipart field 'file' "
                    "or raw body)",
                    "Cancel a queued job, or stop a running one"):
        assert page.locator("h2", has_text=summary).count() == 1, summary
    assert blocked == [], f"the page tried to reach the network: {blocked}"


def test_assets_are_the_packaged_files(service):
    import httpx

    from service.api.routes.docs import ASSETS

    for name, path in ASSETS.items():
        response = httpx.get(f"{service.base_url}/docs/assets/{name}", timeout=30)
        assert response.status_code == 200, name
        assert hashlib.sha256(response.content).digest() == \
            hashlib.sha256(path.read_bytes()).digest()
    missing = httpx.get(f"{service.base_url}/docs/assets/..%2Fcore.py", timeout=30)
    assert missing.status_code == 404
    assert missing.headers["content-type"].startswith("application/problem+json")
