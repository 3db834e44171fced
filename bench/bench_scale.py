"""Scale-out benchmark: the local process pool vs a Dask cluster, same work, same run.

Starts, on this machine and on loopback only, a real ``dask scheduler`` and two
single-threaded ``dask worker`` processes (no nanny), a throw-away PostgreSQL server (Debian's
package; left out with a note when unavailable) and three ``python -m service`` processes:
the local pool (``workers=2``, SQLite), Dask on SQLite, and Dask on PostgreSQL. In each round
every configuration runs the same work in turn (only one at a time, so that the machine's
other load hits all alike); the figures are medians over the rounds. Measured for each:

  throughput  solves per minute for the same batch of jobs (default: 20 jobs of the paper's
              3,422-triangle box, 20,000 candidates, 10 restarts, no upper bound, the solver's
              default kicks; about 1.3 s of CPU each here), from the first submission to the last job finished
  overhead    per-job latency of tiny jobs run one at a time (1,000 candidates, 1 restart on
              a 1,000-triangle box, about 0.15 s of solver time): POST -> status succeeded as seen
              by a client polling every 5 ms; the difference between executors is what the
              executor adds per job
  direct      the same batch sent straight to the Dask cluster with ``client.map`` (no
              service, no progress callback): what the cluster itself does with the work
  raw Dask    round trip of ``client.submit(noop, pure=False).result()`` (the scheduler's own
              cost per task, without the service)

Usage: .venv/bin/python bench/bench_scale.py [--jobs 20] [--tiny 20] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fixture_core.shapes import paper_box  # noqa: E402
from tests.service_support.api import submit, upload_id, wait_job  # noqa: E402
from tests.service_support.cluster import (  # noqa: E402
    DaskCluster,
    PostgresServer,
    postgres_unavailable,
)
from tests.service_support.server import ServiceProcess  # noqa: E402
from tests.service_support.stl import binary_stl  # noqa: E402

WORK = {"target_candidates": 20_000, "restarts": 10, "upper_bound": False}
TINY = {"target_candidates": 1000, "restarts": 1, "upper_bound": False}


def _noop(x):
    return x


def measure(proc: ServiceProcess, n_jobs: int, n_tiny: int) -> dict:
    with proc.client() as client:
        big = upload_id(client, binary_stl(paper_box(3422)))
        small = upload_id(client, binary_stl(paper_box(1000)))
        # Warm-up: first imports on every worker.
        for job in [submit(client, small, **TINY)["id"] for _ in range(4)]:
            wait_job(client, job)
        t0 = time.monotonic()
        ids = [submit(client, big, **WORK)["id"] for _ in range(n_jobs)]
        results = [wait_job(client, i, timeout=600) for i in ids]
        wall = time.monotonic() - t0
        assert all(r["status"] == "succeeded" for r in results), results[-1]
        latencies = []
        for _ in range(n_tiny):
            t = time.monotonic()
            job = submit(client, small, **TINY)["id"]
            while client.get(f"/v1/jobs/{job}").json()["status"] != "succeeded":
                time.sleep(0.005)
            latencies.append(time.monotonic() - t)
    return {"per_min": n_jobs / wall * 60, "wall": wall,
            "tiny_p50": statistics.median(latencies),
            "tiny_p90": sorted(latencies)[int(0.9 * (len(latencies) - 1))]}


def _solve_file(path: str, params: dict) -> int:
    import fixture_core as fc

    return len(fc.solve(fc.load_part(path), **params).to_dict())


def direct_dask(cluster: DaskCluster, tmp: Path, n_jobs: int) -> float:
    """Solves per minute of the same batch sent straight to Dask (no service, no progress)."""
    path = tmp / "box.stl"
    path.write_bytes(binary_stl(paper_box(3422)))
    with cluster.client() as client:
        client.gather(client.map(_solve_file, [str(path)] * 2, [TINY] * 2, pure=False))
        t = time.monotonic()
        client.gather(client.map(_solve_file, [str(path)] * n_jobs, [WORK] * n_jobs,
                                 pure=False))
        return n_jobs / (time.monotonic() - t) * 60


def raw_dask(cluster: DaskCluster, n: int = 200) -> float:
    with cluster.client() as client:
        client.submit(_noop, 0, pure=False).result()
        t = time.monotonic()
        for i in range(n):
            client.submit(_noop, i, pure=False).result()
        return (time.monotonic() - t) / n


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--jobs", type=int, default=20, help="jobs per batch")
    parser.add_argument("--tiny", type=int, default=20, help="tiny jobs per round")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    results: dict[str, list[dict]] = {}
    direct: list[float] = []
    procs: dict[str, ServiceProcess] = {}
    with tempfile.TemporaryDirectory(prefix="bench-scale-") as tmp:
        tmp = Path(tmp)
        for sub in ("local", "dask-sqlite", "dask-pg"):
            (tmp / sub).mkdir()
        cluster = DaskCluster(tmp / "dask", n_workers=2).start()
        pg = None
        try:
            procs["local pool, 2 processes, SQLite"] = ServiceProcess(
                tmp / "local" / "data", workers=2, log_level="warning").start()
            procs["Dask, 2 workers x 1 thread, SQLite"] = ServiceProcess(
                tmp / "dask-sqlite" / "data", executor=cluster.address, workers=2,
                log_level="warning").start()
            reason = postgres_unavailable()
            if reason is None:
                pg = PostgresServer().start()
                procs["Dask, 2 workers x 1 thread, PostgreSQL"] = ServiceProcess(
                    tmp / "dask-pg" / "data", executor=cluster.address, workers=2,
                    database_url=pg.create_database("bench"), log_level="warning").start()
            else:
                print(f"PostgreSQL skipped: {reason}")
            raw = raw_dask(cluster)
            # Rounds, each running every configuration once in turn, so that a change in
            # the machine's other load hits all of them alike (only one runs at a time).
            for _ in range(args.rounds):
                for name, proc in procs.items():
                    results.setdefault(name, []).append(measure(proc, args.jobs, args.tiny))
                direct.append(direct_dask(cluster, tmp, args.jobs))
        finally:
            for proc in procs.values():
                proc.stop()
            cluster.stop()
            if pg is not None:
                pg.stop()
    med = statistics.median
    print(f"# {platform.node()}: {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"httpx {httpx.__version__}; {args.rounds} rounds, medians (min-max)")
    print(f"# work per round: {args.jobs} jobs of {WORK} on the 3,422-triangle box; "
          f"{args.tiny} tiny jobs {TINY} on a 1,000-triangle box, one at a time")
    print("| executor, store | solves / min | tiny job POST -> succeeded, p50 |")
    print("|---|---|---|")
    for name, rs in results.items():
        rates = [r["per_min"] for r in rs]
        tiny = [r["tiny_p50"] * 1e3 for r in rs]
        print(f"| {name} | {med(rates):.1f} ({min(rates):.1f}-{max(rates):.1f}) | "
              f"{med(tiny):.0f} ms ({min(tiny):.0f}-{max(tiny):.0f}) |")
    print(f"| the same batch straight to Dask (client.map, no service) | {med(direct):.1f} "
          f"({min(direct):.1f}-{max(direct):.1f}) | |")
    print(f"| raw Dask round trip, submit(noop, pure=False).result(), 200 tasks | | "
          f"{raw * 1e3:.1f} ms |")


if __name__ == "__main__":
    main()
