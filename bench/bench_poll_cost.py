"""CPU cost of one ``GET /v1/jobs/{id}`` inside the API process, without the network.

The poll p99 under 50 pollers is set by how long the single event loop needs for a burst of
requests that arrive together, so the cost of one request through the whole ASGI stack
(middleware, routing, the SQLite read, the body) is the figure to keep small. This calls the
app directly with an HTTP scope, after a real start-up (data directory, worker processes) and
one finished job, and reports microseconds per request for a running and a finished job.

Usage: .venv/bin/python bench/bench_poll_cost.py [--requests 5000] [--rounds 5]
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import httpx  # noqa: E402

from service.core.config import Settings  # noqa: E402
from service.main import create_app  # noqa: E402
from tests.service_support.api import FAST, LONG  # noqa: E402
from tests.service_support.stl import paper_box_stl  # noqa: E402


async def _wait(client: httpx.AsyncClient, job_id: str, done) -> dict:
    for _ in range(1200):
        job = (await client.get(f"/v1/jobs/{job_id}")).json()
        if done(job):
            return job
        await asyncio.sleep(0.05)
    raise RuntimeError(f"job {job_id} did not get there: {job}")


async def _cost(app, path: str, n: int, rounds: int) -> list[float]:
    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
             "method": "GET", "scheme": "http", "path": path, "raw_path": path.encode(),
             "query_string": b"", "root_path": "", "headers": [(b"host", b"bench")],
             "client": ("127.0.0.1", 50000), "server": ("127.0.0.1", 8000)}
    statuses = []

    async def receive():
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message):
        if message["type"] == "http.response.start":
            statuses.append(message["status"])

    per_request = []
    for _ in range(rounds):
        statuses.clear()
        t0 = time.perf_counter()
        for _ in range(n):
            await app(dict(scope), receive, send)
        per_request.append((time.perf_counter() - t0) / n)
        assert set(statuses) == {200}, set(statuses)
    return per_request


async def main_async(n: int, rounds: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        app = create_app(Settings(_env_file=None, data_dir=Path(tmp), workers=2,
                                  log_level="warning"))
        async with app.router.lifespan_context(app):
            transport = httpx.ASGITransport(app=app)
            async with httpx.AsyncClient(transport=transport, base_url="http://bench") as c:
                mesh = (await c.post("/v1/meshes", content=paper_box_stl(),
                                     headers={"Content-Type": "model/stl"})).json()
                small = (await c.post("/v1/jobs", json={"mesh_id": mesh["id"], **FAST})).json()
                finished = await _wait(c, small["id"], lambda j: j["status"] == "succeeded")
                long = (await c.post("/v1/jobs", json={"mesh_id": mesh["id"], **LONG})).json()
                await _wait(c, long["id"], lambda j: j["progress"] is not None)
                rows = []
                for label, job in (("running job", long), ("finished job", finished)):
                    costs = await _cost(app, f"/v1/jobs/{job['id']}", n, rounds)
                    size = len((await c.get(f"/v1/jobs/{job['id']}")).content)
                    rows.append((label, size, costs))
                await c.post(f"/v1/jobs/{long['id']}:cancel")
    print(f"\n{n} requests x {rounds} rounds per job, one event loop, no network\n")
    print("| job polled | body bytes | us per GET, median of rounds (min-max) |")
    print("|---|---|---|")
    for label, size, costs in rows:
        us = [c * 1e6 for c in costs]
        print(f"| {label} | {size} | {statistics.median(us):.0f} ({min(us):.0f}-{max(us):.0f}) |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=5000)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)
    asyncio.run(main_async(args.requests, args.rounds))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
