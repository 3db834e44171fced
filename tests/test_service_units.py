"""In-process checks of the service's building blocks (settings, queue, problems, views).

These run against a real SQLite file and the real core exceptions; the HTTP behaviour is
covered end to end by the other test_service_* modules.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

import fixture_core as fc
from service.api.views import decode_cursor, encode_cursor, iso
from service.core.config import Settings
from service.core.db import Database
from service.core.metrics import ServiceMetrics
from service.core.problems import ProblemError, problem_from_fixture_error
from service.jobs import JobQueue, JobStatus
from service.models import JobSettings, error_location
from service.storage import MeshRecord, MeshStore
from service.validation import request_hash, resolve_job


@pytest.fixture
def db(tmp_path):
    database = Database(tmp_path / "t.sqlite3")
    database.migrate()
    yield database
    database.close()


@pytest.fixture
def queue(db):
    db.connect().execute(
        "INSERT INTO meshes (id, bytes, triangles, format, summary, created_at) "
        "VALUES ('m', 1, 12, 'binary', '{}', 0)")
    db.connect().execute(
        "INSERT INTO mesh_owners (mesh_id, owner, created_at) VALUES ('m', '', 0)")
    return JobQueue(db, queue_limit=3)


def mesh_record(triangles=12) -> MeshRecord:
    return MeshRecord("m" * 64, 684, triangles, "binary", {"triangles": triangles}, None, None,
                      0.0)


def test_settings_defaults_are_embedded():
    s = Settings(_env_file=None)
    assert s.data_dir == Path("data") and s.db_path == Path("data/fixture.sqlite3")
    assert s.workers == (os.cpu_count() or 1)
    assert (s.host, s.port) == ("127.0.0.1", 8000)


def test_settings_read_the_environment(monkeypatch):
    monkeypatch.setenv("FIXTURE_WORKERS", "3")
    monkeypatch.setenv("FIXTURE_CORS_ORIGINS", "http://a.example, http://b.example")
    s = Settings(_env_file=None)
    assert s.workers == 3 and s.cors_origins == ["http://a.example", "http://b.example"]


def test_settings_refuse_a_default_time_above_the_maximum():
    with pytest.raises(ValueError, match="job_time_default_s"):
        Settings(_env_file=None, job_time_default_s=10, job_time_max_s=5)


def test_database_is_in_wal_mode(db):
    assert db.connect().execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    db.check_writable()


def test_queue_lifecycle_and_stale_results(queue):
    job, created = queue.submit("m", {"a": 1}, 10.0, owner="")
    assert created and job.status is JobStatus.queued and job.attempts == 0
    claimed = queue.claim_next()
    assert claimed.id == job.id and claimed.attempt == 1 and queue.claim_next() is None
    cancelled, was_running = queue.cancel(job.id, owner="")
    assert was_running and cancelled.status is JobStatus.cancelled
    # The worker's late result must not overwrite the cancellation.
    assert not queue.finish(job.id, 1, JobStatus.succeeded, result_json="{}")
    assert queue.get(job.id, owner="").status is JobStatus.cancelled


def test_queue_recovery_requeues_running_jobs_and_counts_attempts(queue):
    job, _ = queue.submit("m", {}, 10.0, owner="")
    queue.claim_next()
    assert queue.recover(max_attempts=2, error={"type": "x"}) == (1, 0)
    assert queue.get(job.id, owner="").status is JobStatus.queued
    queue.claim_next()
    assert queue.recover(max_attempts=2, error={"type": "x"}) == (0, 1)
    failed = queue.get(job.id, owner="")
    assert failed.status is JobStatus.failed and failed.attempts == 2


def test_queue_limit_and_idempotency(queue):
    first, _ = queue.submit("m", {}, 1.0, "key", "h1", owner="")
    again, created = queue.submit("m", {}, 1.0, "key", "h1", owner="")
    assert again.id == first.id and not created
    with pytest.raises(ProblemError) as err:
        queue.submit("m", {}, 1.0, "key", "h2", owner="")
    assert err.value.code == "idempotency-key-reused"
    queue.submit("m", {}, 1.0, owner="")
    queue.submit("m", {}, 1.0, owner="")
    with pytest.raises(ProblemError) as err:
        queue.submit("m", {}, 1.0, owner="")
    assert err.value.code == "queue-full" and err.value.headers["Retry-After"]


def test_listing_is_newest_first_with_keyset_pages(queue):
    ids = [queue.submit("m", {}, 1.0, owner="")[0].id for _ in range(3)]
    page = queue.list_jobs(limit=2, owner="")
    assert [j.id for j in page] == ids[::-1][:2]
    rest = queue.list_jobs(limit=2, before_seq=page[-1].seq, owner="")
    assert [j.id for j in rest] == [ids[0]]


@pytest.mark.parametrize(
    "exc, code, member",
    [
        (fc.InvalidMeshError("bad", reason="truncated"), "invalid-mesh", ("reason", "truncated")),
        (fc.InvalidParameterError("bad", parameter="alpha"), "invalid-parameter",
         ("parameter", "alpha")),
        (fc.SnapError("far", parameter="fixed"), "snap-too-far", ("parameter", "fixed")),
        (fc.NoFormClosureError("none", certificate=[1, 0, 0, 0, 0, 0], kind="free_twist"),
         "no-form-closure", ("kind", "free_twist")),
        (fc.SolveCancelled("stop"), "solver-error", None),
    ],
)
def test_core_errors_map_to_problem_types(exc, code, member):
    body = problem_from_fixture_error(exc)
    assert body["type"] == f"/problems/{code}" and body["detail"] == exc.message
    if member is not None:
        assert body[member[0]] == member[1] and body["status"] == 422


def test_cursor_round_trip_and_garbage():
    assert decode_cursor(encode_cursor(12345)) == 12345
    with pytest.raises(ProblemError) as err:
        decode_cursor("not-a-cursor")
    assert err.value.extensions["errors"][0]["field"] == "cursor"


def test_timestamps_are_utc_rfc3339():
    assert iso(0.0) == "1970-01-01T00:00:00.000Z" and iso(None) is None
    assert iso(time.time()).endswith("Z")


def test_union_tags_are_not_reported_as_fields():
    assert error_location(("body", "fixed", 1, "face", "face")) == ["body", "fixed", 1, "face"]
    assert error_location(("fixed", 0, "index")) == ["fixed", 0]
    assert error_location(("forbidden", "faces", 0)) == ["forbidden", "faces", 0]


def test_resolve_job_names_each_offending_field():
    settings = Settings(_env_file=None, job_time_max_s=100, job_time_default_s=50)
    params = JobSettings(fixed=[3, {"face": 3}, {"face": 20}], forbidden={"faces": [3, 12]},
                         time_limit_s=101)
    with pytest.raises(ProblemError) as err:
        resolve_job(params, mesh_record(12), settings)
    fields = [e["field"] for e in err.value.extensions["errors"]]
    assert fields == ["fixed.1.face", "fixed.2.face", "forbidden.faces.1", "fixed.0",
                      "time_limit_s"]


def test_resolve_job_fills_the_time_limit_and_hash_ignores_spelled_defaults():
    settings = Settings(_env_file=None, job_time_default_s=50)
    a = resolve_job(JobSettings(), mesh_record(), settings)
    b = resolve_job(JobSettings(alpha=0.75, contacts=7), mesh_record(), settings)
    assert a["time_limit_s"] == 50 and a == b
    assert request_hash("m", a) == request_hash("m", b) != request_hash("n", a)


def test_every_face_forbidden_is_refused():
    with pytest.raises(ProblemError) as err:
        resolve_job(JobSettings(forbidden={"faces": list(range(12))}), mesh_record(12),
                    Settings(_env_file=None))
    assert [e["field"] for e in err.value.extensions["errors"]] == ["forbidden.faces"]


def test_metrics_render_prometheus_text():
    from prometheus_client.parser import text_string_to_metric_families

    m = ServiceMetrics()
    m.add_gauge("fixture_queue_depth", "depth", lambda: 4)
    # Label values and HELP text with the characters the text format must escape.
    odd = 'a "quoted"\\ value\nwith a newline'
    m.add_gauge("fixture_jobs", "Jobs by status\n(two lines) \\ here",
                lambda: {(("status", odd),): 2, (("status", "queued"),): 1})
    m.solve_seconds.observe(0.3, outcome="succeeded")
    m.upload_bytes.inc(100)
    text = m.render()
    assert "# TYPE fixture_solve_seconds histogram" in text
    assert "Jobs by status\n(two lines)" not in text  # escaped, not a raw line break
    samples = {(s.name, tuple(sorted(s.labels.items()))): s.value
               for family in text_string_to_metric_families(text) for s in family.samples}
    assert samples[("fixture_solve_seconds_bucket",
                    (("le", "0.5"), ("outcome", "succeeded")))] == 1
    assert samples[("fixture_solve_seconds_bucket",
                    (("le", "0.25"), ("outcome", "succeeded")))] == 0
    assert samples[("fixture_upload_bytes_total", ())] == 100
    assert samples[("fixture_queue_depth", ())] == 4
    assert samples[("fixture_jobs", (("status", odd),))] == 2
    assert samples[("fixture_jobs", (("status", "queued"),))] == 1
    families = {f.name: f for f in text_string_to_metric_families(text)}
    assert families["fixture_jobs"].documentation == "Jobs by status\n(two lines) \\ here"
    # The process collector: the service's own memory and CPU.
    assert samples[("process_resident_memory_bytes", ())] > 0
    assert ("process_cpu_seconds_total", ()) in samples


def test_unexpected_errors_are_500_problems_without_traceback():
    import anyio
    import httpx

    from service.main import create_app

    app = create_app(Settings(_env_file=None))

    @app.get("/boom")
    def boom():
        raise RuntimeError("secret internals")

    async def call():
        # The ASGI transport does not run the lifespan: this route needs no data directory.
        transport = httpx.ASGITransport(app=app, raise_app_exceptions=False)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
            return await c.get("/boom")

    response = anyio.run(call)
    assert response.status_code == 500
    assert response.headers["content-type"] == "application/problem+json"
    body = response.json()
    assert body["type"] == "/problems/internal-error" and body["instance"] == "/boom"
    assert "secret" not in response.text and "Traceback" not in response.text


def test_retention_purges_only_old_finished_jobs(queue):
    old, _ = queue.submit("m", {}, 1.0, owner="")
    queue.claim_next()
    assert queue.finish(old.id, 1, JobStatus.succeeded, result_json="{}")
    waiting, _ = queue.submit("m", {}, 1.0, owner="")
    assert queue.purge_finished(time.time() - 3600) == []
    assert queue.purge_finished(time.time() + 1) == [old.id]
    assert queue.get(old.id, owner="") is None and queue.get(waiting.id, owner="") is not None


@pytest.mark.parametrize("root_path", ["", "/fixtures"])
@pytest.mark.parametrize("host", ["127.0.0.1:8000", "plm.example"])
@pytest.mark.parametrize("public", ["", "https://fixtures.example/api"])
def test_job_url_is_getjobs_path_never_the_host_header(root_path, host, public):
    # views.job_url spells out getJob's URL for speed; it must stay the framework's path,
    # under the configured public base URL or relative, and never from the Host header.
    from starlette.requests import Request

    from service.api.views import job_url
    from service.main import create_app

    app = create_app(Settings(_env_file=None, public_base_url=public))
    scope = {"type": "http", "method": "GET", "scheme": "http", "path": "/v1/jobs/x",
             "root_path": root_path, "query_string": b"", "headers": [(b"host", host.encode())],
             "server": ("127.0.0.1", 8000), "app": app, "router": app.router}
    request = Request(scope)
    job_id = "0b6f3c1e-4d7a-4f0e-9a51-2b8c9d7e6f10"
    framework = request.url_for("getJob", job_id=job_id)
    expected = f"{public}/v1/jobs/{job_id}" if public else framework.path
    assert job_url(request, job_id) == expected
    assert host not in job_url(request, job_id)


def test_tenant_store_calls_need_an_owner(queue, tmp_path, db):
    # There is no ambient "everyone": a tenant-facing call without owner= is a bug, loudly.
    with pytest.raises(TypeError, match="owner"):
        queue.get("x", owner=None)
    with pytest.raises(TypeError):
        queue.list_jobs()  # the missing owner= is the point
    with pytest.raises(TypeError, match="owner"):
        MeshStore(db, tmp_path / "blobs").get("m", owner=None)
    assert queue.get("x", owner="") is None
