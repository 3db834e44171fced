"""A job's downloads are files the worker wrote; large results stay out of polls and lists.

Issue 11, items 1 and 2, against a real server. The service runs with a small
``result_inline_max_bytes`` so that a quick job already counts as a large result; the full
size (a 25 MB result, five concurrent CSV downloads, eight pollers) is measured by
``bench/bench_exports.py``, not here.
"""

from __future__ import annotations

import ast
import csv
import io
import json
import re
import sqlite3
import threading
from pathlib import Path

import numpy as np
import pytest

import fixture_core as fc
from service.core.db import Database
from service.jobs import JobQueue, JobStatus
from service.store.artefacts import ARTEFACTS, BASIS_FILE
from tests.service_support.api import FAST, get_job, submit, upload_id, wait_job
from tests.service_support.checks import _inside
from tests.service_support.fixtures import (
    client_fixture,
    server_factory_fixture,
    service_fixture,
)
from tests.service_support.stl import binary_stl, box_triangles

REPO = Path(__file__).resolve().parents[1]
INLINE_MAX = 2048

service = service_fixture(result_inline_max_bytes=INLINE_MAX)
client = client_fixture()
server = server_factory_fixture()


def url_of(job_id: str, name: str) -> str:
    return f"/v1/jobs/{job_id}/result" if name == "result.json" else f"/v1/jobs/{job_id}/{name}"


@pytest.fixture(scope="module")
def solved(service):
    """A finished job whose result is larger than the service's inline limit."""
    data = binary_stl(box_triangles((3.0, 2.0, 1.0), 1))
    with service.client() as c:
        mesh_id = upload_id(c, data)
        job = wait_job(c, submit(c, mesh_id, **FAST, alpha=0.5)["id"])
        assert job["status"] == "succeeded", job["error"]
    return job, data


@pytest.mark.e2e
def test_a_large_result_is_not_embedded_and_is_served_by_url(service, client, solved):
    job, _ = solved
    assert job["result_bytes"] > INLINE_MAX  # the premise: a "large" result here
    assert job["result"] is None
    assert job["result_url"] == f"/v1/jobs/{job['id']}/result"  # relative, like Location
    response = client.get(job["result_url"])
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "application/json"
    assert int(response.headers["content-length"]) == job["result_bytes"] == len(response.content)
    result = response.json()
    assert len(result["fixture"]["contacts"]) == 7 and result["fixture"]["form_closure"]
    # A conditional re-fetch and a byte range, as a resuming client does.
    etag = response.headers["etag"]
    assert client.get(job["result_url"], headers={"If-None-Match": etag}).status_code == 304
    part = client.get(job["result_url"], headers={"Range": "bytes=10-109"})
    assert part.status_code == 206 and part.content == response.content[10:110]
    assert part.headers["content-range"] == f"bytes 10-109/{job['result_bytes']}"
    # Lists never carry results, whatever their size.
    listed = client.get("/v1/jobs").json()["items"]
    assert [j for j in listed if j["id"] == job["id"]] and all("result" not in j for j in listed)


@pytest.mark.e2e
@pytest.mark.parametrize("name", sorted(ARTEFACTS))
def test_every_download_is_a_file_with_etag_range_and_length(client, solved, name):
    job, _ = solved
    url = url_of(job["id"], name)
    full = client.get(url)
    assert full.status_code == 200, full.text
    assert full.headers["content-type"] == ARTEFACTS[name].media_type
    assert int(full.headers["content-length"]) == len(full.content) > 0
    assert full.headers["accept-ranges"] == "bytes" and full.headers["etag"]
    tail = client.get(url, headers={"Range": "bytes=-10"})
    assert tail.status_code == 206 and tail.content == full.content[-10:]


@pytest.mark.e2e
def test_the_store_keeps_sizes_not_the_large_result(service, client, solved):
    """The job's row: no result text (it is past the limit), its size, its files' size."""
    job, _ = solved
    on_disk = sum(len(client.get(url_of(job["id"], n)).content) for n in ARTEFACTS)
    # The regions basis (for a new alpha) is not a download, but it is the tenant's storage.
    on_disk += (service.data_dir / "jobs" / job["id"] / BASIS_FILE).stat().st_size
    conn = sqlite3.connect(f"file:{service.data_dir / 'fixture.sqlite3'}?mode=ro", uri=True)
    try:
        row = conn.execute("SELECT result, result_bytes, artefact_bytes FROM jobs WHERE id = ?",
                           (job["id"],)).fetchone()
    finally:
        conn.close()
    assert row == (None, job["result_bytes"], on_disk)


@pytest.mark.e2e
def test_source_faces_are_the_file_triangles_holding_each_candidate(client, solved):
    job, data = solved
    file_tris = fc.parse_stl(data)
    contact_tris = fc.parse_stl(client.get(url_of(job["id"], "contact-mesh.stl")).content)
    rows = list(csv.DictReader(io.StringIO(client.get(
        url_of(job["id"], "source-faces.csv")).text)))
    assert [int(r["candidate"]) for r in rows] == list(range(len(contact_tris)))
    face = np.array([int(r["face"]) for r in rows])
    # Independent geometry: every candidate's centroid lies in the file triangle named.
    assert _inside(contact_tris.mean(1), file_tris[face], 1e-6).all()
    # regions.csv names the same faces, for exactly the regions' candidates.
    result = client.get(job["result_url"]).json()
    regions = list(csv.DictReader(io.StringIO(client.get(
        url_of(job["id"], "regions.csv")).text)))
    assert [(int(r["contact"]), int(r["candidate"])) for r in regions] == [
        (g["contact"], c) for g in result["icr"]["regions"] for c in g["candidates"]]
    assert all(int(r["face"]) == face[int(r["candidate"])] for r in regions)


@pytest.mark.e2e
def test_downloads_outlive_the_mesh(client):
    mesh_id = upload_id(client, binary_stl(box_triangles((4.0, 2.0, 1.0), 1)))
    job = wait_job(client, submit(client, mesh_id, **FAST)["id"])
    assert job["status"] == "succeeded", job["error"]
    before = {n: client.get(url_of(job["id"], n)).content for n in ARTEFACTS}
    assert client.delete(f"/v1/meshes/{mesh_id}").status_code == 204
    assert client.get(f"/v1/meshes/{mesh_id}").status_code == 404
    for name, content in before.items():
        response = client.get(url_of(job["id"], name))
        assert response.status_code == 200, (name, response.text)
        assert response.content == content, name
    assert get_job(client, job["id"])["status"] == "succeeded"


@pytest.mark.e2e
def test_healthz_answers_while_pollers_fetch_a_large_job(service, solved):
    """Eight pollers, a bounded number of polls each; correctness only (latency: bench)."""
    job, _ = solved
    errors: list = []
    expected = None

    def poll() -> None:
        try:
            with service.client() as c:
                for _ in range(15):
                    body = c.get(f"/v1/jobs/{job['id']}").json()
                    assert body["result"] is None and body["result_url"], body
                content = c.get(job["result_url"]).content
                assert content == expected
        except Exception as exc:  # reported below, with the others
            errors.append(exc)

    with service.client() as c:
        expected = c.get(job["result_url"]).content
        threads = [threading.Thread(target=poll) for _ in range(8)]
        for t in threads:
            t.start()
        health = [c.get("/healthz", timeout=30) for _ in range(20)]
        for t in threads:
            t.join(120)
    assert not errors, errors[:3]
    assert all(r.status_code == 200 and r.json() == {"status": "ok"} for r in health)


@pytest.mark.e2e
def test_a_job_from_before_artefacts(server, tmp_path):
    """A job finished before workers wrote every download: result from the store, 404 else."""
    data_dir = tmp_path / "data"
    first = server(data_dir)
    with first.client() as c:
        mesh_id = upload_id(c, binary_stl(box_triangles((3.0, 2.0, 1.0), 1)))
        job = wait_job(c, submit(c, mesh_id, **FAST)["id"])
        assert job["status"] == "succeeded", job["error"]
        text = c.get(job["result_url"]).text
    first.stop()
    # Turn it into what the previous release left: schema 3, the result in the store, only
    # the contact meshes in the job's folder.
    folder = data_dir / "jobs" / job["id"]
    for name in ARTEFACTS:
        if not name.startswith("contact-mesh."):
            (folder / name).unlink()
    conn = sqlite3.connect(data_dir / "fixture.sqlite3")
    with conn:
        conn.execute("UPDATE jobs SET result = ? WHERE id = ?", (text, job["id"]))
        conn.execute("ALTER TABLE jobs DROP COLUMN result_bytes")
        conn.execute("ALTER TABLE jobs DROP COLUMN artefact_bytes")
        # ... and nothing of the later steps (5: webhooks).
        conn.execute("DROP TABLE webhook_deliveries")
        conn.execute("ALTER TABLE jobs DROP COLUMN callback_url")
        conn.execute("UPDATE meta SET value = '3' WHERE key = 'schema_version'")
    conn.close()
    second = server(data_dir)
    with second.client() as c:
        body = get_job(c, job["id"])
        assert body["result_bytes"] == len(text.encode())
        assert body["result"] == json.loads(text)  # small: embedded, as before
        served = c.get(body["result_url"])
        assert served.status_code == 200 and served.text == text
        assert c.get(url_of(job["id"], "contact-mesh.stl")).status_code == 200
        for name in ("result.glb", "result.ply", "regions.csv", "source-faces.csv"):
            response = c.get(url_of(job["id"], name))
            assert response.status_code == 404, (name, response.text)
            problem = response.json()
            assert problem["type"] == "/problems/artefact-missing"
            assert problem["artefact"] == name and problem["job_id"] == job["id"]


def test_lists_and_polls_never_read_a_large_result(tmp_path):
    db = Database(tmp_path / "t.sqlite3")
    db.migrate()
    try:
        db.connect().execute("INSERT INTO meshes (id, bytes, triangles, format, summary, "
                             "created_at) VALUES ('m', 1, 12, 'binary', '{}', 0)")
        db.connect().execute(
            "INSERT INTO mesh_owners (mesh_id, owner, created_at) VALUES ('m', '', 0)")
        queue = JobQueue(db, queue_limit=10, inline_max=100)
        small, big, stored_big = (queue.submit("m", {}, 10.0, owner="")[0] for _ in range(3))
        for job, text, size in ((small, '{"a":1}', None), (big, None, 5000),
                                (stored_big, '{"b":"' + "x" * 500 + '"}', None)):
            claimed = queue.claim_next()
            assert claimed.id == job.id
            assert queue.finish(job.id, 1, JobStatus.succeeded, result_json=text,
                                result_bytes=size)
        statements: list[str] = []
        db.connect().set_trace_callback(statements.append)
        listed = queue.list_jobs(owner="")
        assert [j.id for j in listed] == [stored_big.id, big.id, small.id]
        assert all(j.result_json is None for j in listed)
        assert [j.result_bytes for j in listed] == [508, 5000, 7]
        selects = [s.split(" FROM ")[0] for s in statements if s.startswith("SELECT")]
        assert selects and not any(re.search(r"\bresult\b|\*", s) for s in selects), selects
        assert queue.get(small.id, owner="").result_json == '{"a":1}'
        assert queue.get(big.id, owner="").result_json is None
        # A large result kept in the store (a job from before the size column) is not read
        # by a poll, only by the explicit /result fallback.
        assert queue.get(stored_big.id, owner="").result_json is None
        assert queue.stored_result(stored_big.id, owner="").startswith('{"b":')
    finally:
        db.close()


FORBIDDEN_IMPORTS = ("trimesh", "numpy", "fixture_core", "service.worker", "service.executors")


def test_request_handlers_build_nothing():
    """No request handler parses a mesh, builds an export or parses a result.

    The route modules and the body builders they use are read: none imports trimesh, numpy,
    fixture_core (the solver, the STL parser, the exporters), the worker or an executor, and
    none calls a ``loads``. (Uploads are validated, and fixtures evaluated, in a one-shot
    process of ``service.executors.inspect``, not in the API process. The one computation
    the API process does is a job's regions at a new alpha, :mod:`service.analysis`: tens
    of milliseconds of numpy on arrays the worker stored, see its docstring.)
    """
    found = []
    api = REPO / "service" / "api"
    for path in [*sorted((api / "routes").glob("*.py")), api / "views.py"]:
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: resolve against the module's package
                    package = path.relative_to(REPO).with_suffix("").parts[:-node.level]
                    base = ".".join((*package, base) if base else package)
                names = [base]
            for name in names:
                if name.startswith(FORBIDDEN_IMPORTS):
                    found.append(f"{path.relative_to(REPO)}: import {name}")
            if isinstance(node, ast.Attribute) and node.attr == "loads":
                found.append(f"{path.relative_to(REPO)}:{node.lineno}: .loads")
    assert not found, found
