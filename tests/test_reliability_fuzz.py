"""Fuzzing with schemathesis against a live server, driven by ``openapi/openapi.json``.

Every operation of the service API (issue 3 and 4's routes) gets generated requests, valid
and invalid by the spec, with an API key; raw STL upload bodies come from a strategy that
makes small valid STLs (binary and ASCII) and broken ones (truncated, bytes flipped, false
triangle counts, random bytes, text). Every response must be no 5xx and must conform to the
spec (status code documented, content type, headers, body schema). The number of examples
per operation is bounded (``FUZZ_EXAMPLES``, default 300) so the module takes a few minutes
at most on two cores; set the environment variable to fuzz longer.
"""

from __future__ import annotations

import json
import os
import struct
from collections import Counter

import numpy as np
import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from schemathesis import checks as st_checks

from service.uploads import RAW_STL_TYPES
from tests.service_support.server import REPO, ServiceProcess
from tests.service_support.stl import ascii_stl, binary_stl, box_triangles
from tests.step_files import lblock_step

pytestmark = pytest.mark.server

FUZZ_EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "300"))
KEY = "fuzz-key-0123456789"

#: The operations of the service API proper (the web page, event stream and exports of the
#: viewer issue are outside this module).
OPERATIONS = [
    "uploadMesh", "getMesh", "downloadMeshStl", "deleteMesh", "createJob", "listJobs",
    "getJob", "cancelJob", "downloadContactMeshStl", "downloadContactMeshPly", "solve",
    "healthz", "readyz", "metrics", "getProblemType",
    # issue 13 and 14: regions at a new alpha, evaluations
    "createJobRegions", "listJobRegions", "getJobRegions", "downloadJobRegionsCsv",
    "createEvaluation",
    "getWebhookSecret", "retryJobWebhook",  # issue 14 (callback_url: with createJob)
]

_TETRA = np.array([[[0, 0, 0], [0, 1, 0], [1, 0, 0]], [[0, 0, 0], [1, 0, 0], [0, 0, 1]],
                   [[0, 0, 0], [0, 0, 1], [0, 1, 0]], [[1, 0, 0], [0, 1, 0], [0, 0, 1]]],
                  dtype=float)
_VALID = [binary_stl(box_triangles((3.0, 2.0, 1.0))), ascii_stl(box_triangles((1.0, 1.0, 2.0))),
          binary_stl(_TETRA), ascii_stl(_TETRA)]


@st.composite
def _mutated(draw) -> bytes:
    data = bytearray(draw(st.sampled_from(_VALID)))
    kind = draw(st.sampled_from(["truncate", "flip", "count", "append"]))
    if kind == "truncate":
        return bytes(data[:draw(st.integers(0, len(data) - 1))])
    if kind == "flip":
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(data) - 1))
            data[i] = draw(st.integers(0, 255))
        return bytes(data)
    if kind == "count" and len(data) >= 84:
        data[80:84] = struct.pack("<I", draw(st.integers(0, 2**32 - 1)))
        return bytes(data)
    return bytes(data) + draw(st.binary(max_size=200))


STL_BODIES = st.one_of(
    st.sampled_from(_VALID),
    _mutated(),
    st.binary(max_size=300),
    st.text(max_size=200).map(lambda t: ("solid " + t).encode()),
)

for _media in sorted(RAW_STL_TYPES):
    schemathesis.openapi.media_type(_media, STL_BODIES)

_STEP = lblock_step("mm")


@st.composite
def _mutated_step(draw) -> bytes:
    data = bytearray(_STEP)
    if draw(st.booleans()):
        return bytes(data[:draw(st.integers(0, len(data) - 1))])
    for _ in range(draw(st.integers(1, 8))):
        data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
    return bytes(data)


#: Issue 14's formats: a valid STEP file, broken ones (fed to Open CASCADE in the inspection
#: process), STL bodies under another name, and noise.
OTHER_BODIES = st.one_of(st.just(_STEP), _mutated_step(), STL_BODIES,
                         st.text(max_size=200).map(lambda t: ("v 0 0 0\nf " + t).encode()))
for _media in ("model/step", "model/obj", "model/ply", "model/3mf", "model/gltf-binary"):
    schemathesis.openapi.media_type(_media, OTHER_BODIES)

schema = schemathesis.openapi.from_path(REPO / "openapi" / "openapi.json")
schema = schema.include(operation_id=OPERATIONS)


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    proc = ServiceProcess(tmp_path_factory.mktemp("fuzz") / "data", workers=1,
                          api_keys=KEY, max_upload_bytes=256 * 1024, max_triangles=5000,
                          job_time_default_s=20, job_time_max_s=60).start()
    yield proc
    proc.stop()
    total = sum(SEEN.values())
    by_op = Counter()
    for (op, _), n in SEEN.items():
        by_op[op] += n
    statuses = Counter()
    for (_, status), n in SEEN.items():
        statuses[status] += n
    print(f"\nfuzzing: {total} requests; by operation {dict(sorted(by_op.items()))}; "
          f"by status {dict(sorted(statuses.items()))}")
    # The log must show no unhandled error.
    assert "unhandled" not in proc.log_text(), proc.log_text()[-5000:]


#: Checks of responses against the spec. ``positive_data_acceptance`` is left out: a body
#: valid by the schema may still name a mesh that does not exist (the spec cannot know it),
#: which is a correct 422.
SEEN: Counter = Counter()

CHECKS = [st_checks.not_a_server_error, st_checks.status_code_conformance,
          st_checks.content_type_conformance, st_checks.response_headers_conformance,
          st_checks.response_schema_conformance]


@schema.parametrize()
@settings(max_examples=FUZZ_EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_spec(case, live):
    response = case.call_and_validate(base_url=live.base_url, headers={"X-API-Key": KEY},
                                      checks=CHECKS, timeout=60)
    SEEN[(case.operation.label, response.status_code)] += 1
    assert response.status_code < 500, response.text
    if response.status_code >= 400:
        body = json.loads(response.text)
        echoed = response.headers["x-request-id"]
        echoed = echoed[0] if isinstance(echoed, list) else echoed
        assert body["type"] and body["request_id"] == echoed
