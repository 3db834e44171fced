"""The web page in a real browser: Debian's chromium driven by Playwright, on a live service.

``make test`` installs chromium when it may (root with apt-get); elsewhere these tests skip
and say why. Playwright's own browser download (``playwright install``) is never used.
WebGL runs on SwiftShader (no GPU). Screenshots go to ``tests/artifacts/``: look at them.
"""

from __future__ import annotations

import base64
import hashlib
import io
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from tests.service_support.server import REPO
from tests.service_support.stl import SHARED_MESHES, binary_stl
from tests.service_support.timing import scaled

pytestmark = [pytest.mark.server, pytest.mark.browser]

CHROMIUM = Path(os.environ.get("FIXTURE_TEST_CHROMIUM", "/usr/bin/chromium"))
ARTIFACTS = REPO / "tests" / "artifacts"
BROWSER_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
]
#: Standard deviation of the canvas' grey levels above which it is not blank (a blank
#: canvas is one flat colour: 0).
BLANK_STD = 8.0
#: The part used: a real machined block when the shared meshes are present.
SHARED_PART = SHARED_MESHES / "featuretype.stl"

try:
    from playwright.sync_api import sync_playwright
except ImportError:  # pragma: no cover - the test extra installs it
    sync_playwright = None

if sync_playwright is None:
    pytest.skip("the playwright package is not installed (pip install -e '.[test]')",
                allow_module_level=True)
# A skip per test, not of the module: under CI=true each one then fails and says why.
pytestmark.append(pytest.mark.skipif(
    not CHROMIUM.is_file(),
    reason=f"no chromium at {CHROMIUM}: `make test` installs Debian's chromium when run "
           "as root with apt-get; otherwise `apt-get install chromium`"))

from PIL import Image  # noqa: E402  (after the skips: pillow comes with the test extra too)

from tests.service_support.api import wait_job  # noqa: E402
from tests.service_support.fixtures import client_fixture, service_fixture  # noqa: E402

service = service_fixture()
client = client_fixture()


@pytest.fixture(scope="module")
def part_file(tmp_path_factory, request) -> Path:
    if SHARED_PART.is_file():
        return SHARED_PART
    mesh = request.getfixturevalue("bracket_mesh")  # generated (tests/conftest.py)
    path = tmp_path_factory.mktemp("part") / "bracket.stl"
    path.write_bytes(binary_stl(np.asarray(mesh.triangles)))
    return path


@pytest.fixture(scope="module")
def browser_context():
    profile = tempfile.mkdtemp(prefix="fixture-chromium-")
    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            profile, executable_path=str(CHROMIUM), headless=True, args=BROWSER_ARGS,
            viewport={"width": 1280, "height": 800}, accept_downloads=False,
        )
        try:
            yield context
        finally:
            context.close()


class Page:
    """A browser tab with its console errors collected and small helpers."""

    def __init__(self, context, base_url: str):
        self.page = context.new_page()
        self.base_url = base_url
        self.errors: list[str] = []
        self.page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        self.page.on("pageerror", lambda e: self.errors.append(f"page error: {e}"))
        self.page.on("requestfailed", lambda r: self.errors.append(f"request failed: {r.url}"))
        self.requests: list[str] = []
        self.page.on("request", lambda r: self.requests.append(r.url))

    def goto(self, path: str):
        self.page.goto(self.base_url + path)
        self.wait("window.fixtureState && window.fixtureState.ready", 30)

    def state(self) -> dict:
        return self.page.evaluate("JSON.parse(JSON.stringify(window.fixtureState))")

    def wait(self, expression: str, timeout_s: float = 120.0):
        """Poll a JS expression (page.evaluate is not subject to the page's CSP, unlike
        wait_for_function, which would need 'unsafe-eval')."""
        deadline = time.monotonic() + scaled(timeout_s)
        while True:
            crashed = [e for e in self.errors if e.startswith("page error")]
            assert not crashed, f"the page's script failed: {crashed}"
            value = self.page.evaluate(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                raise AssertionError(f"not true within {timeout_s} s: {expression}; state "
                                     f"{self.state()}; console errors {self.errors}")
            time.sleep(0.1)

    def wait_rendered(self):
        """Until two animation frames have passed since the last state change."""
        self.page.evaluate("new Promise(r => requestAnimationFrame(() => "
                           "requestAnimationFrame(r)))")

    def solve_settings(self, target_candidates=2000, restarts=1):
        self.page.click("#params-section details summary")
        self.page.fill("#target_candidates", str(target_candidates))
        self.page.fill("#restarts", str(restarts))

    def canvas_pixels(self, name: str) -> np.ndarray:
        """Screenshot of the page to tests/artifacts/<name>.png; the canvas' pixels."""
        self.wait_rendered()
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        self.page.screenshot(path=str(ARTIFACTS / f"{name}.png"))
        png = self.page.locator("#canvas").screenshot()
        (ARTIFACTS / f"{name}-canvas.png").write_bytes(png)
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float64)

    def close(self):
        self.page.close()


@pytest.fixture
def page(browser_context, service):
    tab = Page(browser_context, service.base_url)
    yield tab
    tab.close()


def assert_drawn(pixels: np.ndarray, min_coloured: int = 40) -> None:
    """Not blank, and showing saturated (region or marker) colours besides the grey part."""
    grey = pixels.mean(axis=2)
    assert grey.std() > BLANK_STD, f"the canvas looks blank (std {grey.std():.2f})"
    saturation = pixels.max(axis=2) - pixels.min(axis=2)
    coloured = int((saturation > 60).sum())
    assert coloured >= min_coloured, f"only {coloured} coloured pixels: no markers or regions?"
    part = int((grey < 200).sum())
    assert part > 0.02 * grey.size, "the part covers almost nothing of the canvas"


def assert_result_shown(state: dict, job: dict) -> None:
    result = job["result"]
    contacts = len(result["fixture"]["contacts"])
    regions = [r for r in result["icr"]["regions"] if r["size"] > 0]
    assert state["jobStatus"] == "succeeded"
    assert state["markers"] == contacts and state["arrows"] == contacts
    assert state["regions"] == len(result["icr"]["regions"])
    assert state["coloredRegions"] == len(regions) > 0
    covered = set()
    for r in regions:
        covered.update(r["candidates"])
    assert state["coloredTriangles"] == len(covered)
    assert state["quality"] == pytest.approx(result["fixture"]["quality"])
    assert state["alpha"] == result["icr"]["alpha"]


def test_page_loads_offline_without_console_errors(page):
    page.goto("/")
    state = page.state()
    assert state["mode"] == "upload" and state["jobId"] is None
    assert not page.errors, page.errors
    # Everything the page loads comes from the service itself: no network.
    assert page.requests and all(u.startswith(page.base_url) or u.startswith("data:")
                                 for u in page.requests), page.requests
    assert page.page.title() == "fixture-service"


def test_upload_solve_and_see_the_fixture(page, client, part_file):
    page.goto("/")
    page.page.set_input_files("#file", str(part_file))
    page.wait("window.fixtureState.meshId && !document.getElementById('submit').disabled", 60)
    mesh = client.get(f"/v1/meshes/{page.state()['meshId']}").json()
    assert page.state()["faceCount"] == mesh["triangles"]
    page.solve_settings()
    page.page.click("#submit")
    page.wait("window.fixtureState.jobStatus === 'succeeded' && window.fixtureState.markers > 0")
    state = page.state()
    job = wait_job(client, state["jobId"])
    assert_result_shown(state, job)
    # Progress came as server-sent events, ending with the end event.
    assert state["events"][0] == "status" and state["events"][-1] == "end"
    assert "progress" in state["events"]
    assert page.page.locator("#summary-quality-q").inner_text() == (
        f"{job['result']['fixture']['quality']:.4f}")
    rows = page.page.locator("#regions tbody tr")
    assert rows.count() == len(job["result"]["fixture"]["contacts"])
    assert_drawn(page.canvas_pixels("web-result"))
    assert not page.errors, page.errors


def test_drop_a_file_pick_faces_and_solve_with_them(page, client, part_file):
    page.goto("/")
    data = base64.b64encode(part_file.read_bytes()).decode()
    page.page.evaluate(
        """([b64, name]) => {
            const bytes = Uint8Array.from(atob(b64), c => c.charCodeAt(0));
            const dt = new DataTransfer();
            dt.items.add(new File([bytes], name, {type: "model/stl"}));
            const drop = document.getElementById("drop");
            drop.dispatchEvent(new DragEvent("dragover", {dataTransfer: dt, bubbles: true, cancelable: true}));
            drop.dispatchEvent(new DragEvent("drop", {dataTransfer: dt, bubbles: true, cancelable: true}));
        }""", [data, part_file.name])
    page.wait("window.fixtureState.meshId && !document.getElementById('submit').disabled", 60)
    assert page.page.locator("#drop-text").inner_text() == part_file.name
    page.wait_rendered()
    faces = page.page.evaluate("window.fixtureState.visibleFaces(2, 13)")
    assert len(faces) == 2, faces
    forbid, fix = faces
    page.page.check("input[name=pick][value=forbidden]")
    page.page.mouse.click(forbid["x"], forbid["y"])
    page.page.check("input[name=pick][value=fixed]")
    page.page.mouse.click(fix["x"], fix["y"])
    state = page.state()
    assert state["forbidden"] == [forbid["face"]] and state["fixed"] == [fix["face"]]
    assert page.page.locator("#fixed-list").inner_text() == str(fix["face"])
    page.canvas_pixels("web-picks")
    page.page.check("input[name=pick][value=orbit]")
    page.solve_settings()
    page.page.click("#submit")
    page.wait("window.fixtureState.jobStatus === 'succeeded' && window.fixtureState.markers > 0")
    job = wait_job(client, page.state()["jobId"])
    assert job["params"]["fixed"] == [fix["face"]]
    assert job["params"]["forbidden"]["faces"] == [forbid["face"]]
    fixed = [c for c in job["result"]["fixture"]["contacts"] if c["fixed"]]
    assert [c["face"] for c in fixed] == [fix["face"]]
    assert forbid["face"] not in {c["face"] for c in job["result"]["fixture"]["contacts"]}
    assert_result_shown(page.state(), job)
    assert not page.errors, page.errors


@pytest.fixture(scope="module")
def finished_job(service, part_file):
    from tests.service_support.api import submit, upload_id

    with service.client() as c:
        mesh_id = upload_id(c, part_file.read_bytes())
        job = wait_job(c, submit(c, mesh_id, target_candidates=2000, restarts=1,
                                 alpha=0.75)["id"])
    assert job["status"] == "succeeded", job["error"]
    return job


def test_job_view_page_shows_one_job(page, client, finished_job):
    page.goto(f"/v1/jobs/{finished_job['id']}/view")
    page.wait("window.fixtureState.jobStatus === 'succeeded' && window.fixtureState.markers > 0")
    state = page.state()
    assert state["mode"] == "view" and state["jobId"] == finished_job["id"]
    assert_result_shown(state, finished_job)
    assert page.page.locator("#upload-section").is_hidden()
    links = page.page.locator("#downloads a")
    hrefs = [links.nth(i).get_attribute("href") for i in range(links.count())]
    for name in ("result.glb", "result.ply", "regions.csv", "view"):
        href = f"/v1/jobs/{finished_job['id']}/{name}"
        assert href in hrefs
        assert client.get(href).status_code == 200
    assert_drawn(page.canvas_pixels("web-view"))
    assert not page.errors, page.errors


def test_alpha_slider_recomputes_the_regions_for_the_same_fixture(page, client, finished_job):
    """The slider asks for the regions at the new alpha (Algorithm 3 only): no new job."""
    jobs_before = len(client.get("/v1/jobs", params={"limit": 200}).json()["items"])
    page.goto(f"/v1/jobs/{finished_job['id']}/view")
    page.wait("window.fixtureState.jobStatus === 'succeeded' && window.fixtureState.markers > 0")
    page.page.evaluate("""() => {
        const s = document.getElementById("alpha-slider");
        s.value = "0.4";
        s.dispatchEvent(new Event("input"));
        s.dispatchEvent(new Event("change"));
    }""")
    page.wait("window.fixtureState.alpha === 0.4")
    state = page.state()
    assert state["jobId"] == finished_job["id"]
    assert len(client.get("/v1/jobs", params={"limit": 200}).json()["items"]) == jobs_before
    stored = client.get(f"/v1/jobs/{finished_job['id']}/regions/0.4")
    assert stored.status_code == 200
    assert state["regionsUrl"].endswith(f"/v1/jobs/{finished_job['id']}/regions/0.4")
    before, after = finished_job["result"], {**finished_job["result"], "icr": stored.json()["icr"]}
    # Lower alpha, larger regions, on the job's own contact mesh.
    import fixture_core as fc

    tris = fc.parse_stl(client.get(f"/v1/jobs/{finished_job['id']}/contact-mesh.stl").content)
    areas = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]),
                                 axis=1)

    def region_area(result):
        return sum(areas[r["candidates"]].sum() for r in result["icr"]["regions"])

    assert region_area(after) > region_area(before)
    assert state["coloredTriangles"] == len({c for r in after["icr"]["regions"]
                                             for c in r["candidates"]})
    assert page.page.locator("#alpha-out").inner_text() == "0.4"
    assert_drawn(page.canvas_pixels("web-alpha"))
    assert not page.errors, page.errors


def test_the_page_works_with_api_keys(browser_context, tmp_path, part_file):
    """With keys configured, the key typed in the page goes with every call (also the
    event stream, which is why the page reads it with fetch rather than EventSource)."""
    from tests.service_support.server import ServiceProcess

    keyed = ServiceProcess(tmp_path / "data", workers=1, api_keys="k-web-test").start()
    tab = Page(browser_context, keyed.base_url)
    try:
        tab.goto("/")
        tab.page.click("#params-section details summary")
        tab.page.fill("#api_key", "k-web-test")
        tab.page.dispatch_event("#api_key", "change")
        tab.page.set_input_files("#file", str(part_file))
        tab.wait("window.fixtureState.meshId && !document.getElementById('submit').disabled", 60)
        tab.page.fill("#target_candidates", "2000")
        tab.page.fill("#restarts", "1")
        tab.page.click("#submit")
        tab.wait("window.fixtureState.jobStatus === 'succeeded' && "
                 "window.fixtureState.markers > 0")
        state = tab.state()
        assert "progress" in state["events"] or "end" in state["events"]
        assert state["coloredRegions"] > 0 and not state["errors"]
        assert not tab.errors, tab.errors
        with keyed.client() as c:
            assert c.get(f"/v1/jobs/{state['jobId']}").status_code == 401
            ok = c.get(f"/v1/jobs/{state['jobId']}", headers={"X-API-Key": "k-web-test"})
            assert ok.status_code == 200 and ok.json()["status"] == "succeeded"
    finally:
        tab.close()
        keyed.stop()


def test_view_of_a_running_job_follows_it_live(page, client, part_file):
    from tests.service_support.api import submit, upload_id

    mesh_id = upload_id(client, part_file.read_bytes())
    job = submit(client, mesh_id, target_candidates=20_000, restarts=3, upper_bound=False)
    page.goto(f"/v1/jobs/{job['id']}/view")
    page.wait("window.fixtureState.jobStatus === 'succeeded' && window.fixtureState.markers > 0")
    state = page.state()
    assert state["events"][0] == "status" and state["events"][-1] == "end"
    assert_result_shown(state, wait_job(client, job["id"]))
    assert page.page.locator("#status-line").inner_text() == "succeeded"
    assert not page.errors, page.errors


def test_a_failed_job_shows_its_problem(page, tmp_path):
    import trimesh

    box = tmp_path / "box.stl"
    box.write_bytes(trimesh.creation.box((3.0, 2.0, 1.0)).export(file_type="stl"))
    page.goto("/")
    page.page.set_input_files("#file", str(box))
    sha = hashlib.sha256(box.read_bytes()).hexdigest()
    page.wait(f"window.fixtureState.meshId === '{sha}' && window.fixtureState.faceCount === 12"
              " && !document.getElementById('submit').disabled", 60)
    # Only two triangles of one side left: no fixture can hold the part.
    page.page.evaluate("window.fixtureState.forbidden.push(2, 3, 4, 5, 6, 7, 8, 9, 10, 11)")
    page.solve_settings()
    page.page.click("#submit")
    page.wait("window.fixtureState.jobStatus === 'failed'")
    message = page.page.locator("#error")
    assert message.is_visible()
    assert "form closure" in message.inner_text().lower()
    assert page.state()["markers"] == 0
    assert not page.errors, page.errors


def test_a_result_too_large_to_embed_is_fetched_by_its_url(browser_context, tmp_path,
                                                          part_file):
    """Past result_inline_max_bytes the job says result: null; the page reads result_url."""
    from tests.service_support.api import submit, upload_id
    from tests.service_support.server import ServiceProcess

    small = ServiceProcess(tmp_path / "data", workers=1, result_inline_max_bytes=1024).start()
    tab = Page(browser_context, small.base_url)
    try:
        with small.client() as c:
            mesh_id = upload_id(c, part_file.read_bytes())
            job = wait_job(c, submit(c, mesh_id, target_candidates=2000, restarts=1,
                                     upper_bound=False)["id"])
            assert job["status"] == "succeeded" and job["result"] is None
            job["result"] = c.get(job["result_url"]).json()
        tab.goto(f"/v1/jobs/{job['id']}/view")
        tab.wait("window.fixtureState.jobStatus === 'succeeded' && "
                 "window.fixtureState.markers > 0")
        assert_result_shown(tab.state(), job)
        assert any(u.endswith(f"/v1/jobs/{job['id']}/result") for u in tab.requests)
        assert not tab.errors, tab.errors
    finally:
        tab.close()
        small.stop()


@pytest.fixture(scope="module")
def fixed_job(service, part_file):
    """A finished job with two fixed contacts (faces picked from the middle of the file)."""
    from tests.service_support.api import submit, upload_id

    with service.client() as c:
        mesh_id = upload_id(c, part_file.read_bytes())
        n = c.get(f"/v1/meshes/{mesh_id}").json()["triangles"]
        fixed = [n // 3, (2 * n) // 3]
        job = wait_job(c, submit(c, mesh_id, target_candidates=2000, restarts=1,
                                 fixed=fixed)["id"])
    assert job["status"] == "succeeded", job["error"]
    assert [c["face"] for c in job["result"]["fixture"]["contacts"] if c["fixed"]] == fixed
    return job


def test_view_page_shows_the_fixed_contacts_and_the_region_list(page, fixed_job):
    page.goto(f"/v1/jobs/{fixed_job['id']}/view")
    page.wait("window.fixtureState.jobStatus === 'succeeded' && window.fixtureState.markers > 0")
    fixed = [c["face"] for c in fixed_job["result"]["fixture"]["contacts"] if c["fixed"]]
    assert page.page.locator("#fixed-list").inner_text() == ", ".join(map(str, fixed))
    assert page.page.locator("#fixed-contacts").inner_text() == (
        f"Fixed contacts: 2 (faces {fixed[0]}, {fixed[1]})")
    contacts = fixed_job["result"]["fixture"]["contacts"]
    rows = page.page.locator("#regions tbody tr")
    assert rows.count() == len(contacts)
    regions = {r["contact"]: r for r in fixed_job["result"]["icr"]["regions"]}
    for i, c in enumerate(contacts):
        row = rows.nth(i)
        assert row.locator(".region-face").inner_text() == str(c["face"])
        if c["fixed"]:
            assert row.locator(".region-contact").inner_text() == f"{i} (fixed)"
            assert row.locator(".region-region").inner_text() == "fixed"
        else:
            assert row.locator(".region-region").inner_text().startswith(
                f"{regions[i]['size']} candidate")
        # The service's area and max_move when the result has them, else a dash.
        r = regions.get(i, {})
        if c["fixed"] or r.get("area") is None:
            assert row.locator(".region-area").inner_text() == "—"
        else:
            assert row.locator(".region-area").inner_text() != "—"
    state = page.state()
    assert state["outlinedRegions"] == len([r for r in regions.values() if r["size"] > 0]) > 0
    assert_drawn(page.canvas_pixels("web-view-fixed"))
    # A row click turns the camera onto that contact's region.
    movable = next(i for i, c in enumerate(contacts) if not c["fixed"] and regions[i]["size"])
    rows.nth(movable).click()
    page.wait(f"window.fixtureState.focused === {movable}", 10)
    assert_drawn(page.canvas_pixels("web-view-focus"), min_coloured=400)
    assert not page.errors, page.errors


def test_region_list_shows_area_and_max_move_in_the_result_units(page, fixed_job):
    """A result with region areas, max moves and frame units (constructed here from the real
    one, as the service may add them) is shown as given: the page computes nothing."""
    import json as _json

    job = _json.loads(_json.dumps(fixed_job))
    movable = job["result"]["icr"]["regions"]
    for k, r in enumerate(movable):
        r["area"] = 123.0 * (k + 1)  # integers of at most 4 digits: shown exactly
        r["max_move"] = 0.25 + k
    job["result"]["frame"]["units"] = "mm"
    body = _json.dumps(job)

    def fulfil(route):
        route.fulfill(status=200, body=body, content_type="application/json")

    page.page.route(f"**/v1/jobs/{job['id']}", fulfil)
    page.goto(f"/v1/jobs/{job['id']}/view")
    page.wait("window.fixtureState.jobStatus === 'succeeded' && window.fixtureState.markers > 0")
    assert page.page.locator("#regions-area-head").inner_text() == "area (mm²)"
    assert page.page.locator("#regions-move-head").inner_text() == "may move (mm)"
    shown = {row["contact"]: row for row in page.state()["regionRows"]}
    for k, r in enumerate(movable):
        row = shown[r["contact"]]
        assert row["area"] == f"{123 * (k + 1):,}"
        assert float(row["maxMove"]) == pytest.approx(0.25 + k)
    for row in shown.values():
        if row["fixed"]:
            assert row["area"] == "—" and row["maxMove"] == "—"
    assert not page.errors, page.errors


def test_a_view_url_opens_in_the_browser_without_a_key(browser_context, tmp_path, part_file):
    """With keys configured, a job's view_url shows the job and its downloads, no key typed."""
    from tests.service_support.api import upload_id
    from tests.service_support.server import ServiceProcess

    keyed = ServiceProcess(tmp_path / "data", workers=1, api_keys="k-share-test").start()
    tab = Page(browser_context, keyed.base_url)
    key = {"X-API-Key": "k-share-test"}
    try:
        with keyed.client(headers=key) as c:
            mesh_id = upload_id(c, part_file.read_bytes())
            r = c.post("/v1/jobs", json={"mesh_id": mesh_id, "target_candidates": 2000,
                                         "restarts": 1})
            job = wait_job(c, r.json()["id"])
        assert job["status"] == "succeeded"
        tab.goto(job["view_url"])
        tab.wait("window.fixtureState.jobStatus === 'succeeded' && "
                 "window.fixtureState.markers > 0")
        assert_result_shown(tab.state(), job)
        links = tab.page.locator("#downloads a")
        hrefs = [links.nth(i).get_attribute("href") for i in range(links.count())]
        with keyed.client() as anonymous:
            for href in hrefs:
                assert "token=" in href, href
                assert anonymous.get(href).status_code == 200, href
            assert anonymous.get(f"/v1/jobs/{job['id']}/result.glb").status_code == 401
        assert not tab.errors, tab.errors
    finally:
        tab.close()
        keyed.stop()


def test_a_step_part_is_drawn_from_its_tessellation_and_solved(page, client, tmp_path):
    """A STEP file dropped on the page: drawn from triangles.stl (facet k is face k)."""
    from tests.step_files import lblock_step

    part = tmp_path / "lblock.step"
    part.write_bytes(lblock_step("mm"))
    page.goto("/")
    page.page.set_input_files("#file", str(part))
    page.wait("window.fixtureState.meshId && !document.getElementById('submit').disabled", 60)
    mesh = client.get(f"/v1/meshes/{page.state()['meshId']}").json()
    assert mesh["format"] == "step"
    assert page.state()["faceCount"] == mesh["triangles"]
    assert "8 B-rep faces" in page.page.locator("#mesh-info").inner_text()
    page.solve_settings()
    page.page.click("#submit")
    page.wait("window.fixtureState.jobStatus === 'succeeded' && window.fixtureState.markers > 0")
    job = wait_job(client, page.state()["jobId"])
    assert all(isinstance(c["brep_face"], int) for c in job["result"]["fixture"]["contacts"])
    assert not page.errors, page.errors
