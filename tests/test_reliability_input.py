"""Hostile and broken input, each case a real HTTP request to one live server.

Every case must get a ``4xx`` ``application/problem+json`` whose ``type`` (and, for meshes,
``reason``; for fields, ``errors[].field``) names the problem, the server must stay up, and a
job accepted before the whole batch must still finish (the last test). Files that are odd
but usable (one triangle, inverted winding, non-manifold) are accepted with the
defect reported, and a job on each ends in the one outcome that file must give.
"""

from __future__ import annotations

import json
import socket

import pytest

import fixture_core as fc
from tests.service_support.api import FAST, get_job, submit, upload, upload_id, wait_job
from tests.service_support.checks import check_result
from tests.service_support.fixtures import client_fixture, service_fixture
from tests.service_support.hostile import (
    BOX,
    BOX_ASCII,
    BOX_STL,
    PROBLEM_JSON,
    ascii_with_vertex,
    header_claims,
    inverted,
    non_manifold,
    png_bytes,
    raw_exchange,
    status_of,
    two_bodies,
    zip_bytes,
)
from tests.service_support.stl import binary_stl, box_triangles

pytestmark = pytest.mark.server

UPLOAD_LIMIT = 12 * 1024 * 1024  # room for the 10^6-line ASCII files, small enough to send
MAX_TRIANGLES = 200

service = service_fixture(workers=2, max_upload_bytes=UPLOAD_LIMIT, max_triangles=MAX_TRIANGLES)
client = client_fixture()


@pytest.fixture(scope="module")
def accepted(service):
    """A mesh and a job accepted before any hostile request."""
    with service.client() as c:
        mesh_id = upload_id(c, BOX_STL)
        job = submit(c, mesh_id, target_candidates=1500, restarts=2, upper_bound=False)
    return {"mesh_id": mesh_id, "job_id": job["id"]}


def assert_problem(response, status: int, type_: str | None = None) -> dict:
    assert response.status_code == status, (response.status_code, response.text[:500])
    assert response.headers["content-type"].startswith(PROBLEM_JSON), response.headers
    body = response.json()
    assert body["status"] == status and body["detail"], body
    assert body["request_id"] == response.headers["x-request-id"]
    if type_ is not None:
        assert body["type"] == f"/problems/{type_}", body
    return body


def test_a_job_is_accepted_before_the_batch(client, accepted):
    assert get_job(client, accepted["job_id"])["status"] in ("queued", "running", "succeeded")


# -- files ------------------------------------------------------------------------------------

REPEATED_SOLIDS = b"solid x\n" * 10**6  # 8 MB
NESTED_SOLIDS = b"solid a\n" + b"  solid a\n" * 10**6  # each opens a solid in the last one

BROKEN_FILES = [
    pytest.param(b"", "empty", id="empty-body"),
    pytest.param(b"s", "not_stl", id="1-byte"),
    pytest.param(b"\0" * 83, "truncated", id="83-bytes"),
    pytest.param(header_claims(10**9), "truncated", id="header-claims-1e9"),
    pytest.param(BOX_STL[:-20], "truncated", id="truncated-binary"),
    pytest.param(ascii_with_vertex("nan"), "non_finite", id="ascii-nan"),
    pytest.param(ascii_with_vertex("inf"), "non_finite", id="ascii-inf"),
    pytest.param(ascii_with_vertex("1e300"), "non_finite", id="ascii-1e300"),
    pytest.param(BOX_ASCII.replace("endloop", "").encode(), "truncated", id="missing-endloop"),
    pytest.param(REPEATED_SOLIDS, "empty", id="1e6-repeated-solid"),
    pytest.param(NESTED_SOLIDS, "empty", id="1e6-nested-solid"),
    pytest.param(png_bytes(), "not_stl", id="png-renamed-stl"),
    pytest.param(zip_bytes(), "not_stl", id="zip-renamed-stl"),
    pytest.param(binary_stl(BOX * 0.0), "degenerate", id="all-degenerate"),
    pytest.param(binary_stl(box_triangles((1.0, 1.0, 1.0), 3)), "too_many_triangles",
                 id="more-triangles-than-the-limit"),
]


@pytest.mark.parametrize("how", ["raw", "multipart"])
@pytest.mark.parametrize(("data", "reason"), BROKEN_FILES)
def test_broken_file_is_422_naming_the_defect(client, data, reason, how):
    assert len(data) <= UPLOAD_LIMIT
    body = assert_problem(upload(client, data, how), 422, "invalid-mesh")
    assert body["reason"] == reason, body


#: Each odd file's mesh summary, and the one outcome its FAST job must have (found by solving
#: each once with the library): ("refused", problem) for a job refused at submission,
#: ("fails", kind) for a certified refusal, or ("holds",
#: warnings) for a form-closure result whose warnings contain each of these phrases and no
#: "nearly symmetric" unless listed.
USABLE_ODD = [
    pytest.param(binary_stl(BOX[:1]), {"triangles": 1, "watertight": False},
                 ("fails", "free_twist"), id="single-triangle"),
    # Stored, but a job on it is refused until it names a body (or bodies="rigid").
    pytest.param(two_bodies(), {"triangles": 96, "watertight": True},
                 ("refused", "multiple-bodies"), id="two-disjoint-bodies"),
    pytest.param(inverted(), {"winding_repaired": True, "watertight": True},
                 ("holds", ["winding was inverted"]), id="inverted-winding"),
    pytest.param(non_manifold(), {"watertight": False},
                 ("holds", ["not watertight"]), id="non-manifold"),
    # The core's ASCII parser skips stray 'solid' lines: a million of them before real facets
    # cost a linear scan (no blow-up), and the facets are the mesh.
    pytest.param(b"solid a\n" * 10**6 + BOX_ASCII.encode(), {"triangles": 48},
                 ("holds", []), id="1e6-solid-lines-then-facets"),
]


@pytest.mark.parametrize(("data", "expected", "outcome"), USABLE_ODD)
def test_odd_but_usable_mesh_is_accepted_with_its_defect_reported(client, data, expected,
                                                                  outcome):
    response = upload(client, data)
    assert response.status_code == 201, response.text
    mesh = response.json()
    for key, value in expected.items():
        assert mesh[key] == value, (key, mesh)
    kind, detail = outcome
    if kind == "refused":
        refused = client.post("/v1/jobs", json={"mesh_id": mesh["id"], **FAST})
        assert_problem(refused, 422, detail)
        assert len(refused.json()["bodies"]) == 2, refused.json()
        job = wait_job(client, submit(client, mesh["id"], body=0, **FAST)["id"])
        assert job["status"] == "succeeded", job
        return
    job = wait_job(client, submit(client, mesh["id"], **FAST)["id"])
    if kind == "fails":
        assert job["status"] == "failed" and job["result"] is None, job
        assert job["error"]["type"] == "/problems/no-form-closure", job["error"]
        assert job["error"]["kind"] == detail, job["error"]
        return
    assert job["status"] == "succeeded", job
    result = job["result"]
    contact = client.get(f"/v1/jobs/{job['id']}/contact-mesh.stl")
    assert contact.status_code == 200
    check_result(result, fc.parse_stl(data), fc.parse_stl(contact.content))  # Qhull quality
    assert result["fixture"]["form_closure"] is True and result["fixture"]["quality"] > 0
    warnings = [str(w) for w in result["warnings"]]
    for phrase in detail:
        assert any(phrase in w for w in warnings), (phrase, warnings)
    if "nearly symmetric" not in detail:
        assert not any("nearly symmetric" in w for w in warnings), warnings


# -- size limits on the wire ------------------------------------------------------------------

def _over_limit_head(framing: str) -> tuple[bytes, list[bytes]]:
    over = UPLOAD_LIMIT + 4096
    base = b"POST /v1/meshes HTTP/1.1\r\nHost: t\r\nContent-Type: model/stl\r\n"
    if framing == "true-content-length":
        # Refused from the header: only a little of the body is ever sent.
        return base + b"Content-Length: %d\r\n\r\n" % over, [b"\0" * 4096]
    if framing == "chunked":
        piece = 1024 * 1024
        chunk = b"%x\r\n%s\r\n" % (piece, b"\0" * piece)
        return base + b"Transfer-Encoding: chunked\r\n\r\n", [chunk] * (over // piece + 1)
    raise ValueError(framing)


@pytest.mark.parametrize("framing", ["true-content-length", "chunked"])
def test_over_limit_upload_is_413_and_the_connection_closed(service, framing):
    head, chunks = _over_limit_head(framing)
    answer = raw_exchange(service.port, head, chunks)  # reads until the server closes
    assert status_of(answer) == 413, answer[:300]
    assert b"application/problem+json" in answer.split(b"\r\n\r\n", 1)[0]
    assert b'"type":"/problems/payload-too-large"' in answer


def test_over_limit_upload_with_a_false_length_is_refused_and_the_connection_closed(service):
    """It announces 1,000 bytes and then sends megabytes more.

    The service answers the 1,000 bytes it was promised (a truncated STL: 422), and the
    bytes that follow are not a request: uvicorn answers them with a plain 400 and closes
    the connection instead of holding it open.
    """
    head = (b"POST /v1/meshes HTTP/1.1\r\nHost: t\r\nContent-Type: model/stl\r\n"
            b"Content-Length: 1000\r\n\r\n")
    with socket.create_connection(("127.0.0.1", service.port), timeout=30) as sock:
        sock.sendall(head + header_claims(48, 1000))
        first = b""
        while b'"request_id"' not in first:
            part = sock.recv(65536)
            assert part, first
            first += part
        assert status_of(first) == 422 and b"/problems/invalid-mesh" in first, first[:300]
        rest = b""
        try:
            for _ in range(UPLOAD_LIMIT // 65536 + 2):
                sock.sendall(b"\0" * 65536)
        except (BrokenPipeError, ConnectionResetError):
            pass
        try:
            while part := sock.recv(65536):
                rest += part
        except ConnectionResetError:
            pass  # closed with our unread bytes pending: a reset is a close too
    assert not rest or status_of(rest) == 400, rest[:300]


def test_multipart_with_1000_extra_fields_is_refused(client):
    fields = [("units", (None, "mm"))] + [(f"x{i}", (None, "1")) for i in range(1000)]
    response = client.post("/v1/meshes", files=[("file", ("p.stl", BOX_STL, "model/stl")),
                                                *fields])
    body = assert_problem(response, 422, "validation-error")
    assert body["errors"][0]["location"] == "form", body


def test_multipart_with_1000_repeated_known_fields_is_refused(client):
    fields = [("units", (None, "mm"))] * 1000
    response = client.post("/v1/meshes", files=[("file", ("p.stl", BOX_STL, "model/stl")),
                                                *fields])
    assert_problem(response, 422, "validation-error")


# -- job bodies ---------------------------------------------------------------------------

def _deep(n: int) -> bytes:
    return b'{"mesh_id": ' + b"[" * n + b"]" * n + b"}"


def test_deeply_nested_json_is_refused(client, accepted):
    for depth in (100, 100_000):
        response = client.post("/v1/jobs", content=_deep(depth),
                               headers={"Content-Type": "application/json"})
        assert_problem(response, 422, "json-too-deep")


def test_million_element_face_list_is_refused_while_reading(client, accepted):
    faces = ",".join(str(i % 48) for i in range(10**6))
    body = f'{{"mesh_id": "{accepted["mesh_id"]}", "forbidden": {{"faces": [{faces}]}}}}'
    response = client.post("/v1/jobs", content=body.encode(),
                           headers={"Content-Type": "application/json"})
    assert_problem(response, 413, "payload-too-large")
    # Streamed without a length too.
    response = client.post("/v1/jobs", content=iter([body.encode()[i:i + 65536]
                                                     for i in range(0, len(body), 65536)]),
                           headers={"Content-Type": "application/json"})
    assert_problem(response, 413, "payload-too-large")


def test_million_element_face_list_in_solve_params_is_refused(client):
    faces = ",".join(str(i % 48) for i in range(10**6))
    response = client.post("/v1/solve", files={"file": ("p.stl", BOX_STL, "model/stl")},
                           data={"params": f'{{"forbidden": {{"faces": [{faces}]}}}}'})
    assert_problem(response, 422, "validation-error")


def _job_cases(mesh_id: str):
    n = len(BOX)
    return {
        "wrong-types": ({"mesh_id": mesh_id, "contacts": "seven", "alpha": [1]},
                        {"contacts", "alpha"}),
        "negative-alpha": ({"mesh_id": mesh_id, "alpha": -0.5}, {"alpha"}),
        "alpha-one": ({"mesh_id": mesh_id, "alpha": 1.0}, {"alpha"}),
        "negative-faces": ({"mesh_id": mesh_id, "fixed": [-2], "forbidden": {"faces": [-1]}},
                           {"fixed.0", "forbidden.faces.0"}),
        "faces-out-of-range": ({"mesh_id": mesh_id, "fixed": [n + 5],
                                "forbidden": {"faces": [0, n]}},
                               {"fixed.0", "forbidden.faces.1"}),
        "duplicate-fixed-faces": ({"mesh_id": mesh_id, "fixed": [3, {"face": 3}]},
                                  {"fixed.1.face"}),
        "fixed-also-forbidden": ({"mesh_id": mesh_id, "fixed": [4],
                                  "forbidden": {"faces": [4]}}, {"fixed.0"}),
        "all-faces-forbidden": ({"mesh_id": mesh_id, "forbidden": {"faces": list(range(n))}},
                                {"forbidden.faces"}),
        "non-hex-mesh-id": ({"mesh_id": "zz" * 32}, {"mesh_id"}),
        "path-traversal-mesh-id": ({"mesh_id": "../../../../etc/passwd"}, {"mesh_id"}),
        "unknown-mesh": ({"mesh_id": "0" * 64}, {"mesh_id"}),
        "unknown-field": ({"mesh_id": mesh_id, "restart": 1}, {"restart"}),
        "body-not-an-object": ([1, 2, 3], None),
    }


JOB_CASES = ["wrong-types", "negative-alpha", "alpha-one", "negative-faces",
             "faces-out-of-range",
             "duplicate-fixed-faces", "fixed-also-forbidden", "all-faces-forbidden",
             "non-hex-mesh-id", "path-traversal-mesh-id", "unknown-mesh", "unknown-field",
             "body-not-an-object"]


@pytest.mark.parametrize("case", JOB_CASES)
def test_bad_job_body_is_422_naming_each_field(client, accepted, case):
    payload, fields = _job_cases(accepted["mesh_id"])[case]
    body = assert_problem(client.post("/v1/jobs", json=payload), 422, "validation-error")
    if fields is not None:
        assert fields <= {e["field"] for e in body["errors"]}, body["errors"]


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_nan_alpha_literal_is_422(client, accepted, literal):
    text = f'{{"mesh_id": "{accepted["mesh_id"]}", "alpha": {literal}}}'
    response = client.post("/v1/jobs", content=text.encode(),
                           headers={"Content-Type": "application/json"})
    body = assert_problem(response, 422, "validation-error")
    assert [e["field"] for e in body["errors"]] == ["alpha"]
    # The problem body itself is strict JSON (no NaN echoed back).
    json.loads(response.text, parse_constant=lambda c: pytest.fail(f"{c} in the answer"))


def test_malformed_json_is_a_problem(client):
    response = client.post("/v1/jobs", content=b'{"mesh_id": ',
                           headers={"Content-Type": "application/json"})
    assert_problem(response, 422)


# -- ids and names ---------------------------------------------------------------------------

BAD_IDS = [
    pytest.param("..%2F..%2F..%2Fetc%2Fpasswd", id="encoded-traversal"),
    pytest.param("..", id="dot-dot"),
    pytest.param("z" * 64, id="non-hex"),
    pytest.param("0" * 64, id="unknown-hex"),
    pytest.param("%00", id="nul"),
    pytest.param("a" * 5000, id="overlong"),
]


@pytest.mark.parametrize("mesh_id", BAD_IDS)
@pytest.mark.parametrize("suffix", ["", "/stl"])
def test_bad_mesh_ids_are_404(client, mesh_id, suffix):
    response = client.get(f"/v1/meshes/{mesh_id}{suffix}")
    assert_problem(response, 404)


def test_traversal_does_not_escape_the_routes(client):
    for path in ("/v1/meshes/../../etc/passwd", "/v1/meshes/%2e%2e/%2e%2e/etc/passwd/stl"):
        response = client.get(path)
        assert response.status_code == 404, response.text
        assert b"root:" not in response.content


@pytest.mark.parametrize("job_id", ["unknown", "0" * 36, "../../etc/passwd", "%00",
                                    "a" * 5000])
@pytest.mark.parametrize("suffix", ["", "/contact-mesh.stl"])
def test_unknown_job_ids_are_404(client, job_id, suffix):
    assert_problem(client.get(f"/v1/jobs/{job_id}{suffix}"), 404)


def test_unknown_job_cancel_is_404(client):
    assert_problem(client.post("/v1/jobs/nope:cancel"), 404, "job-not-found")


def test_unicode_file_name_is_kept(client):
    name = "Prüfteil_治具_🔩.stl"
    data = binary_stl(box_triangles((2.0, 2.0, 1.0), 1))
    response = client.post("/v1/meshes", files={"file": (name, data, "model/stl")})
    assert response.status_code == 201, response.text
    assert response.json()["filename"] == name
    download = client.get(f"/v1/meshes/{response.json()['id']}/stl")
    assert download.status_code == 200 and download.content == data


def test_directories_are_dropped_from_file_names(client):
    data = binary_stl(box_triangles((2.0, 1.0, 1.0), 1))
    response = client.post("/v1/meshes",
                           files={"file": ("../../etc/C:\\parts\\bracket.stl", data, "model/stl")})
    assert response.status_code == 201, response.text
    assert response.json()["filename"] == "bracket.stl"


@pytest.mark.parametrize("name", ["a" * 300 + ".stl", "é" * 200 + ".stl", "bad\x01name.stl"],
                         ids=["overlong-ascii", "overlong-utf8", "control-character"])
def test_bad_file_names_are_422(client, name):
    # Built by hand: httpx would percent-escape the control character.
    boundary = "b0undary"
    body = (f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="{name}"'
            f"\r\nContent-Type: model/stl\r\n\r\n").encode() + BOX_STL + \
        f"\r\n--{boundary}--\r\n".encode()
    response = client.post("/v1/meshes", content=body, headers={
        "Content-Type": f"multipart/form-data; boundary={boundary}"})
    body = assert_problem(response, 422, "validation-error")
    assert body["errors"][0]["field"] == "file"


def test_overlong_request_id_is_replaced_and_a_sane_one_echoed(client):
    response = client.get("/v1/jobs/nope", headers={"X-Request-ID": "x" * 500})
    assert response.headers["x-request-id"] != "x" * 500
    assert response.json()["request_id"] == response.headers["x-request-id"]
    response = client.get("/v1/jobs/nope", headers={"X-Request-ID": "plm-42.retry:3"})
    assert response.headers["x-request-id"] == "plm-42.retry:3"
    assert response.json()["request_id"] == "plm-42.retry:3"


# -- afterwards ------------------------------------------------------------------------------

def test_service_is_up_and_the_accepted_job_finished(client, accepted, service):
    assert client.get("/healthz").status_code == 200
    assert client.get("/readyz").status_code == 200
    job = wait_job(client, accepted["job_id"])
    assert job["status"] == "succeeded", job
    assert job["result"]["fixture"]["form_closure"] is True
    assert job["result"]["fixture"]["quality"] > 0
    # A job accepted now runs too.
    late = wait_job(client, submit(client, accepted["mesh_id"], **FAST)["id"])
    assert late["status"] == "succeeded", late
    assert "Traceback" not in service.log_text()
