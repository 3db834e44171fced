"""Scale-out with real parts: two API replicas, one PostgreSQL store, one Dask cluster.

A real PostgreSQL server (Debian's package, a fresh cluster on a free loopback port), a real
``dask scheduler`` with two single-threaded ``dask worker`` processes, and two
``python -m service`` processes with the same ``database_url``, the same data directory (the
shared volume of a deployment) and ``executor`` set to the scheduler. Jobs are submitted to
one replica and polled on the other; cancel crosses replicas; a worker killed with SIGKILL
mid-job costs an attempt and the job finishes on the other worker; every job ends exactly
once (each run to completion is one line in the workers' logs).
"""

from __future__ import annotations

import os
import re
import signal
import threading
import time
from collections import Counter
from datetime import datetime

import pytest

from fixture_core.shapes import paper_box
from tests.service_support.api import TERMINAL, get_job, submit, upload_id, wait_job, wait_until
from tests.service_support.cluster import DaskCluster, PostgresServer, postgres_unavailable
from tests.service_support.server import ServiceProcess, pid_gone
from tests.service_support.stl import binary_stl
from tests.service_support.timing import scaled

pytestmark = [pytest.mark.server, pytest.mark.postgres, pytest.mark.dask]

SMALL = {"target_candidates": 1000, "restarts": 1, "upper_bound": False}
#: Runs for minutes unless stopped: for cancel.
LONG = {"target_candidates": 100_000, "restarts": 100, "upper_bound": False}
#: A few seconds of work: long enough to kill its worker midway, short enough to rerun.
MEDIUM = {"target_candidates": 60_000, "restarts": 4, "upper_bound": False}


def replica_pair(url: str, shared, **settings):
    """Two ``python -m service`` replicas on one store and one data directory (yields both).

    ``settings`` go to both (e.g. ``executor``, ``lease_s``); logs are plain text, one file
    per replica beside the data directory.
    """
    procs = []
    for name in ("a", "b"):
        proc = ServiceProcess(shared, database_url=url, workers=1, log_format="text",
                              **settings)
        proc.log_path = shared.parent / f"replica-{name}.log"
        procs.append(proc.start())
    yield procs
    for proc in procs:
        proc.stop()


def wait_solving(client, job_id: str) -> dict:
    """Wait until the job runs and its solver reports progress (past loading the mesh)."""
    return wait_until(lambda: get_job(client, job_id),
                      lambda j: j["status"] == "running"
                      and (j["progress"] or {}).get("phase") in ("search", "optimize"), 60)


@pytest.fixture(scope="session")
def postgres():
    reason = postgres_unavailable()
    if reason:
        pytest.skip(reason)
    server = PostgresServer().start()
    yield server
    server.stop()


@pytest.fixture(scope="session")
def dask_cluster(tmp_path_factory):
    pytest.importorskip("distributed", reason="dask distributed is not installed")
    cluster = DaskCluster(tmp_path_factory.mktemp("dask"), n_workers=2).start()
    yield cluster
    cluster.stop()


@pytest.fixture(scope="module")
def replicas(postgres, dask_cluster, tmp_path_factory):
    url = postgres.create_database("replicas")
    shared = tmp_path_factory.mktemp("shared") / "data"
    yield from replica_pair(url, shared, executor=dask_cluster.address)


@pytest.fixture(scope="module")
def mesh_id(replicas):
    with replicas[0].client() as a:
        return upload_id(a, binary_stl(paper_box(1000)))


def completions(cluster: DaskCluster) -> Counter:
    """Runs to completion per job id, from the workers' logs."""
    return Counter(re.findall(r"fixture-task completed job=(\S+)", cluster.all_worker_logs()))


def test_claims_on_postgres_take_each_job_once(postgres):
    """Four threads claiming from one PostgreSQL queue: every job is claimed exactly once."""
    from service.core.db import PostgresDatabase
    from service.jobs import JobQueue

    db = PostgresDatabase(postgres.create_database("claims"))
    db.migrate()
    db.migrate()  # idempotent
    with db.transaction() as tx:
        tx.execute("INSERT INTO meshes (id, bytes, triangles, format, summary, created_at)"
                   " VALUES ('m', 1, 1, 'binary', '{}', 0)")
        tx.execute("INSERT INTO mesh_owners (mesh_id, owner, created_at) VALUES "
                   "('m', '', 0)")
    queue = JobQueue(db, 1000)
    ids = {queue.submit("m", {}, 10.0, owner="")[0].id for _ in range(60)}
    claimed: list[str] = []
    lock = threading.Lock()

    def claimer():
        mine = JobQueue(db, 1000)
        while (job := mine.claim_next("t")) is not None:
            with lock:
                claimed.append(job.id)

    threads = [threading.Thread(target=claimer) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    db.close()
    assert sorted(claimed) == sorted(ids)


def test_jobs_submitted_to_one_replica_are_polled_on_the_other(replicas, mesh_id):
    a, b = replicas
    with a.client() as ca, b.client() as cb:
        assert cb.get(f"/v1/meshes/{mesh_id}").status_code == 200  # one store
        jobs = [submit(ca, mesh_id, **SMALL)["id"] for _ in range(4)]
        jobs += [submit(cb, mesh_id, **SMALL)["id"] for _ in range(2)]
        for job_id in jobs:
            job = wait_job(cb if job_id in jobs[:4] else ca, job_id)
            assert job["status"] == "succeeded", job
            assert job["attempts"] == 1
            assert job["result"]["fixture"]
            # Every download was written by a Dask worker into the shared data directory.
            for name in ("contact-mesh.stl", "result.glb", "regions.csv", "source-faces.csv"):
                assert ca.get(f"/v1/jobs/{job_id}/{name}").status_code == 200, name
            served = cb.get(job["result_url"])
            assert served.status_code == 200 and served.json() == job["result"]
        listed = {j["id"] for j in cb.get("/v1/jobs", params={"limit": 100}).json()["items"]}
        assert set(jobs) <= listed


def test_idempotency_keys_are_shared(replicas, mesh_id):
    a, b = replicas
    with a.client() as ca, b.client() as cb:
        headers = {"Idempotency-Key": "scale-1"}
        first = ca.post("/v1/jobs", json={"mesh_id": mesh_id, **SMALL}, headers=headers)
        again = cb.post("/v1/jobs", json={"mesh_id": mesh_id, **SMALL}, headers=headers)
        assert first.status_code == 202 and again.status_code == 202
        assert again.json()["id"] == first.json()["id"]
        assert wait_job(cb, first.json()["id"])["status"] == "succeeded"


def test_cancel_on_the_other_replica_stops_the_task(replicas, mesh_id, dask_cluster):
    a, b = replicas
    with a.client() as ca, b.client() as cb:
        job_id = submit(ca, mesh_id, **LONG)["id"]
        wait_solving(cb, job_id)
        response = cb.post(f"/v1/jobs/{job_id}:cancel")
        assert response.status_code == 200 and response.json()["status"] == "cancelled"
        # The solver stops at its next iteration: the worker says so, and is free again.
        wait_until(dask_cluster.all_worker_logs,
                   lambda text: f"fixture-task cancelled job={job_id}" in text, 30)
        assert get_job(ca, job_id)["status"] == "cancelled"
        follow = [submit(ca, mesh_id, **SMALL)["id"] for _ in range(2)]
        for f in follow:
            assert wait_job(cb, f, timeout=60)["status"] == "succeeded"
        assert completions(dask_cluster)[job_id] == 0


def test_a_time_limit_stops_the_task_cooperatively(replicas, mesh_id, dask_cluster):
    a, b = replicas
    with a.client() as ca, b.client() as cb:
        job_id = submit(ca, mesh_id, time_limit_s=2, **LONG)["id"]
        job = wait_job(cb, job_id, timeout=60)
        assert job["status"] == "failed", job
        assert job["error"]["type"].endswith("/time-limit-exceeded")
        wait_until(dask_cluster.all_worker_logs,
                   lambda text: f"fixture-task cancelled job={job_id}" in text, 30)


def test_a_killed_worker_costs_an_attempt_and_the_job_finishes_elsewhere(
        replicas, mesh_id, dask_cluster):
    a, b = replicas
    with a.client() as ca, b.client() as cb:
        job_id = submit(cb, mesh_id, **MEDIUM)["id"]
        running = wait_solving(ca, job_id)
        pid = running["progress"]["worker_pid"]
        victim = next(p for p in dask_cluster.workers if p.pid == pid)
        os.kill(pid, signal.SIGKILL)
        victim.wait(10)
        job = wait_job(ca, job_id, timeout=120)
        assert job["status"] == "succeeded", job
        assert job["attempts"] == 2
        assert job["progress"]["worker_pid"] != pid
        assert completions(dask_cluster)[job_id] == 1
    dask_cluster.add_worker("worker-2")  # back to two for what follows
    dask_cluster.wait_workers(2)


def test_a_stopped_replica_hands_its_running_job_to_the_other(replicas, mesh_id,
                                                              dask_cluster):
    """SIGTERM to the replica holding a running job: it is re-queued and the other runs it."""
    a, b = replicas
    with a.client() as ca:
        job_id = submit(ca, mesh_id, **MEDIUM)["id"]
        wait_solving(ca, job_id)
    holder = next(p for p in (a, b) if f"job {job_id} attempt 1 submitted" in p.log_text())
    other = b if holder is a else a
    holder.stop()
    try:
        with other.client() as co:
            job = wait_job(co, job_id, timeout=120)
        assert job["status"] == "succeeded", job
        assert job["attempts"] == 2
        assert f"job {job_id} attempt 2 submitted" in other.log_text()
        assert completions(dask_cluster)[job_id] == 1
    finally:
        holder.start()


def test_every_job_ended_exactly_once(replicas, dask_cluster):
    a, b = replicas
    with a.client() as ca:
        jobs = ca.get("/v1/jobs", params={"limit": 100}).json()["items"]
    assert jobs
    done = completions(dask_cluster)
    for job in jobs:
        assert job["status"] in TERMINAL, job
        expected = 1 if job["status"] == "succeeded" else 0
        assert done[job["id"]] == expected, (job, done[job["id"]])
    assert sum(done.values()) == sum(1 for j in jobs if j["status"] == "succeeded")


@pytest.fixture(scope="module")
def local_replicas(postgres, tmp_path_factory):
    """Two replicas on one PostgreSQL store, each with its own local process pool."""
    url = postgres.create_database("local_replicas")
    shared = tmp_path_factory.mktemp("shared-local") / "data"
    yield from replica_pair(url, shared)


def test_local_pools_share_one_postgres_store(local_replicas):
    """The local executor on PostgreSQL: each job runs once, and a cancel crosses replicas."""
    a, b = local_replicas
    with a.client() as ca, b.client() as cb:
        mesh = upload_id(ca, binary_stl(paper_box(1000)))
        long_id = submit(ca, mesh, **LONG)["id"]
        running = wait_solving(cb, long_id)
        pid = running["progress"]["worker_pid"]
        # Cancel on the replica that does not run it (their logs say which one does).
        holder = wait_until(
            lambda: [p for p in (a, b) if f"job {long_id} attempt 1 started" in p.log_text()],
            bool, 30)[0]
        other = cb if holder is a else ca
        assert other.post(f"/v1/jobs/{long_id}:cancel").json()["status"] == "cancelled"

        # The holder saw the cancel and killed its worker.
        wait_until(lambda: pid_gone(pid), bool, timeout=30)
        jobs = [submit(c, mesh, **SMALL)["id"] for c in (ca, cb, ca, cb)]
        for job_id in jobs:
            job = wait_job(cb, job_id, timeout=60)
            assert job["status"] == "succeeded" and job["attempts"] == 1, job


#: A short lease, so that a replica killed outright is taken over within seconds. Long
#: enough for a busy machine: a live replica renews every lease_s / 3 seconds, and between
#: a claim and its first renewal it only starts a process (its forkserver is started before
#: it claims anything). Stretched by the measured machine-speed factor.
SHORT_LEASE_S = round(scaled(3.0), 1)


@pytest.fixture(scope="module")
def short_lease_replicas(postgres, tmp_path_factory):
    """Two local-pool replicas on one PostgreSQL store, with a short lease checked each second."""
    url = postgres.create_database("short_lease")
    shared = tmp_path_factory.mktemp("shared-lease") / "data"
    yield from replica_pair(url, shared, lease_s=SHORT_LEASE_S, housekeeping_s=1)


def test_a_replica_killed_outright_loses_its_job_to_the_other(short_lease_replicas):
    """SIGKILL of the replica running a job: no shutdown code runs, nothing is released.

    Its worker process goes too (it watches its parent), the lease runs out, and the other
    replica's housekeeping re-queues the job and runs it: one more attempt, one success.
    """
    a, b = short_lease_replicas
    with a.client() as ca:
        mesh = upload_id(ca, binary_stl(paper_box(1000)))
        job_id = submit(ca, mesh, **MEDIUM)["id"]
        running = wait_solving(ca, job_id)
    worker_pid = running["progress"]["worker_pid"]
    holder = wait_until(
        lambda: [p for p in (a, b) if f"job {job_id} attempt 1 started" in p.log_text()],
        bool, 30)[0]
    other = b if holder is a else a
    holder.kill9()
    try:
        wait_until(lambda: pid_gone(worker_pid), bool, timeout=30)
        with other.client() as co:
            job = wait_job(co, job_id, timeout=120)
            assert job["status"] == "succeeded", job
            assert job["attempts"] == 2, job
            assert job["result"]["fixture"]["form_closure"] is True
            assert f"job {job_id} attempt 2 started" in other.log_text()
            # The killed replica's attempt left nothing behind: the job is listed once.
            listed = co.get("/v1/jobs", params={"mesh_id": mesh}).json()["items"]
            assert [j["id"] for j in listed] == [job_id]
    finally:
        holder.start()


def test_postgres_going_away_is_a_503_and_the_service_recovers(short_lease_replicas,
                                                               postgres):
    """The store crashes while a job runs: clear 503s meanwhile, then everything continues.

    Requests that need the store answer ``503 storage-unavailable`` with ``Retry-After``
    (``/healthz`` stays up, ``/readyz`` says not ready); once PostgreSQL is back, both
    replicas reconnect by themselves, the job that was running ends succeeded (re-run if its
    result could not be written meanwhile), and new jobs run.
    """
    a, b = short_lease_replicas
    with a.client() as ca, b.client() as cb:
        mesh = upload_id(ca, binary_stl(paper_box(1000)))
        job_id = submit(ca, mesh, **MEDIUM)["id"]
        wait_until(lambda: get_job(ca, job_id), lambda j: j["status"] == "running", 60)
        logged = [len(p.log_text()) for p in (a, b)]
        postgres.pause()
        try:
            for c in (ca, cb):
                response = c.get(f"/v1/jobs/{job_id}")
                assert response.status_code == 503, response.text
                assert response.headers["content-type"].startswith("application/problem+json")
                assert response.json()["type"].endswith("/storage-unavailable")
                assert "cannot be reached" in response.json()["detail"]
                assert int(response.headers["retry-after"]) > 0
                assert c.get("/healthz").status_code == 200
                assert c.get("/readyz").status_code == 503
            # The executors' loops meet the outage too (each says so once in its log).
            wait_until(lambda: [p.log_text()[n:] for p, n in zip((a, b), logged, strict=True)],
                       lambda logs: all("the job store is unavailable" in t for t in logs), 30)
        finally:
            postgres.resume()
        for c in (ca, cb):
            # At once: a connection the server closed is noticed before it is used.
            assert c.get(f"/v1/jobs/{job_id}").status_code == 200
            assert c.get("/readyz").status_code == 200
        job = wait_job(cb, job_id, timeout=120)
        assert job["status"] == "succeeded", job
        assert job["result"]["fixture"]["form_closure"] is True
        after = [submit(c, mesh, **SMALL)["id"] for c in (ca, cb)]
        for new_id in after:
            assert wait_job(ca, new_id, timeout=60)["status"] == "succeeded"


@pytest.fixture(scope="module")
def outage_replicas(postgres, tmp_path_factory):
    """Two local-pool replicas on one PostgreSQL store, with the default 30 s lease."""
    url = postgres.create_database("outage")
    shared = tmp_path_factory.mktemp("shared-outage") / "data"
    yield from replica_pair(url, shared, housekeeping_s=1)


def test_a_result_that_arrives_while_postgres_is_down_is_written_when_it_is_back(
        outage_replicas, postgres):
    """The job's worker finishes during the outage: its result is kept, not re-solved."""
    a, b = outage_replicas
    with a.client() as ca, b.client() as cb:
        mesh = upload_id(ca, binary_stl(paper_box(1000)))
        job_id = submit(ca, mesh, **MEDIUM)["id"]
        running = wait_solving(ca, job_id)
        worker_pid = running["progress"]["worker_pid"]
        holder = next(p for p in (a, b) if f"job {job_id} attempt 1 started" in p.log_text())
        postgres.pause()
        try:
            # It solved and sent its result.
            wait_until(lambda: pid_gone(worker_pid), bool, timeout=120)
            wait_until(holder.log_text,
                       lambda text: f"job {job_id} attempt 1 ended succeeded, but the job "
                                    f"store is unavailable" in text, 30)
        finally:
            resumed_at = time.time()
            postgres.resume()
        job = wait_job(cb, job_id, timeout=60)
        assert job["status"] == "succeeded" and job["attempts"] == 1, job
        assert job["result"]["fixture"]["form_closure"] is True
        assert f"job {job_id} attempt 1: outcome succeeded written after the outage" \
            in holder.log_text()
        # finished_at is when the worker ended, not when the store came back.
        finished = datetime.fromisoformat(job["finished_at"].replace("Z", "+00:00"))
        assert finished.timestamp() < resumed_at


@pytest.fixture(scope="module")
def dask_short_lease_replicas(postgres, dask_cluster, tmp_path_factory):
    """Two Dask-executor replicas on one PostgreSQL store, with a short lease."""
    url = postgres.create_database("dask_short_lease")
    shared = tmp_path_factory.mktemp("shared-dask-lease") / "data"
    yield from replica_pair(url, shared, executor=dask_cluster.address, lease_s=SHORT_LEASE_S,
                            housekeeping_s=1)


def test_a_replica_killed_while_its_dask_task_runs_loses_the_job_to_the_other(
        dask_short_lease_replicas, dask_cluster):
    """kill -9 of the replica whose Dask client holds a running task.

    The orphaned task may still run to its end on its worker (a worker thread cannot be
    killed), but nobody writes its result; the other replica re-queues the job once the lease
    runs out, runs attempt 2, and that is the one recorded.
    """
    a, b = dask_short_lease_replicas
    with a.client() as ca:
        mesh = upload_id(ca, binary_stl(paper_box(1000)))
        job_id = submit(ca, mesh, **MEDIUM)["id"]
        wait_solving(ca, job_id)
    holder = next(p for p in (a, b) if f"job {job_id} attempt 1 submitted" in p.log_text())
    other = b if holder is a else a
    holder.kill9()
    try:
        with other.client() as co:
            job = wait_job(co, job_id, timeout=120)
            assert job["status"] == "succeeded", job
            assert job["attempts"] == 2, job
            assert job["result"]["fixture"]["form_closure"] is True
            assert f"job {job_id} attempt 2 submitted" in other.log_text()
            mesh_stl = co.get(f"/v1/jobs/{job_id}/contact-mesh.stl")
            assert mesh_stl.status_code == 200
            assert len(mesh_stl.content) == 84 + 50 * job["result"]["frame"]["candidate_count"]
        runs = re.findall(rf"fixture-task completed job={job_id} attempt=(\d+)",
                          dask_cluster.all_worker_logs())
        assert runs.count("2") == 1, runs
    finally:
        holder.start()
