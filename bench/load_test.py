"""Bounded load test of the HTTP service on loopback: uploads, job submissions and pollers.

    .venv/bin/python bench/load_test.py [--clients 100] [--duration 30] [--workers 2]

Starts ``python -m service`` on a free 127.0.0.1 port with a fresh data directory and four
API keys (or uses ``--url`` and ``--key``), then runs ``--clients`` concurrent asyncio
clients (httpx) for ``--duration`` seconds (at most 60). Each client, as one of the four
tenants, loops: upload a small STL (a new one in one cycle out of three, else one it
uploaded before), submit a quick job on it, poll the job until it ends (every 0.25 s,
honouring nothing faster), and now and then list its jobs. After the load phase no new
work starts; the accepted jobs are awaited (at most ``--drain`` seconds) and every one must
have succeeded with ``form_closure`` true and ``quality`` > 0.

Prints p50/p99 latency (as the clients saw it, and the service's own ``duration_ms`` from its
access log) and status counts per endpoint, the 5xx and transport-error totals
and the job check, as a Markdown table (for RELIABILITY.md) and as JSON (``--json``).
Exit status 1 when there was any 5xx, transport error or bad job.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

import httpx
import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
JOB = {"target_candidates": 1000, "restarts": 1, "upper_bound": False}
MAX_DURATION_S = 60.0


def box_stl(rng: random.Random) -> bytes:
    """A small box with random extents (12 triangles): new bytes, hence a new mesh."""
    extents = [round(rng.uniform(0.5, 5.0), 6) for _ in range(3)]
    return trimesh.creation.box(extents).export(file_type="stl")


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start_server(data_dir: Path, workers: int, keys: list[str]) -> tuple[subprocess.Popen, str]:
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("FIXTURE_")}
    env.update(FIXTURE_DATA_DIR=str(data_dir), FIXTURE_HOST="127.0.0.1",
               FIXTURE_PORT=str(port), FIXTURE_WORKERS=str(workers),
               FIXTURE_API_KEYS=",".join(keys), FIXTURE_LOG_LEVEL="info",
               FIXTURE_QUEUE_LIMIT="100000")
    log = open(data_dir.parent / "server.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "service"], cwd=REPO, env=env,
                            stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError((data_dir.parent / "server.log").read_text())
        try:
            if httpx.get(url + "/healthz", timeout=2).status_code == 200:
                return proc, url
        except httpx.TransportError:
            pass
        time.sleep(0.1)
    proc.kill()
    raise RuntimeError("the service did not start")


class Stats:
    def __init__(self):
        self.latency: dict[str, list[float]] = defaultdict(list)
        self.status: dict[str, Counter] = defaultdict(Counter)
        self.transport_errors: Counter = Counter()

    async def call(self, label: str, coro):
        started = time.perf_counter()
        try:
            response = await coro
        except httpx.TransportError as exc:
            self.transport_errors[f"{label}: {type(exc).__name__}"] += 1
            return None
        self.latency[label].append(time.perf_counter() - started)
        self.status[label][response.status_code] += 1
        return response


async def client_loop(n: int, url: str, key: str, stop_at: float, stats: Stats,
                      accepted: list, poll_s: float) -> None:
    rng = random.Random(n)
    headers = {"X-API-Key": key}
    mine: list[str] = []
    async with httpx.AsyncClient(base_url=url, headers=headers, timeout=60) as http:
        cycle = 0
        while time.monotonic() < stop_at:
            cycle += 1
            if not mine or cycle % 3 == 1:
                response = await stats.call("POST /v1/meshes", http.post(
                    "/v1/meshes", content=box_stl(rng), headers={"Content-Type": "model/stl"}))
                if response is None or response.status_code not in (200, 201):
                    await asyncio.sleep(0.5)
                    continue
                mine.append(response.json()["id"])
            mesh_id = rng.choice(mine)
            if time.monotonic() >= stop_at:
                break
            response = await stats.call("POST /v1/jobs", http.post(
                "/v1/jobs", json={"mesh_id": mesh_id, **JOB, "seed": rng.randrange(1000)}))
            if response is None or response.status_code != 202:
                await asyncio.sleep(0.5)
                continue
            job_id = response.json()["id"]
            accepted.append((key, job_id))
            while time.monotonic() < stop_at:
                await asyncio.sleep(poll_s)
                response = await stats.call("GET /v1/jobs/{id}", http.get(f"/v1/jobs/{job_id}"))
                if response is not None and response.status_code == 200 and \
                        response.json()["status"] in ("succeeded", "failed", "cancelled"):
                    break
            if cycle % 5 == 0:
                await stats.call("GET /v1/jobs", http.get("/v1/jobs", params={"limit": 20}))


async def drain(url: str, accepted: list, deadline_s: float) -> dict:
    """Wait for every accepted job to end and check its result."""
    outcome: Counter = Counter()
    bad: list = []
    deadline = time.monotonic() + deadline_s
    pending = list(accepted)
    async with httpx.AsyncClient(base_url=url, timeout=60) as http:
        while pending and time.monotonic() < deadline:
            still = []
            for key, job_id in pending:
                response = await http.get(f"/v1/jobs/{job_id}", headers={"X-API-Key": key})
                job = response.json()
                if job["status"] in ("queued", "running"):
                    still.append((key, job_id))
                    continue
                outcome[job["status"]] += 1
                fixture = (job.get("result") or {}).get("fixture") or {}
                if job["status"] != "succeeded" or fixture.get("form_closure") is not True \
                        or not fixture.get("quality", 0) > 0:
                    bad.append({"id": job_id, "status": job["status"], "error": job["error"]})
            pending = still
            if pending:
                await asyncio.sleep(0.5)
    outcome["unfinished"] = len(pending)
    return {"outcome": dict(outcome), "bad": bad[:10], "bad_count": len(bad) + len(pending)}


def _label(method: str, path: str) -> str:
    parts = path.split("/")
    if len(parts) == 4 and parts[1] == "v1" and parts[2] == "jobs":
        return f"{method} /v1/jobs/{{id}}"
    return f"{method} {path}"


def server_latencies(log_path: Path, since: float) -> dict:
    """p50/p99 of the service's own access-log durations (``duration_ms``) per endpoint.

    These exclude the load generator's own queueing: on two shared cores the asyncio clients
    compete with the service for CPU, so client-side figures include that wait.
    """
    durations: dict[str, list[float]] = defaultdict(list)
    try:
        lines = log_path.read_text(errors="replace").splitlines()
    except FileNotFoundError:
        return {}
    for line in lines:
        if not line.startswith("{"):
            continue
        record = json.loads(line)
        if record.get("logger") != "service.access" or "duration_ms" not in record:
            continue
        durations[_label(record["method"], record["path"])].append(record["duration_ms"] / 1000)
    return {label: {"server_p50_ms": round(percentile(d, 50), 1),
                    "server_p99_ms": round(percentile(d, 99), 1)}
            for label, d in durations.items()}


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values) * 1000, q)) if values else float("nan")


async def run(args) -> dict:
    keys = [f"load-tenant-{i}-key" for i in range(4)] if args.url is None else [args.key]
    proc = None
    tmp = None
    url = args.url
    if url is None:
        tmp = tempfile.TemporaryDirectory(prefix="fixture-load-")
        proc, url = start_server(Path(tmp.name) / "data", args.workers, keys)
    try:
        stats, accepted = Stats(), []
        started = time.monotonic()
        stop_at = started + args.duration
        await asyncio.gather(*(client_loop(n, url, keys[n % len(keys)], stop_at, stats,
                                           accepted, args.poll)
                               for n in range(args.clients)))
        load_s = time.monotonic() - started
        check = await drain(url, accepted, args.drain)
        total_s = time.monotonic() - started
    finally:
        if proc is not None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
        server_side = {}
        if tmp is not None:
            server_side = server_latencies(Path(tmp.name) / "server.log", started)
            tmp.cleanup()
    endpoints = {}
    for label in sorted(stats.latency):
        lat = stats.latency[label]
        endpoints[label] = {
            "requests": len(lat), "p50_ms": round(percentile(lat, 50), 1),
            "p99_ms": round(percentile(lat, 99), 1), "max_ms": round(max(lat) * 1000, 1),
            "status": dict(sorted(stats.status[label].items())),
        }
    for label, e in server_side.items():
        if label in endpoints:
            endpoints[label].update(e)
    fivexx = sum(n for c in stats.status.values() for s, n in c.items() if s >= 500)
    return {
        "clients": args.clients, "duration_s": args.duration, "workers": args.workers,
        "load_phase_s": round(load_s, 1), "total_s": round(total_s, 1),
        "endpoints": endpoints, "5xx": fivexx,
        "transport_errors": dict(stats.transport_errors),
        "jobs_accepted": len(accepted), "jobs": check,
    }


def markdown(report: dict) -> str:
    lines = [f"{report['clients']} clients, {report['duration_s']:g} s of load "
             f"(load phase {report['load_phase_s']} s, with drain {report['total_s']} s), "
             f"{report['workers']} workers",
             "", "| endpoint | requests | client p50 ms | client p99 ms | server p50 ms | "
                 "server p99 ms | statuses |",
             "|---|---|---|---|---|---|---|"]
    for label, e in report["endpoints"].items():
        statuses = ", ".join(f"{s}: {n}" for s, n in e["status"].items())
        lines.append(f"| `{label}` | {e['requests']} | {e['p50_ms']} | {e['p99_ms']} | "
                     f"{e.get('server_p50_ms', '-')} | {e.get('server_p99_ms', '-')} | "
                     f"{statuses} |")
    jobs = report["jobs"]
    lines += ["", f"5xx: {report['5xx']}; transport errors: "
                  f"{sum(report['transport_errors'].values())} {report['transport_errors'] or ''}",
              f"jobs accepted: {report['jobs_accepted']}; final states: {jobs['outcome']}; "
              f"not succeeded with form_closure and quality > 0: {jobs['bad_count']}"]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clients", type=int, default=100)
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    parser.add_argument("--poll", type=float, default=0.25, help="seconds between polls")
    parser.add_argument("--drain", type=float, default=60.0,
                        help="longest wait for the accepted jobs after the load phase")
    parser.add_argument("--url", help="use a running service (loopback only)")
    parser.add_argument("--key", default="", help="API key for --url")
    parser.add_argument("--json", type=Path, help="also write the report as JSON here")
    args = parser.parse_args()
    if not 1 <= args.clients <= 1000:
        parser.error("--clients must be in 1..1000")
    if not 0 < args.duration <= MAX_DURATION_S:
        parser.error(f"--duration must be in (0, {MAX_DURATION_S:g}]")
    if args.url is not None and not args.url.startswith(("http://127.0.0.1", "http://[::1]",
                                                         "http://localhost")):
        parser.error("--url must be a loopback address")
    report = asyncio.run(run(args))
    print(markdown(report))
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))
    ok = report["5xx"] == 0 and not report["transport_errors"] and report["jobs"]["bad_count"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
