"""Benchmarks of the HTTP service (results go to BENCHMARKS.md; never timed assertions in tests).

Starts a real ``python -m service`` (2 workers, temporary data directory) on a loopback port
and measures, on the paper's 3,422-triangle box:

  latency     submit-to-start with idle workers: server side (``created_at`` -> ``started_at``,
              the queue and dispatcher), and client side (POST sent -> the worker's first
              progress visible through GET, which adds the fork, the worker's first message
              and the polling granularity of 2 ms)
  polling     ``GET /v1/jobs/{id}`` latency under 50 concurrent pollers while both workers
              solve: paced (each poller 10 requests/s) and closed-loop (no pause)
  throughput  solves per minute with 2 workers: default parameters, and without the upper
              bound (which dominates the default solve on this part)

Client and server share the machine's cores, so the figures include the client's own load.
Every phase is bounded and the script stops by itself.

Usage: .venv/bin/python bench/bench_service.py [--latency-jobs 50] [--poll-seconds 10]
       [--throughput-jobs 24] [--fast-jobs 48]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import platform
import random
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.service_support.api import FAST, LONG, wait_job, wait_until  # noqa: E402
from tests.service_support.server import ServiceProcess  # noqa: E402
from tests.service_support.stl import paper_box_stl  # noqa: E402

POLLERS = 50


def ts(text: str) -> float:
    return datetime.fromisoformat(text.replace("Z", "+00:00")).timestamp()


def pct(values, q) -> float:
    return float(np.percentile(np.asarray(values), q))


def ms(values) -> str:
    return f"{pct(values, 50) * 1e3:.1f} ms / {pct(values, 99) * 1e3:.1f} ms"


def bench_latency(c: httpx.Client, mesh_id: str, n: int) -> dict:
    server, client, post = [], [], []
    for i in range(n):
        t0 = time.perf_counter()
        response = c.post("/v1/jobs", json={"mesh_id": mesh_id, **FAST, "seed": i})
        post.append(time.perf_counter() - t0)
        job_id = response.json()["id"]
        job = wait_until(lambda: c.get(f"/v1/jobs/{job_id}").json(),  # noqa: B023
                         lambda j: j["progress"] is not None or j["status"] != "queued",
                         timeout=60, interval=0.002)
        client.append(time.perf_counter() - t0)
        job = wait_job(c, job_id)
        assert job["status"] == "succeeded", job
        server.append(ts(job["started_at"]) - ts(job["created_at"]))
    return {"server": server, "client": client, "post": post}


async def _poller(port: int, path: str, deadline: float, interval: float,
                  latencies: list[float]) -> None:
    """One keep-alive connection issuing GETs; paced pollers start at a random phase.

    A minimal HTTP/1.1 client on asyncio streams: httpx's async client costs more CPU per
    request than the server does, and client and server share the same two cores.
    """
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    request = f"GET {path} HTTP/1.1\r\nHost: bench\r\n\r\n".encode()
    if interval:
        await asyncio.sleep(random.uniform(0, interval))
    try:
        while time.perf_counter() < deadline:
            t0 = time.perf_counter()
            writer.write(request)
            await writer.drain()
            head = await reader.readuntil(b"\r\n\r\n")
            status = int(head.split(b" ", 2)[1])
            length = next(int(line.split(b":", 1)[1]) for line in head.split(b"\r\n")
                          if line.lower().startswith(b"content-length:"))
            await reader.readexactly(length)
            elapsed = time.perf_counter() - t0
            assert status == 200, head
            latencies.append(elapsed)
            if interval:
                await asyncio.sleep(max(0.0, interval - elapsed))
    finally:
        writer.close()


async def _pollers(port: int, paths: list[str], seconds: float, interval: float):
    latencies: list[float] = []
    start = time.perf_counter()
    deadline = start + seconds
    await asyncio.gather(*(_poller(port, paths[k % len(paths)], deadline, interval, latencies)
                           for k in range(POLLERS)))
    return latencies, len(latencies) / (time.perf_counter() - start)


def bench_polling(svc: ServiceProcess, c: httpx.Client, mesh_id: str, finished_id: str,
                  seconds: float) -> dict:
    # Keep both workers solving, as in production; poll running jobs and a finished one.
    busy = [c.post("/v1/jobs", json={"mesh_id": mesh_id, **LONG, "seed": s}).json()["id"]
            for s in range(2)]
    for job_id in busy:
        wait_until(lambda: c.get(f"/v1/jobs/{job_id}").json(),  # noqa: B023
                   lambda j: j["status"] == "running", timeout=60)
    urls = [f"/v1/jobs/{busy[0]}", f"/v1/jobs/{busy[1]}", f"/v1/jobs/{finished_id}"]
    out = {}
    for name, interval in (("paced", 0.1), ("closed", 0.0)):
        out[name] = asyncio.run(_pollers(svc.port, urls, seconds, interval))
    for job_id in busy:
        c.post(f"/v1/jobs/{job_id}:cancel")
    return out


def bench_throughput(c: httpx.Client, mesh_id: str, n: int, params: dict) -> dict:
    ids = [c.post("/v1/jobs", json={"mesh_id": mesh_id, **params, "seed": s}).json()["id"]
           for s in range(n)]
    jobs = [wait_job(c, job_id, timeout=3600) for job_id in ids]
    assert all(j["status"] == "succeeded" for j in jobs), [j["error"] for j in jobs]
    wall = max(ts(j["finished_at"]) for j in jobs) - min(ts(j["created_at"]) for j in jobs)
    solve = [ts(j["finished_at"]) - ts(j["started_at"]) for j in jobs]
    return {"n": n, "wall": wall, "per_min": n / wall * 60, "solve_median": float(np.median(solve))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--latency-jobs", type=int, default=50)
    ap.add_argument("--poll-seconds", type=float, default=10.0)
    ap.add_argument("--throughput-jobs", type=int, default=24)
    ap.add_argument("--fast-jobs", type=int, default=48)
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        svc = ServiceProcess(Path(tmp) / "data", workers=2, log_level="warning").start()
        try:
            with svc.client() as c:
                mesh = c.post("/v1/meshes", content=paper_box_stl(),
                              headers={"Content-Type": "model/stl"}).json()
                assert mesh["triangles"] == 3422, mesh
                # Warm-up: the first job starts the forkserver (imports numpy, scipy, ...).
                wait_job(c, c.post("/v1/jobs", json={"mesh_id": mesh["id"], **FAST}).json()["id"])
                lat = bench_latency(c, mesh["id"], args.latency_jobs)
                finished = c.get("/v1/jobs", params={"status": "succeeded", "limit": 1}).json()
                polls = bench_polling(svc, c, mesh["id"], finished["items"][0]["id"],
                                      args.poll_seconds)
                default = bench_throughput(c, mesh["id"], args.throughput_jobs, {})
                fast = bench_throughput(c, mesh["id"], args.fast_jobs, {"upper_bound": False})
        finally:
            svc.stop()

    print(f"\nMachine: {platform.platform()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}; service with 2 workers (forkserver), loopback; "
          f"client in the same machine.\n")
    print("| measurement | p50 / p99 or rate |")
    print("|---|---|")
    print(f"| submit -> start, server side (created_at -> started_at), idle workers, "
          f"{args.latency_jobs} jobs | {ms(lat['server'])} |")
    print(f"| submit -> worker running, client side (POST sent -> first progress seen), "
          f"{args.latency_jobs} jobs | {ms(lat['client'])} |")
    print(f"| POST /v1/jobs round trip | {ms(lat['post'])} |")
    for name, label in (("paced", "50 pollers x 10 req/s each"),
                        ("closed", "50 pollers, closed loop")):
        values, rate = polls[name]
        print(f"| GET /v1/jobs/{{id}}, {label}, both workers solving "
              f"({len(values)} requests, {rate:.0f} req/s) | {ms(values)} |")
    for row, label in ((default, "default parameters (restarts=5, 20,000 candidates, upper "
                                 "bound)"),
                       (fast, "upper_bound=false, otherwise default")):
        print(f"| solves per minute, 3,422-triangle box, 2 workers, {label}; {row['n']} jobs, "
              f"median solve {row['solve_median']:.2f} s | {row['per_min']:.1f} / min |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
