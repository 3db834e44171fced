"""The committed OpenAPI document matches the app, and documents every operation fully."""

from __future__ import annotations

import json

from service.openapi_export import openapi_text
from tests.service_support.server import REPO

SPEC_PATH = REPO / "openapi" / "openapi.json"

OPERATIONS = {
    ("post", "/v1/meshes"): "uploadMesh",
    ("get", "/v1/meshes/{mesh_id}"): "getMesh",
    ("get", "/v1/meshes/{mesh_id}/stl"): "downloadMeshStl",
    ("delete", "/v1/meshes/{mesh_id}"): "deleteMesh",
    ("post", "/v1/jobs"): "createJob",
    ("get", "/v1/jobs"): "listJobs",
    ("get", "/v1/jobs/{job_id}"): "getJob",
    ("post", "/v1/jobs/{job_id}:cancel"): "cancelJob",
    ("get", "/v1/jobs/{job_id}/contact-mesh.stl"): "downloadContactMeshStl",
    ("get", "/v1/jobs/{job_id}/contact-mesh.ply"): "downloadContactMeshPly",
    ("post", "/v1/solve"): "solve",
    ("get", "/healthz"): "healthz",
    ("get", "/readyz"): "readyz",
    ("get", "/metrics"): "metrics",
    ("get", "/problems/{code}"): "getProblemType",
    # issue 5: the web page, the job viewer, live events and the exports
    ("get", "/"): "webPage",
    ("get", "/v1/jobs/{job_id}/view"): "viewJob",
    ("get", "/v1/jobs/{job_id}/events"): "streamJobEvents",
    ("get", "/v1/jobs/{job_id}/result.glb"): "downloadResultGlb",
    ("get", "/v1/jobs/{job_id}/result.ply"): "downloadResultPly",
    ("get", "/v1/jobs/{job_id}/regions.csv"): "downloadRegionsCsv",
    # issue 11: every download is a worker's file; large results by URL
    ("get", "/v1/jobs/{job_id}/result"): "getJobResult",
    ("get", "/v1/jobs/{job_id}/source-faces.csv"): "downloadSourceFacesCsv",
    # issue 11: a tenant frees space (also on a full disk)
    ("delete", "/v1/jobs/{job_id}"): "deleteJob",
    # issue 13: a new alpha without a new search; issue 14: evaluating a fixture
    ("post", "/v1/jobs/{job_id}/regions"): "createJobRegions",
    ("get", "/v1/jobs/{job_id}/regions"): "listJobRegions",
    ("get", "/v1/jobs/{job_id}/regions/{regions_id}"): "getJobRegions",
    ("get", "/v1/jobs/{job_id}/regions/{regions_id}/regions.csv"): "downloadJobRegionsCsv",
    ("post", "/v1/evaluations"): "createEvaluation",
    # issue 14: webhooks, signed with the caller's secret
    ("get", "/v1/webhooks/secret"): "getWebhookSecret",
    ("post", "/v1/jobs/{job_id}/webhook:retry"): "retryJobWebhook",
    # issue 14: the triangles face indices refer to, for STEP and other non-STL meshes
    ("get", "/v1/meshes/{mesh_id}/triangles.stl"): "downloadMeshTriangles",
}


def test_committed_spec_matches_the_app():
    assert SPEC_PATH.is_file(), "openapi/openapi.json is missing: run `make openapi`"
    assert SPEC_PATH.read_text(encoding="utf-8") == openapi_text(), (
        "openapi/openapi.json is out of date with the app: run `make openapi` and commit it"
    )


def test_operation_ids_are_the_stable_ones():
    spec = json.loads(openapi_text())
    found = {(method, path): op["operationId"]
             for path, item in spec["paths"].items() for method, op in item.items()}
    assert found == OPERATIONS


def test_every_response_has_a_documented_body():
    spec = json.loads(openapi_text())
    for path, item in spec["paths"].items():
        for method, op in item.items():
            for status, response in op["responses"].items():
                if status in ("204", "304"):  # no body, by definition (RFC 9110)
                    assert "content" not in response
                    continue
                content = response.get("content")
                assert content, f"{method} {path} {status} has no documented body"
                for media, body in content.items():
                    assert body.get("schema"), f"{method} {path} {status} {media}: no schema"
                if int(status) >= 400:
                    assert list(content) == ["application/problem+json"], (method, path, status)


def test_job_body_schema_names_the_issue_fields():
    schemas = json.loads(openapi_text())["components"]["schemas"]
    assert set(schemas["Job"]["properties"]) == {
        "id", "mesh_id", "params", "status", "progress", "created_at", "started_at",
        "finished_at", "attempts", "error", "result", "result_bytes", "result_url",
        "view_url", "callback_url", "webhook"}  # issue 14: views, webhooks
    assert schemas["WebhookDelivery"]["properties"]["status"]["enum"] == [
        "waiting", "pending", "delivered", "failed"]
    assert schemas["JobStatus"]["enum"] == ["queued", "running", "succeeded", "failed",
                                            "cancelled"]


def test_spec_is_written_for_code_generators():
    """Issue 14: what openapi-python-client (and other generators) need from the document."""
    spec = json.loads(openapi_text())
    paths = spec["paths"]
    upload = paths["/v1/meshes"]["post"]["requestBody"]["content"]
    # One raw type per format (issue 14: STEP, OBJ, PLY, 3MF, GLB) and octet-stream, all
    # binary: generators fold them into one bytes body.
    assert sorted(upload) == ["application/octet-stream", "model/3mf", "model/gltf-binary",
                              "model/obj", "model/ply", "model/step", "model/stl",
                              "multipart/form-data"]
    assert all(upload[t]["schema"] == {"type": "string", "format": "binary"}
               for t in upload if t != "multipart/form-data")
    # Keys are optional: the empty requirement, at the top level only.
    assert spec["security"] == [{}, {"bearerAuth": []}, {"apiKeyHeader": []}]
    for path, item in paths.items():
        for method, op in item.items():
            # Operations never require a key themselves (an empty list: never behind one).
            assert op.get("security", []) == [], (method, path)
            assert op["summary"] != op["operationId"].title(), (method, path, op["summary"])
            for status, response in op["responses"].items():
                for media, body in response.get("content", {}).items():
                    binary = body["schema"].get("format") == "binary"
                    if media.startswith("text/"):
                        assert not binary, (method, path, status, media)
                    if binary and status.startswith("2") and media != "application/json":
                        assert "application/octet-stream" in response["content"], (path, status)
    cancel = paths["/v1/jobs/{job_id}:cancel"]["post"]["responses"]
    assert not {"400", "413", "422"} & set(cancel)
    schemas = spec["components"]["schemas"]
    for part, name in (("stats", "Stats"), ("weakest_twist", "WeakestTwist"),
                       ("mesh", "MeshSummary")):
        assert schemas["FixtureResult"]["properties"][part] == {
            "$ref": f"#/components/schemas/{name}"}
    assert schemas["Problem"]["properties"]["errors"]["anyOf"][0]["items"] == {
        "$ref": "#/components/schemas/FieldError"}
