"""Three of issue 11's attacks, re-measured against a real server on loopback (for RELIABILITY.md).

    .venv/bin/python bench/bench_hostile.py [--only NAME ...] [--json OUT]

Each scenario starts its own ``python -m service`` (default settings unless it says
otherwise) on a free 127.0.0.1 port with a fresh data directory, runs a bounded attack, and
stops it. Scenarios:

- ``slow``: 19,000 connections that send nothing or a few header bytes, opened as fast as the
  client can, while one client that connected beforehand polls ``/healthz`` and a second one
  opens a new connection for each ``/healthz``. Reports how many of each answered, the p99,
  and how many of the attack connections the server had closed 30 s later.
- ``tenants``: two keys; A queues 300 quick jobs in a burst, then B submits one. Reports how
  long B's job waited to start, against one job's run time.
- ``uploads``: four concurrent uploads of distinct 983,040-triangle STLs (49 MB each, under
  the default triangle limit); the API process's RSS when idle, at its peak, and after.

The exports of a 25 MB result and pollers against ``/healthz`` are ``bench/bench_exports.py``;
the full disk is ``tests/test_reliability_faults.py`` (a real tmpfs, filled).

Every loop is bounded in count and time; only loopback addresses are used.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.service_support.server import ServiceProcess  # noqa: E402


def _p(values, q):
    return float(np.percentile(values, q)) if len(values) else float("nan")


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _box_stl() -> bytes:
    return trimesh.creation.box((30.0, 20.0, 10.0)).export(file_type="stl")


def _timed_health(get, latencies: list) -> bool:
    """One ``/healthz`` through ``get``; its latency (ms) goes to ``latencies`` if it answered."""
    t = time.perf_counter()
    try:
        ok = get("/healthz").status_code == 200
    except httpx.HTTPError:
        return False
    latencies.append(1000 * (time.perf_counter() - t))
    return ok


def slow(tmp: Path) -> dict:
    """Silent and slow-header connections against /healthz."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
    attack_n = min(19_000, hard - 500)
    svc = ServiceProcess(tmp / "slow", workers=1).start()
    kept = httpx.Client(base_url=svc.base_url, timeout=10)
    kept.get("/healthz")
    socks, refused_connect = [], 0
    kept_ok, kept_lat, fresh_ok, fresh_n, fresh_lat = 0, [], 0, 0, []
    started = time.monotonic()
    for i in range(attack_n):
        try:
            s = socket.socket()
            s.setblocking(False)
            s.connect_ex(("127.0.0.1", svc.port))
            if i % 2:
                try:
                    s.send(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: ")
                except OSError:
                    pass
            socks.append(s)
        except OSError:
            refused_connect += 1
        if i % 500 == 0:
            kept_ok += _timed_health(kept.get, kept_lat)
            fresh_n += 1
            fresh_ok += _timed_health(lambda p: httpx.get(svc.base_url + p, timeout=10),
                                      fresh_lat)
    opened_s = time.monotonic() - started
    # Keep polling for the server's idle timeout (15 s by default) plus margin.
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        kept_ok += _timed_health(kept.get, kept_lat)
        time.sleep(0.5)
    closed = 0
    for s in socks:
        try:
            data = s.recv(4096)
            closed += data == b"" or data.startswith(b"HTTP/1.1 503")
        except BlockingIOError:
            pass
        except OSError:
            closed += 1
        s.close()
    after = httpx.get(svc.base_url + "/healthz", timeout=10).status_code
    kept.close()
    log_500 = svc.log_text().count('"status":500')
    svc.stop()
    resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))
    return {"attack_connections": len(socks), "connect_errors": refused_connect,
            "opened_in_s": round(opened_s, 1),
            "kept_healthz_ok": kept_ok, "kept_healthz_total": len(kept_lat),
            "kept_healthz_p99_ms": round(_p(kept_lat, 99), 1),
            "fresh_healthz_ok": fresh_ok, "fresh_healthz_total": fresh_n,
            "attack_closed_by_server_after_30s": closed, "healthz_after": after,
            "server_500s": log_500}


def tenants(tmp: Path) -> dict:
    """Tenant B's first job behind tenant A's burst of 300."""
    a, b = {"X-API-Key": "bench-tenant-a"}, {"X-API-Key": "bench-tenant-b"}
    svc = ServiceProcess(tmp / "tenants", workers=2,
                         api_keys="bench-tenant-a,bench-tenant-b",
                         tenant_queued_jobs=400).start()
    fast = {"target_candidates": 2000, "restarts": 1, "kicks": 0, "upper_bound": False}
    statuses = {}
    with svc.client() as c:
        stl = _box_stl()
        ma = c.post("/v1/meshes", content=stl, headers={**a, "Content-Type": "model/stl"}).json()["id"]
        mb = c.post("/v1/meshes", content=stl, headers={**b, "Content-Type": "model/stl"}).json()["id"]
        t0 = time.monotonic()
        a_jobs = []
        for _ in range(300):
            r = c.post("/v1/jobs", json={"mesh_id": ma, **fast}, headers=a)
            statuses[r.status_code] = statuses.get(r.status_code, 0) + 1
            if r.status_code == 202:
                a_jobs.append(r.json()["id"])
        burst_s = time.monotonic() - t0
        ready = c.get("/readyz").status_code
        submitted = time.time()
        bj = c.post("/v1/jobs", json={"mesh_id": mb, **fast}, headers=b).json()["id"]
        deadline = time.monotonic() + 300
        job = {}
        while time.monotonic() < deadline:
            job = c.get(f"/v1/jobs/{bj}", headers=b).json()
            if job["status"] in ("succeeded", "failed", "cancelled"):
                break
            time.sleep(0.05)
        # One job's run time: the median of A's finished jobs.
        runs = []
        for jid in a_jobs[:20]:
            j = c.get(f"/v1/jobs/{jid}", headers=a).json()
            if j.get("finished_at") and j.get("started_at"):
                runs.append(_ts(j["finished_at"]) - _ts(j["started_at"]))
        for jid in a_jobs:
            c.post(f"/v1/jobs/{jid}:cancel", headers=a)
    svc.stop()
    wait = _ts(job["started_at"]) - submitted if job.get("started_at") else float("nan")
    return {"a_statuses": statuses, "a_burst_s": round(burst_s, 2), "readyz_during": ready,
            "b_status": job.get("status"), "b_wait_to_start_s": round(wait, 2),
            "one_job_run_s_median": round(float(np.median(runs)), 2) if runs else None}


def _ts(value) -> float:
    from datetime import datetime

    return datetime.fromisoformat(value.replace("Z", "+00:00")).timestamp()


def uploads(tmp: Path) -> dict:
    """Four concurrent uploads of a large STL; the API process's RSS before, at peak, after."""
    import threading

    svc = ServiceProcess(tmp / "uploads", workers=2).start()
    pid = svc.proc.pid
    # Just under the default triangle limit (upload_memory_bytes / 1000 B a triangle).
    mesh = trimesh.creation.icosphere(subdivisions=7, radius=50.0)  # 327,680 triangles
    big = trimesh.util.concatenate([mesh.copy().apply_translation([120.0 * i, 0, 0])
                                    for i in range(3)])
    datas = []
    for i in range(4):  # four distinct files (content-addressed: same bytes would dedupe)
        m = big.copy()
        m.apply_translation([0, 0, 0.001 * i])
        datas.append(m.export(file_type="stl"))
    idle = _rss_mb(pid)
    peak, codes, stop = [idle], [], threading.Event()

    def sample():
        while not stop.is_set():
            peak.append(_rss_mb(pid))
            time.sleep(0.02)

    def send(data):
        r = httpx.post(svc.base_url + "/v1/meshes", content=data, timeout=600,
                       headers={"Content-Type": "model/stl"})
        codes.append(r.status_code)

    sampler = threading.Thread(target=sample)
    sampler.start()
    t = time.monotonic()
    senders = [threading.Thread(target=send, args=(d,)) for d in datas]
    for th in senders:
        th.start()
    for th in senders:
        th.join()
    seconds = time.monotonic() - t
    time.sleep(2)
    stop.set()
    sampler.join()
    after = _rss_mb(pid)
    svc.stop()
    return {"uploads": len(datas), "triangles_each": int(len(big.faces)),
            "bytes_each": len(datas[0]), "codes": sorted(codes), "seconds": round(seconds, 1),
            "api_rss_idle_mb": round(idle, 1), "api_rss_peak_above_idle_mb":
            round(max(peak) - idle, 1), "api_rss_after_above_idle_mb": round(after - idle, 1)}


SCENARIOS = {"slow": slow, "tenants": tenants, "uploads": uploads}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="*", choices=sorted(SCENARIOS), default=list(SCENARIOS))
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as d:
        for name in args.only:
            t = time.monotonic()
            results[name] = SCENARIOS[name](Path(d))
            results[name]["scenario_s"] = round(time.monotonic() - t, 1)
            print(f"## {name}\n```\n{json.dumps(results[name], indent=1)}\n```", flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    main()
