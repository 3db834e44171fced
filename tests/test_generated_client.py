"""A Python client generated from openapi/openapi.json runs the README's walk-through.

openapi-python-client (the ``test`` extra) generates the client into a temporary folder once
per session; the tests import it as it comes, with no hand edits, and talk to a real server:
uploads both ways, a job with fixed and forbidden faces, polling, the result with its typed
parts, every download, cancel, list, solve, and problems parsed into the ``Problem`` model.
``raise_on_unexpected_status`` turns any answer the spec does not document into a failure.
"""

from __future__ import annotations

import csv
import importlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.service_support.api import FAST, LONG, wait_until
from tests.service_support.fixtures import service_fixture
from tests.service_support.server import REPO, ServiceProcess
from tests.service_support.stl import binary_stl, box_triangles

SPEC_PATH = REPO / "openapi" / "openapi.json"
PACKAGE = "fixture_service_client"
#: Generator warnings the spec accepts: the raw upload is declared as model/stl, model/step,
#: ... (for generators that know them) and as application/octet-stream (the one this
#: generator uses; the service reads the format from the bytes).
ACCEPTED_WARNINGS = tuple(f"Unsupported content type {t}" for t in (
    "model/stl", "model/step", "model/obj", "model/ply", "model/3mf", "model/gltf-binary"))

pytestmark = pytest.mark.e2e

service = service_fixture(workers=2)


@pytest.fixture(scope="session")
def generated(tmp_path_factory):
    """The generated client package, imported from a session-temporary folder."""
    tool = Path(sys.executable).parent / "openapi-python-client"
    assert tool.is_file(), (
        f"{tool} is missing: openapi-python-client is in the test extra "
        f"(pip install -e '.[test]')")
    root = tmp_path_factory.mktemp("generated-client")
    env = dict(os.environ)
    # The generator formats its output with ruff when it finds it: the venv's.
    env["PATH"] = f"{tool.parent}{os.pathsep}{env.get('PATH', '')}"
    run = subprocess.run(
        [str(tool), "generate", "--path", str(SPEC_PATH), "--meta", "none",
         "--output-path", str(root / PACKAGE)],
        cwd=root, env=env, capture_output=True, text=True, timeout=300,
    )
    output = run.stdout + run.stderr
    assert run.returncode == 0, output
    warnings = [line.strip() for line in output.splitlines()
                if line.startswith(("Unsupported", "Invalid", "Missing", "Could not"))]
    assert all(w in ACCEPTED_WARNINGS for w in warnings), output
    sys.path.insert(0, str(root))
    try:
        yield importlib.import_module(PACKAGE)
    finally:
        sys.path.remove(str(root))
        for name in [m for m in sys.modules if m == PACKAGE or m.startswith(PACKAGE + ".")]:
            del sys.modules[name]


def _api(name: str):
    return importlib.import_module(f"{PACKAGE}.api.{name}")


def _models():
    return importlib.import_module(f"{PACKAGE}.models")


@pytest.fixture
def client(generated, service):
    # A plain Client: keys are optional, and the spec says so.
    with generated.Client(base_url=service.base_url, timeout=60,
                          raise_on_unexpected_status=True) as c:
        yield c


@pytest.fixture(scope="module")
def stl() -> bytes:
    return binary_stl(box_triangles((3.0, 2.0, 1.0), subdivisions=2))


def _file(generated, data: bytes, name: str = "box.stl"):
    from_types = importlib.import_module(f"{PACKAGE}.types")
    return from_types.File(payload=io.BytesIO(data), file_name=name, mime_type="model/stl")


def _upload_raw(generated, client, data: bytes):
    upload_mesh = _api("meshes.upload_mesh")
    units = _models().UploadMeshUnitsType0("mm")
    return upload_mesh.sync_detailed(client=client, body=_file(generated, data), units=units)


def _wait_finished(client, job_id: str):
    get_job = _api("jobs.get_job")
    return wait_until(lambda: get_job.sync(job_id, client=client),
                      lambda job: job.status.value in ("succeeded", "failed", "cancelled"))


@pytest.fixture(scope="module")
def walk_through(generated, service, stl):
    """Upload (raw), a job with fixed and forbidden faces and 8 contacts, polled to its end."""
    models = _models()
    with generated.Client(base_url=service.base_url, timeout=60,
                          raise_on_unexpected_status=True) as c:
        response = _upload_raw(generated, c, stl)
        mesh = response.parsed
        assert response.status_code == 201 and isinstance(mesh, models.Mesh), response.content
        body = models.JobCreate.from_dict({
            "mesh_id": mesh.id, "contacts": 8, "fixed": [0, {"face": 40}],
            "forbidden": {"faces": [1, 2, 3]}, "seed": 1, **FAST,
        })
        created = _api("jobs.create_job").sync_detailed(client=c, body=body)
        assert created.status_code == 202, created.content
        assert isinstance(created.parsed, models.Job)
        assert created.headers["Location"].endswith(f"/v1/jobs/{created.parsed.id}")
        job = _wait_finished(c, created.parsed.id)
    return mesh, job


def test_raw_and_multipart_uploads_are_one_mesh(generated, client, stl, walk_through):
    models = _models()
    mesh, _ = walk_through
    again = _upload_raw(generated, client, stl)
    assert again.status_code == 200 and again.parsed.id == mesh.id
    assert mesh.units == models.MeshUnitsType0.MM
    assert mesh.triangles == len(stl[84:]) // 50

    form = models.UploadMeshFilesBody(file=_file(generated, stl),
                                      units=models.UploadMeshFilesBodyUnits.MM)
    multipart = _api("meshes.upload_mesh").sync_detailed(client=client, body=form)
    assert multipart.status_code == 200, multipart.content
    assert multipart.parsed.id == mesh.id

    fetched = _api("meshes.get_mesh").sync(mesh.id, client=client)
    assert isinstance(fetched, models.Mesh) and fetched.watertight
    original = _api("meshes.download_mesh_stl").sync(mesh.id, client=client)
    assert original.payload.read() == stl


def test_step_upload_and_brep_constraints(generated, client):
    """A STEP file through the generated client: B-rep faces typed, fixed/forbidden by them."""
    from tests.step_files import lblock_step

    models = _models()
    data = lblock_step("mm")
    response = _api("meshes.upload_mesh").sync_detailed(
        client=client, body=_file(generated, data, "lblock.step"), tolerance=0.05)
    assert response.status_code in (200, 201), response.content
    mesh = response.parsed
    assert mesh.format_.value == "step" and mesh.units == models.MeshUnitsType0.MM
    assert len(mesh.brep_faces) == 8 and isinstance(mesh.brep_faces[0], models.BrepFace)
    assert mesh.brep_faces[0].type_ == "plane"
    body = models.JobCreate.from_dict({"mesh_id": mesh.id, "fixed": [{"brep_face": 7}],
                                       "forbidden": {"brep_faces": [3, 6]}, **FAST})
    created = _api("jobs.create_job").sync_detailed(client=client, body=body)
    assert created.status_code == 202, created.content
    job = _wait_finished(client, created.parsed.id)
    assert job.status.value == "succeeded", job.error
    contacts = job.result.fixture.contacts
    assert [c.brep_face for c in contacts if c.fixed] == [7]
    assert all(isinstance(c.brep_face, int) and c.brep_face not in (3, 6) for c in contacts)
    assert all(r.brep_faces for r in job.result.icr.regions)
    assert job.result.frame.units == models.FrameUnitsType0.MM


def test_job_result_is_typed(walk_through):
    models = _models()
    _, job = walk_through
    assert job.status.value == "succeeded", job.error
    result = job.result
    assert isinstance(result, models.FixtureResult)
    contacts = result.fixture.contacts
    assert len(contacts) == 8
    assert [c.face for c in contacts if c.fixed] == [0, 40]
    assert not {c.face for c in contacts} & {1, 2, 3}
    assert result.fixture.form_closure and result.fixture.quality > 0
    assert isinstance(result.stats, models.Stats)
    assert result.stats.seconds.additional_properties["total"] > 0
    assert isinstance(result.weakest_twist, models.WeakestTwist)
    assert result.weakest_twist.kind.value in ("rotation", "translation")
    assert isinstance(result.mesh, models.MeshSummary) and result.mesh.watertight
    assert len(result.icr.regions) == 6  # one per movable contact


def test_every_download_comes_back_as_bytes_or_text(client, walk_through):
    _, job = walk_through
    assert job.status.value == "succeeded", job.error
    stl_file = _api("jobs.download_contact_mesh_stl").sync(job.id, client=client)
    data = stl_file.payload.read()
    candidates = job.result.frame.candidate_count
    assert len(data) == 84 + 50 * candidates

    ply = _api("jobs.download_contact_mesh_ply").sync(job.id, client=client).payload.read()
    assert ply.startswith(b"ply\nformat binary_little_endian")

    glb = _api("exports.download_result_glb").sync(job.id, client=client).payload.read()
    assert glb[:4] == b"glTF"
    coloured = _api("exports.download_result_ply").sync(job.id, client=client).payload.read()
    assert coloured.startswith(b"ply\n")

    text = _api("exports.download_regions_csv").sync(job.id, client=client)
    assert isinstance(text, str)
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == ["contact", "candidate", "face", "x", "y", "z"]
    assert len(rows) - 1 == sum(r.size for r in job.result.icr.regions)


def test_binary_downloads_honour_accept_octet_stream(service, walk_through):
    """The spec offers each binary download as its own type and as octet-stream: both are true."""
    mesh, job = walk_through
    paths = {f"/v1/meshes/{mesh.id}/stl": "model/stl",
             f"/v1/jobs/{job.id}/contact-mesh.stl": "model/stl",
             f"/v1/jobs/{job.id}/contact-mesh.ply": "application/ply",
             f"/v1/jobs/{job.id}/result.glb": "model/gltf-binary",
             f"/v1/jobs/{job.id}/result.ply": "application/ply"}
    with service.client() as c:
        for path, native in paths.items():
            plain = c.get(path)
            octet = c.get(path, headers={"Accept": "application/octet-stream"})
            both = c.get(path, headers={"Accept": f"{native}, application/octet-stream;q=0.5"})
            assert plain.headers["content-type"] == native, path
            assert octet.headers["content-type"] == "application/octet-stream", path
            assert both.headers["content-type"] == native, path
            assert plain.content == octet.content == both.content, path


def test_cancel_and_list(client, walk_through):
    models = _models()
    mesh, job = walk_through
    body = models.JobCreate.from_dict({"mesh_id": mesh.id, "seed": 2, **LONG})
    long_job = _api("jobs.create_job").sync(client=client, body=body)
    cancelled = _api("jobs.cancel_job").sync(long_job.id, client=client)
    assert isinstance(cancelled, models.Job), cancelled
    assert cancelled.status.value == "cancelled"

    listed = _api("jobs.list_jobs").sync(client=client, mesh_id=mesh.id)
    assert isinstance(listed, models.JobList)
    assert {j.id for j in listed.items} >= {job.id, long_job.id}
    statuses = {j.id: j.status.value for j in listed.items}
    assert statuses[long_job.id] == "cancelled" and statuses[job.id] == "succeeded"

    finished = _api("jobs.cancel_job").sync_detailed(job.id, client=client)
    assert finished.status_code == 409 and isinstance(finished.parsed, models.Problem)
    assert finished.parsed.type_.endswith("/job-finished")
    again = _api("jobs.cancel_job").sync_detailed(long_job.id, client=client)
    assert again.status_code == 200 and again.parsed.status.value == "cancelled"


def test_solve_in_one_call(generated, client, stl):
    models = _models()
    params = json.dumps({"contacts": 7, "seed": 3, **FAST})
    body = models.SolveBody(file=_file(generated, stl), params=params,
                            units=models.SolveBodyUnits.MM)
    response = _api("solve.solve").sync_detailed(client=client, body=body, wait=60)
    assert response.status_code in (200, 202), response.content
    job = response.parsed
    if response.status_code == 202:
        job = _wait_finished(client, job.id)
    assert job.status.value == "succeeded", job.error
    assert len(job.result.fixture.contacts) == 7


def test_problems_are_parsed(client, walk_through):
    models = _models()
    mesh, _ = walk_through
    missing = _api("jobs.get_job").sync_detailed("no-such-job", client=client)
    assert missing.status_code == 404
    problem = missing.parsed
    assert isinstance(problem, models.Problem)
    assert problem.status == 404 and problem.type_.endswith("/job-not-found")
    assert "no-such-job" in problem.detail

    bad = models.JobCreate.from_dict({"mesh_id": mesh.id, "fixed": [10**6], **FAST})
    invalid = _api("jobs.create_job").sync_detailed(client=client, body=bad)
    assert invalid.status_code == 422
    assert isinstance(invalid.parsed, models.Problem)
    errors = invalid.parsed.errors
    assert errors and all(isinstance(e, models.FieldError) for e in errors)
    assert errors[0].field == "fixed.0" and errors[0].location == "body"

    not_stl = _upload_raw(None, client, b"this is not an STL file at all" * 10)
    assert not_stl.status_code == 422
    assert not_stl.parsed.type_.endswith("/invalid-mesh")

    # The problem's type URI documents itself.
    kind = _api("operations.get_problem_type").sync("job-not-found", client=client)
    assert isinstance(kind, models.ProblemType)
    assert kind.type_ == problem.type_ and kind.status == 404 and kind.description


def test_keys_go_through_the_generated_authenticated_client(generated, tmp_path, stl):
    """With keys configured, the same functions take an AuthenticatedClient (bearer token)."""
    key = "generated-client-key-0123"
    proc = ServiceProcess(tmp_path / "data", workers=1, api_keys=key).start()
    try:
        models = _models()
        with generated.Client(base_url=proc.base_url, timeout=60,
                              raise_on_unexpected_status=True) as anonymous:
            refused = _upload_raw(generated, anonymous, stl)
            assert refused.status_code == 401 and isinstance(refused.parsed, models.Problem)
        with generated.AuthenticatedClient(base_url=proc.base_url, token=key, timeout=60,
                                           raise_on_unexpected_status=True) as keyed:
            stored = _upload_raw(generated, keyed, stl)
            assert stored.status_code == 201 and isinstance(stored.parsed, models.Mesh)
            listed = _api("jobs.list_jobs").sync(client=keyed)
            assert isinstance(listed, models.JobList) and listed.items == []
            body = models.JobCreate.from_dict({"mesh_id": stored.parsed.id, **FAST})
            created = _api("jobs.create_job").sync(client=keyed, body=body)
            get_job = _api("jobs.get_job")
            job = wait_until(lambda: get_job.sync(created.id, client=keyed),
                             lambda j: j.status.value in ("succeeded", "failed"), timeout=300)
            assert job.status.value == "succeeded", job.error
        # The job's view_url opens it, and its downloads, with no key (the token parameter).
        from urllib.parse import parse_qs, urlsplit

        assert isinstance(job.view_url, str)
        token = parse_qs(urlsplit(job.view_url).query)["token"][0]
        with generated.Client(base_url=proc.base_url, timeout=60,
                              raise_on_unexpected_status=True) as anonymous:
            shared = get_job.sync(job.id, client=anonymous, token=token)
            assert isinstance(shared, models.Job) and shared.status.value == "succeeded"
            csv_text = _api("exports.download_regions_csv").sync(job.id, client=anonymous,
                                                                   token=token)
            assert isinstance(csv_text, str) and csv_text.startswith("contact")
            refused = get_job.sync_detailed(job.id, client=anonymous)
            assert refused.status_code == 401 and isinstance(refused.parsed, models.Problem)
    finally:
        proc.stop()


def test_new_alpha_regions_and_evaluation(generated, client, walk_through):
    """POST /v1/jobs/{id}/regions and POST /v1/evaluations through the generated client."""
    models = _models()
    mesh, job = walk_through
    assert job.status.value == "succeeded"
    created = _api("regions.create_job_regions").sync_detailed(
        job.id, client=client, body=models.RegionsCreate(alpha=0.5))
    assert created.status_code == 201, created.content
    regions = created.parsed
    assert isinstance(regions, models.JobRegions) and isinstance(regions.icr, models.ICR)
    assert regions.id == "0.5" and regions.icr.alpha == 0.5
    assert all(isinstance(r.max_move, float) and r.area >= 0 for r in regions.icr.regions)
    fetched = _api("regions.get_job_regions").sync(job.id, "0.5", client=client)
    assert fetched.icr.to_dict() == regions.icr.to_dict()
    csv_text = _api("regions.download_job_regions_csv").sync(job.id, "0.5", client=client)
    assert isinstance(csv_text, str) and csv_text.startswith("contact,candidate,face")
    bad = _api("regions.create_job_regions").sync_detailed(
        job.id, client=client, body=models.RegionsCreate(alpha=1.5))
    assert bad.status_code == 422 and isinstance(bad.parsed, models.Problem)

    result = job.result.to_dict()
    contacts = [{"point": c["point"]} for c in result["fixture"]["contacts"]]
    body = models.EvaluationCreate.from_dict({
        "mesh_id": mesh.id, "contacts": contacts, "alpha": 0.5,
        "forbidden": {"faces": [1, 2, 3]}, "target_candidates": FAST["target_candidates"],
        "upper_bound": False})
    evaluated = _api("evaluations.create_evaluation").sync_detailed(client=client, body=body)
    assert evaluated.status_code == 200, evaluated.content
    e = evaluated.parsed
    assert isinstance(e, models.Evaluation) and e.form_closure
    assert abs(e.quality - result["fixture"]["quality"]) <= 1e-9
    assert isinstance(e.icr, models.ICR) and len(e.icr.regions) == len(contacts)


def test_a_webhook_through_the_generated_client(generated, client, walk_through):
    """Issue 14: callback_url on a job, the caller's secret, the typed delivery record."""
    from tests.service_support.webhooks import Receiver, verified

    models = _models()
    mesh, _ = walk_through
    receiver = Receiver()
    receiver.status = 200
    try:
        secret = _api("webhooks.get_webhook_secret").sync(client=client)
        assert isinstance(secret, models.WebhookSecret) and secret.secret.startswith("whsec_")
        body = models.JobCreate.from_dict({"mesh_id": mesh.id, "seed": 4, **FAST,
                                           "callback_url": receiver.url})
        created = _api("jobs.create_job").sync(client=client, body=body)
        assert created.callback_url == receiver.url
        get_job = _api("jobs.get_job")
        job = wait_until(lambda: get_job.sync(created.id, client=client),
                         lambda j: isinstance(j.webhook, models.WebhookDelivery)
                         and j.webhook.status.value == "delivered")
        assert job.webhook.event.value == f"job.{job.status.value}"
        (delivery,) = receiver.of_job(job.id)
        assert delivery["headers"]["webhook-id"] == job.webhook.id
        assert verified(secret.secret, delivery["headers"], delivery["body"])
        # Only a failed delivery can be retried: a delivered one is a typed 409 problem.
        retry = _api("jobs.retry_job_webhook").sync_detailed(job.id, client=client)
        assert retry.status_code == 409 and isinstance(retry.parsed, models.Problem)
        assert retry.parsed.type_.endswith("/webhook-not-failed")
    finally:
        receiver.down()
