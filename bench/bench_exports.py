"""API-process memory during large downloads, and ``/healthz`` while pollers fetch a large job.

Issue 11, items 1 and 2: a 100,000-candidate, 64-contact job on a 30 x 20 x 10 mm box (a
result of about 25 MB, a regions.csv of some 170 MB). Before this change one
``regions.csv`` download cost the API process 22 s of CPU and 1.4 GB, and eight pollers of
the job pushed ``/healthz`` from 24 ms to 337 ms p50. Now the worker writes every download
and the API serves files, so this records:

- the API process's RSS (``/proc/<pid>/status``, sampled every 10 ms) idle, then while five
  clients download ``regions.csv`` at once and a sixth hangs up after its first megabyte;
  target: peak under 300 MB above idle;
- ``/healthz`` latency (p50, p99, max) alone, while eight clients poll ``GET /v1/jobs/{id}``
  of the job (target p99 50 ms), and while eight clients each download its ``result_url``
  twice.

It starts a real service (``python -m service``, two workers) on a temporary data directory.
Solving the full job takes minutes on a quiet 2-core machine; ``--candidates`` makes it
smaller (the figures then say so).

Usage: .venv/bin/python bench/bench_exports.py [--candidates 100000] [--contacts 64]
       [--polls 40] [--health 200] [--data-dir DIR]

With ``--data-dir`` the solved job is kept, and a second run measures without solving again
("solve_s" is then the time to find it).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import httpx  # noqa: E402

from tests.service_support.api import upload_id, wait_job  # noqa: E402
from tests.service_support.server import ServiceProcess  # noqa: E402
from tests.service_support.stl import binary_stl, box_triangles  # noqa: E402


def rss_bytes(pid: int) -> int:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS")


class RssSampler:
    """Peak RSS of one process over a block, sampled every ``interval`` seconds."""

    def __init__(self, pid: int, interval: float = 0.01):
        self.pid, self.interval = pid, interval
        self.peak = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, rss_bytes(self.pid))
            time.sleep(self.interval)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, rss_bytes(self.pid))


def download(base: str, path: str, stop_after: int | None = None) -> int:
    """Stream ``path`` and count its bytes; hang up after ``stop_after`` bytes if given."""
    got = 0
    with httpx.Client(base_url=base, timeout=600) as c, c.stream("GET", path) as r:
        r.raise_for_status()
        for chunk in r.iter_bytes(1 << 16):
            got += len(chunk)
            if stop_after is not None and got >= stop_after:
                break  # closing the stream closes the connection mid-body
    return got


def health_latencies(base: str, n: int) -> list[float]:
    out = []
    with httpx.Client(base_url=base, timeout=60) as c:
        for _ in range(n):
            t0 = time.perf_counter()
            assert c.get("/healthz").status_code == 200
            out.append(time.perf_counter() - t0)
            time.sleep(0.01)
    return out


def summary_ms(values: list[float]) -> dict:
    values = sorted(values)
    p99 = values[min(len(values) - 1, int(0.99 * len(values)))]
    return {"p50_ms": round(1000 * statistics.median(values), 1),
            "p99_ms": round(1000 * p99, 1), "max_ms": round(1000 * values[-1], 1),
            "n": len(values)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--candidates", type=int, default=100_000)
    parser.add_argument("--contacts", type=int, default=64)
    parser.add_argument("--polls", type=int, default=40, help="polls per poller")
    parser.add_argument("--health", type=int, default=200, help="/healthz requests per phase")
    parser.add_argument("--data-dir", type=Path, default=None,
                        help="keep the service's data here: a rerun with the same job "
                             "parameters finds the job solved (Idempotency-Key)")
    args = parser.parse_args()
    job_params = {"target_candidates": args.candidates, "contacts": args.contacts,
                  "alpha": 0.01, "restarts": 1, "kicks": 0, "upper_bound": False,
                  "time_limit_s": 3600}
    with tempfile.TemporaryDirectory() as tmp:
        data_dir = args.data_dir or Path(tmp) / "data"
        server = ServiceProcess(data_dir, log_level="warning").start()
        try:
            base = server.base_url
            api_pid = server.proc.pid
            with server.client(timeout=600) as c:
                mesh_id = upload_id(c, binary_stl(box_triangles((30.0, 20.0, 10.0))))
                t0 = time.monotonic()
                digest = hashlib.sha256(json.dumps(job_params, sort_keys=True).encode())
                key = {"Idempotency-Key": f"bench-exports-{digest.hexdigest()[:32]}"}
                answer = c.post("/v1/jobs", json={"mesh_id": mesh_id, **job_params},
                                headers=key)
                if answer.status_code == 422 and answer.json()["type"].endswith(
                        "/idempotency-key-reused"):
                    job_id = answer.json()["job_id"]  # solved by an older service version
                else:
                    assert answer.status_code == 202, answer.text
                    job_id = answer.json()["id"]
                job = wait_job(c, job_id, timeout=7200)
                solve_s = time.monotonic() - t0
                assert job["status"] == "succeeded", job["error"]
                csv_path = f"/v1/jobs/{job['id']}/regions.csv"
                csv_bytes = int(c.get(csv_path, headers={"Range": "bytes=0-0"}).headers[
                    "content-range"].split("/")[1])
            time.sleep(1.0)
            idle = rss_bytes(api_pid)
            results: list = []
            with RssSampler(api_pid) as sampler:
                threads = [threading.Thread(target=lambda: results.append(
                    download(base, csv_path))) for _ in range(5)]
                threads.append(threading.Thread(target=lambda: results.append(
                    download(base, csv_path, stop_after=1 << 20))))
                t0 = time.monotonic()
                for t in threads:
                    t.start()
                for t in threads:
                    t.join()
                downloads_s = time.monotonic() - t0
            assert sorted(results)[1:] == [csv_bytes] * 5, results
            time.sleep(1.0)
            after = rss_bytes(api_pid)

            alone = health_latencies(base, args.health)
            poll_errors: list = []

            def poller() -> None:
                try:
                    with httpx.Client(base_url=base, timeout=60) as pc:
                        for _ in range(args.polls):
                            body = pc.get(f"/v1/jobs/{job['id']}").json()
                            assert body["status"] == "succeeded"
                except Exception as exc:
                    poll_errors.append(exc)

            def fetcher() -> None:
                try:
                    for _ in range(2):
                        got = download(base, job["result_url"])
                        assert got == job["result_bytes"], got
                except Exception as exc:
                    poll_errors.append(exc)

            def phase(target) -> list[float]:
                clients = [threading.Thread(target=target) for _ in range(8)]
                for t in clients:
                    t.start()
                latencies = health_latencies(base, args.health)
                for t in clients:
                    t.join()
                assert not poll_errors, poll_errors[:3]
                return latencies

            loaded = phase(poller)
            fetching = phase(fetcher)
        finally:
            server.stop()
    mib = 1 << 20
    report = {
        "job": job_params, "solve_s": round(solve_s, 1),
        "result_bytes": job["result_bytes"], "result_embedded": job["result"] is not None,
        "regions_csv_bytes": csv_bytes,
        "api_rss_idle_mib": round(idle / mib, 1),
        "api_rss_peak_during_5_csv_downloads_mib": round(sampler.peak / mib, 1),
        "api_rss_peak_above_idle_mib": round((sampler.peak - idle) / mib, 1),
        "api_rss_after_mib": round(after / mib, 1),
        "five_downloads_s": round(downloads_s, 1),
        "healthz_alone": summary_ms(alone),
        "healthz_with_8_pollers": summary_ms(loaded),
        "healthz_with_8_clients_downloading_the_result_twice": summary_ms(fetching),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
