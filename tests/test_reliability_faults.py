"""Faults, each done for real against a live server: a worker over its memory limit, a full
disk and a read-only data directory (a real tmpfs, mounted for the test), a database locked
by another writer, clients hanging up mid-upload, a kill -9 of the server with two tenants'
jobs queued and running, and the retention purge with a short retention.

(The kill -9 of a worker, the time limit and the kill -9 / restart of an unauthenticated
server are in ``test_service_reliability.py``.)
"""

from __future__ import annotations

import hashlib
import os
import sqlite3
import subprocess
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from tests.service_support.api import (
    FAST,
    MEDIUM,
    get_job,
    submit,
    upload,
    upload_id,
    wait_job,
    wait_until,
    wait_working,
)
from tests.service_support.fixtures import server_factory_fixture
from tests.service_support.hostile import BOX_STL, PROBLEM_JSON, half_upload_then_hang_up
from tests.service_support.stl import binary_stl, box_triangles
from tests.service_support.timing import scaled

pytestmark = pytest.mark.server



server = server_factory_fixture()


def leftovers(data_dir: Path) -> list[str]:
    return sorted(p.name for p in (data_dir / "tmp").glob("upload-*"))


def blobs(data_dir: Path) -> list[str]:
    return sorted(p.name for p in (data_dir / "blobs").rglob("*.stl"))


# -- memory ----------------------------------------------------------------------------------

def test_worker_over_its_memory_limit_fails_cleanly_and_is_freed(server):
    # A worker (numpy, scipy, trimesh loaded) peaked near 390 MB of address space on a small
    # job here and near 480 MB at 200,000 candidates; numba's LLVM library (the swap kernel,
    # issue 13) maps 190 MB more. 1,000,000 candidates need far more than 768 MiB.
    limit = 768 * 1024 * 1024
    # By default such a job is refused before it is accepted (its predicted memory is over
    # the worker's limit; tests/test_service_limits.py); with that check off it reaches the
    # worker, whose address-space limit must still stop it.
    svc = server(workers=1, worker_memory_bytes=limit, job_max_memory_bytes=0)
    with svc.client() as c:
        mesh_id = upload_id(c, BOX_STL)
        assert wait_job(c, submit(c, mesh_id, **FAST)["id"])["status"] == "succeeded"
        big = wait_job(c, submit(c, mesh_id, target_candidates=1_000_000, restarts=1,
                                 upper_bound=False)["id"])
        assert big["status"] == "failed", big
        assert big["error"]["type"] == "/problems/out-of-memory", big["error"]
        assert big["error"]["limit_bytes"] == limit
        pid = big["progress"]["worker_pid"]
        wait_until(lambda: not os.path.exists(f"/proc/{pid}"), bool, timeout=30)
        # The slot is free and the next job runs normally.
        after = wait_job(c, submit(c, mesh_id, **FAST, seed=1)["id"])
        assert after["status"] == "succeeded"
        assert after["result"]["fixture"]["form_closure"] is True
    assert "Traceback" not in svc.log_text()


# -- the disk --------------------------------------------------------------------------------

def _mount_tmpfs(mnt: Path, size: str):
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["mount", "-o", "remount,rw", str(mnt)], capture_output=True)
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


@pytest.fixture
def tmpfs(tmp_path):
    """A real 8 MiB tmpfs mounted at ``tmp_path/mnt`` (needs root); unmounted afterwards."""
    yield from _mount_tmpfs(tmp_path / "mnt", "8m")


@pytest.fixture
def tmpfs40(tmp_path):
    """A real 40 MiB tmpfs (room for a finished job and the delete reserve)."""
    yield from _mount_tmpfs(tmp_path / "mnt40", "40m")


def fill(path: Path) -> Path:
    """Write a file until the filesystem is full; returns it."""
    filler = path / "filler"
    with open(filler, "wb", buffering=0) as fh:
        block = b"\0" * 65536
        try:
            while True:
                fh.write(block)
        except OSError:
            pass
        try:
            while True:
                fh.write(b"\0")
        except OSError:
            pass
    return filler


def test_full_disk_at_upload_is_507_and_stores_nothing(server, tmpfs):
    svc = server(tmpfs / "data", workers=1)
    data = svc.data_dir
    with svc.client() as c:
        kept = upload_id(c, BOX_STL)
        filler = fill(tmpfs)
        new = binary_stl(box_triangles((4.0, 2.0, 1.0), 2))
        for how in ("raw", "multipart"):
            response = upload(c, new, how)
            assert response.status_code == 507, response.text
            assert response.headers["content-type"].startswith(PROBLEM_JSON)
            assert response.json()["type"] == "/problems/insufficient-storage"
        assert leftovers(data) == []
        assert blobs(data) == [f"{kept}.stl"]  # no half-written blob
        new_id = hashlib.sha256(new).hexdigest()
        assert c.get(f"/v1/meshes/{new_id}").status_code == 404  # and no row
        assert c.get(f"/v1/meshes/{kept}").status_code == 200  # reads still work
        assert c.get("/healthz").status_code == 200
        filler.unlink()
        assert upload(c, new).status_code == 201  # space again: business as usual
        assert wait_job(c, submit(c, new_id, **FAST)["id"])["status"] == "succeeded"


#: Reserve of the full-disk test (with none, the DELETEs below get 507: SQLite needs room).
RESERVE = 2 * 1024 * 1024


def test_full_disk_is_not_ready_refuses_jobs_and_still_deletes(server, tmpfs40):
    """On a full disk: /readyz 503, submissions 503 with Retry-After, DELETEs still work
    (the reserve file is given up for them), and all is normal once space is back."""
    svc = server(tmpfs40 / "data", workers=1, disk_reserve_bytes=RESERVE)
    reserve = svc.data_dir / "disk-reserve"
    with svc.client() as c:
        kept = upload_id(c, BOX_STL)
        other = upload_id(c, binary_stl(box_triangles((5.0, 2.0, 1.0))))
        done = wait_job(c, submit(c, kept, **FAST)["id"])
        assert done["status"] == "succeeded" and reserve.stat().st_size == RESERVE
        filler = fill(tmpfs40)
        ready = c.get("/readyz")
        assert ready.status_code == 503, ready.text
        assert "storage" in ready.json()["detail"] and int(ready.headers["retry-after"]) > 0
        refused = c.post("/v1/jobs", json={"mesh_id": kept, **FAST})
        assert refused.status_code == 503, refused.text
        assert refused.json()["type"] == "/problems/storage-unavailable"
        assert int(refused.headers["retry-after"]) > 0
        # A tenant can always free space, and what was accepted is still served.
        assert c.get(f"/v1/jobs/{done['id']}").json()["status"] == "succeeded"
        assert c.delete(f"/v1/jobs/{done['id']}").status_code == 204
        assert c.get(f"/v1/jobs/{done['id']}").status_code == 404
        assert c.delete(f"/v1/meshes/{other}").status_code == 204
        assert c.get(f"/v1/meshes/{other}").status_code == 404
        assert c.get("/healthz").status_code == 200
        filler.unlink()
        wait_until(lambda: c.get("/readyz"), lambda r: r.status_code == 200, timeout=60)
        assert reserve.stat().st_size == RESERVE  # made again once there is room
        assert wait_job(c, submit(c, kept, **FAST, seed=5)["id"])["status"] == "succeeded"


def test_full_disk_during_a_job_requeues_it_and_wedges_nothing(server, tmpfs40):
    """The disk fills while a job solves: its files cannot be written, so the attempt is an
    infrastructure failure and the job goes back to the queue (never failed); the
    dispatcher goes on (a cancel is carried out) and the job succeeds once space is back."""
    svc = server(tmpfs40 / "data", workers=1, disk_reserve_bytes=RESERVE)
    with svc.client() as c:
        mesh_id = upload_id(c, BOX_STL)
        job = submit(c, mesh_id, **MEDIUM)
        behind = submit(c, mesh_id, **FAST)
        wait_working(c, job["id"])
        filler = fill(tmpfs40)
        # The attempt ends (its worker slot is free) without failing the job. (The server log
        # is on the full disk too, so the gauge says it, not the log.)
        wait_until(lambda: c.get("/metrics").text,
                   lambda text: "fixture_workers_busy 0" in text, timeout=600)
        assert get_job(c, job["id"])["status"] in ("queued", "running")
        cancelled = c.post(f"/v1/jobs/{behind['id']}:cancel")
        assert cancelled.status_code == 200, cancelled.text
        assert get_job(c, behind["id"])["status"] == "cancelled"
        assert c.get("/healthz").status_code == 200
        filler.unlink()
        done = wait_job(c, job["id"])
        assert done["status"] == "succeeded", done
        assert done["attempts"] >= 2
        assert c.get(f"/v1/jobs/{job['id']}/regions.csv").status_code == 200


def test_read_only_data_dir_is_503_and_recovers(server, tmp_path):
    """The data directory turns read-only under the running service.

    A read-only bind mount of the directory onto itself (``remount,ro,bind``): every file
    opened from now on, the upload temporaries and blobs included, is read-only, while the
    database connections opened before keep working, as with a volume remounted under a
    running process. Unmounting the bind makes it writable again.
    """
    svc = server(tmp_path / "data", workers=1)
    data = svc.data_dir
    with svc.client() as c:
        kept = upload_id(c, BOX_STL)
        done = wait_job(c, submit(c, kept, **FAST)["id"])
        bind = subprocess.run(["mount", "--bind", str(data), str(data)], capture_output=True,
                              text=True)
        if bind.returncode != 0:
            pytest.skip(f"cannot bind-mount here: {bind.stderr.strip()}")
        try:
            subprocess.run(["mount", "-o", "remount,ro,bind", str(data)], check=True)
            new = binary_stl(box_triangles((4.0, 2.0, 1.0), 1))
            for how in ("raw", "multipart"):
                response = upload(c, new, how)
                assert response.status_code == 503, response.text
                assert response.headers["content-type"].startswith(PROBLEM_JSON)
                assert response.json()["type"] == "/problems/storage-unavailable"
                assert response.headers["retry-after"]
            # What was accepted is still served.
            assert c.get(f"/v1/meshes/{kept}/stl").content == BOX_STL
            assert get_job(c, done["id"])["status"] == "succeeded"
            assert c.get("/healthz").status_code == 200
        finally:
            subprocess.run(["umount", str(data)], check=True)
        assert leftovers(data) == [] and blobs(data) == [f"{kept}.stl"]
        assert c.get(f"/v1/meshes/{hashlib.sha256(new).hexdigest()}").status_code == 404
        assert upload(c, new).status_code == 201
        job = wait_job(c, submit(c, kept, **FAST, seed=3)["id"])
        assert job["status"] == "succeeded"


# -- the database ----------------------------------------------------------------------------

def test_locked_database_is_503_then_fine(server):
    svc = server(workers=1, db_busy_timeout_s=0.5)
    with svc.client() as c:
        mesh_id = upload_id(c, BOX_STL)
        other = sqlite3.connect(svc.data_dir / "fixture.sqlite3", isolation_level=None)
        other.execute("BEGIN IMMEDIATE")  # another writer holds the lock
        try:
            response = c.post("/v1/jobs", json={"mesh_id": mesh_id, **FAST})
            assert response.status_code == 503, response.text
            assert response.json()["type"] == "/problems/database-busy"
            assert int(response.headers["retry-after"]) >= 1
            assert c.get(f"/v1/meshes/{mesh_id}").status_code == 200  # WAL reads go on
        finally:
            other.execute("COMMIT")
            other.close()
        assert c.get("/v1/jobs").json()["items"] == []  # the refused submission left nothing
        job = wait_job(c, submit(c, mesh_id, **FAST)["id"])
        assert job["status"] == "succeeded"


def test_concurrent_writers_lose_no_update(server):
    """24 submissions from 8 threads while another process keeps grabbing the write lock.

    Clients retry a 503 with the same Idempotency-Key, as a PLM integration would; in the
    end there is exactly one job per key, every one of them finished, none lost or doubled.
    The first grab is held until a submission has been refused, so that retries surely
    happen however fast or slow the machine is (a submission waits ``db_busy_timeout_s``,
    then gets its 503); the later grabs are short.
    """
    svc = server(workers=2, db_busy_timeout_s=1.0)
    stop = threading.Event()
    holding = threading.Event()
    refused = threading.Event()
    grabs = [0]

    def lock_holder():
        conn = sqlite3.connect(svc.data_dir / "fixture.sqlite3", isolation_level=None,
                               timeout=30)
        conn.execute("BEGIN IMMEDIATE")
        holding.set()
        refused.wait(timeout=120)  # bounded: the test fails below if no 503 ever came
        conn.execute("COMMIT")
        grabs[0] += 1
        while not stop.is_set():
            conn.execute("BEGIN IMMEDIATE")
            time.sleep(0.3)
            conn.execute("COMMIT")
            grabs[0] += 1
            time.sleep(0.05)
        conn.close()

    with svc.client() as c:
        mesh_id = upload_id(c, BOX_STL)
        holder = threading.Thread(target=lock_holder)
        holder.start()
        assert holding.wait(timeout=60), "the lock holder never got the write lock"
        refusals = [0]

        def one(n: int) -> str:
            deadline = time.monotonic() + scaled(120)  # retries while the lock is grabbed
            with svc.client() as own:
                while True:
                    assert time.monotonic() < deadline, f"order-{n}: still 503 after retries"
                    r = own.post("/v1/jobs", json={"mesh_id": mesh_id, **FAST, "seed": n},
                                 headers={"Idempotency-Key": f"order-{n}"})
                    if r.status_code == 202:
                        return r.json()["id"]
                    assert r.status_code == 503, r.text
                    assert r.json()["type"] == "/problems/database-busy"
                    refusals[0] += 1
                    refused.set()
                    time.sleep(0.1)

        try:
            with ThreadPoolExecutor(8) as pool:
                ids = list(pool.map(one, range(24)))
        finally:
            stop.set()
            holder.join()
        assert grabs[0] > 0
        assert refusals[0] >= 1, "no submission was refused with 503: the retry path went untested"
        assert len(set(ids)) == 24
        jobs = [wait_job(c, i) for i in ids]
        assert [j["status"] for j in jobs] == ["succeeded"] * 24
        listed = c.get("/v1/jobs", params={"limit": 100}).json()["items"]
        assert sorted(j["id"] for j in listed) == sorted(ids)
        assert sorted(j["params"]["seed"] for j in jobs) == list(range(24))
    print(f"lock grabs: {grabs[0]}, 503 database-busy answers retried: {refusals[0]}")


# -- the client ------------------------------------------------------------------------------

def test_client_hanging_up_mid_upload_leaves_nothing(server):
    svc = server(workers=1)
    half = len(BOX_STL) // 2
    half_upload_then_hang_up(svc.port, "/v1/meshes", len(BOX_STL), half,
                             body_prefix=BOX_STL[:half])
    boundary = "zzz"
    prefix = (f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="a.stl"'
              f"\r\nContent-Type: model/stl\r\n\r\n").encode() + BOX_STL[:half]
    half_upload_then_hang_up(svc.port, "/v1/meshes", len(prefix) + 100_000, len(prefix),
                             content_type=f"multipart/form-data; boundary={boundary}",
                             body_prefix=prefix)
    half_upload_then_hang_up(svc.port, "/v1/solve", len(prefix) + 100_000, len(prefix),
                             content_type=f"multipart/form-data; boundary={boundary}",
                             body_prefix=prefix)
    half_upload_then_hang_up(svc.port, "/v1/jobs", 5000, 20,
                             content_type="application/json", body_prefix=b'{"mesh_id": "')
    wait_until(lambda: leftovers(svc.data_dir), lambda left: left == [], timeout=30)
    assert blobs(svc.data_dir) == []
    with svc.client() as c:
        assert c.get("/healthz").status_code == 200
        assert c.get("/v1/jobs").json()["items"] == []
        assert upload(c, BOX_STL).status_code == 201  # the same bytes, whole this time
    assert "Traceback" not in svc.log_text()


# -- the server ------------------------------------------------------------------------------

def test_kill9_with_two_tenants_jobs_queued_and_running(server, tmp_path):
    keys = "tenant-one-key,tenant-two-key"
    one, two = {"X-API-Key": "tenant-one-key"}, {"X-API-Key": "tenant-two-key"}
    data_dir = tmp_path / "persistent"
    svc = server(data_dir, workers=1, api_keys=keys)
    with svc.client() as c:
        mesh = c.post("/v1/meshes", content=BOX_STL,
                      headers={**one, "Content-Type": "model/stl"}).json()["id"]
        c.post("/v1/meshes", content=BOX_STL, headers={**two, "Content-Type": "model/stl"})
        running = c.post("/v1/jobs", json={"mesh_id": mesh, **MEDIUM}, headers=one).json()
        queued = [c.post("/v1/jobs", json={"mesh_id": mesh, **FAST, "seed": s},
                         headers=two).json() for s in range(3)]
        wait_until(lambda: c.get(f"/v1/jobs/{running['id']}", headers=one).json(),
                   lambda j: j["status"] == "running" and j["progress"]
                   and j["progress"]["phase"] in ("search", "optimize"))
        pid = c.get(f"/v1/jobs/{running['id']}", headers=one).json()["progress"]["worker_pid"]
    svc.kill9()
    # The orphaned worker notices its parent is gone and exits by itself.
    wait_until(lambda: os.path.exists(f"/proc/{pid}"), lambda alive: not alive, timeout=30)

    svc = server(data_dir, workers=1, api_keys=keys)
    with svc.client() as c:
        def job(j, who):
            return c.get(f"/v1/jobs/{j['id']}", headers=who).json()

        done = wait_until(lambda: job(running, one), lambda j: j["status"] == "succeeded")
        assert done["attempts"] == 2
        for q in queued:
            finished = wait_until(lambda q=q: job(q, two), lambda j: j["status"] == "succeeded")
            assert finished["attempts"] == 1
        # Ownership survived the crash: neither tenant sees the other's jobs.
        assert c.get(f"/v1/jobs/{running['id']}", headers=two).status_code == 404
        assert {j["id"] for j in c.get("/v1/jobs", headers=two).json()["items"]} == \
            {q["id"] for q in queued}


# -- retention -------------------------------------------------------------------------------

def test_retention_purges_old_finished_jobs_and_unreferenced_meshes(server):
    svc = server(workers=1, result_retention_s=3, housekeeping_s=0.5)
    data = svc.data_dir
    with svc.client() as c:
        used = upload_id(c, BOX_STL)
        lonely = upload_id(c, binary_stl(box_triangles((2.0, 2.0, 2.0), 1)))
        finished = wait_job(c, submit(c, used, **FAST)["id"])
        assert finished["status"] == "succeeded"
        assert (data / "jobs" / finished["id"]).is_dir()
        busy_mesh = upload_id(c, binary_stl(box_triangles((5.0, 2.0, 1.0), 1)))
        busy = submit(c, busy_mesh, target_candidates=100_000, restarts=100, upper_bound=False)
        wait_working(c, busy["id"])

        # Gone once older than the retention: the job, its files, both meshes and blobs.
        wait_until(lambda: c.get(f"/v1/jobs/{finished['id']}").status_code,
                   lambda s: s == 404, timeout=60)
        assert not (data / "jobs" / finished["id"]).exists()
        wait_until(lambda: (c.get(f"/v1/meshes/{used}").status_code,
                            c.get(f"/v1/meshes/{lonely}").status_code),
                   lambda s: s == (404, 404), timeout=60)
        assert f"{used}.stl" not in blobs(data) and f"{lonely}.stl" not in blobs(data)
        # A running job and its mesh are kept, however old.
        assert get_job(c, busy["id"])["status"] == "running"
        assert c.get(f"/v1/meshes/{busy_mesh}").status_code == 200
        assert f"{busy_mesh}.stl" in blobs(data)
        assert c.post(f"/v1/jobs/{busy['id']}:cancel").status_code == 200
    assert "retention: purged" in svc.log_text()


# -- time limit ------------------------------------------------------------------------------

def test_time_limit_frees_the_only_worker_for_the_next_job(server):
    svc = server(workers=1, job_time_max_s=30, job_time_default_s=10)
    with svc.client() as c:
        mesh_id = upload_id(c, BOX_STL)
        slow = submit(c, mesh_id, target_candidates=100_000, restarts=100, upper_bound=False,
                      time_limit_s=1.0)
        after = submit(c, mesh_id, **FAST)  # queued behind it on the one worker
        stopped = wait_job(c, slow["id"])
        assert stopped["status"] == "failed"
        assert stopped["error"]["type"] == "/problems/time-limit-exceeded"
        assert "time limit of 1.0 s" in stopped["error"]["detail"]
        pid = stopped["progress"]["worker_pid"]
        wait_until(lambda: os.path.exists(f"/proc/{pid}"), lambda alive: not alive, timeout=30)
        done = wait_job(c, after["id"])
        assert done["status"] == "succeeded" and done["result"]["fixture"]["form_closure"]
