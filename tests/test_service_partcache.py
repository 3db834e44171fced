"""The service's per-mesh cache end to end: a second job on a mesh reuses the upper limit.

Against a live server: two jobs on one mesh with other search parameters (seed, restarts)
report the same upper limit, the second from the cache (``stats.upper_bound.source``), and
the limit is at least each job's own quality (Qhull, tests/independent.py); a job with other
contact-set parameters computes its own; the entries are files in ``data_dir/cache``.
"""

from __future__ import annotations

import pytest

from tests import independent as ind
from tests.service_support.api import submit, upload_id, wait_job
from tests.service_support.fixtures import client_fixture, service_fixture
from tests.service_support.stl import binary_stl, box_triangles

pytestmark = pytest.mark.server

service = service_fixture(workers=2)
client = client_fixture()

JOB = {"target_candidates": 1500, "restarts": 1, "kicks": 2, "upper_bound": True}


def _done(client, job_id) -> dict:
    job = wait_job(client, job_id)
    assert job["status"] == "succeeded", job["error"]
    return job


def test_a_second_job_on_a_mesh_reuses_the_upper_limit(service, client):
    mesh_id = upload_id(client, binary_stl(box_triangles((3.0, 1.0, 2.0), 1)))
    first = _done(client, submit(client, mesh_id, **JOB, seed=0)["id"])
    # Two at once on the cached entry (two workers): both read it, neither breaks it.
    pair = [submit(client, mesh_id, **{**JOB, "restarts": 2}, seed=s)["id"] for s in (1, 2)]
    later = [_done(client, j) for j in pair]
    other = _done(client, submit(client, mesh_id, **{**JOB, "target_candidates": 1800},
                                 seed=0)["id"])
    stats = lambda job: job["result"]["stats"]["upper_bound"]  # noqa: E731
    assert stats(first)["source"] == "computed"
    limit = first["result"]["upper_bound"]
    for job in later:
        assert stats(job)["source"] == "cache", stats(job)
        q = ind.hull_quality(ind.fixture_wrenches(job["result"]))
        assert job["result"]["upper_bound"] == max(limit, job["result"]["fixture"]["quality"])
        assert job["result"]["upper_bound"] >= q - 1e-9
        assert stats(job)["torque_box"] == stats(first)["torque_box"]
    assert stats(other)["source"] == "computed"
    entries = sorted(p.name for p in (service.data_dir / "cache").glob("*.json"))
    assert len(entries) == 2 and all(e.startswith(mesh_id) for e in entries), entries
    # Deleting the mesh (its jobs first) removes its entries with its blob.
    for job in (first, *later, other):
        assert client.delete(f"/v1/jobs/{job['id']}").status_code == 204
    assert client.delete(f"/v1/meshes/{mesh_id}").status_code == 204
    assert not list((service.data_dir / "cache").glob(f"{mesh_id}-*.json"))
