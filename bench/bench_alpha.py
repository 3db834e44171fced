"""A new alpha on a finished 20,000-candidate job: server-side and client-side time.

Starts a real service (``python -m service``, one worker, a temporary data folder), uploads a
part, runs one job with ``target_candidates=20000`` (one start, no kicks, no upper limit: the
search is not what is measured), then posts ``--alphas`` distinct alphas to
``POST /v1/jobs/{id}/regions``. For each it records the server's own time (the
``Server-Timing: regions;dur=`` header: reading the stored basis, Algorithm 3, ``area`` and
``max_move``, writing ``regions.csv`` and ``regions.json``; ``regions-cpu`` is the same
thread's CPU time, which a busy machine inflates less) and the client's round trip.
Then the same for the library alone (:func:`fixture_core.regions_for` on a loaded
:class:`fixture_core.RegionBasis`), and the time to re-post a stored alpha.

    .venv/bin/python bench/bench_alpha.py [--mesh PATH] [--alphas 20]

The target (issue 13): at most 100 ms server side.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import fixture_core as fc  # noqa: E402
from tests.service_support.server import ServiceProcess  # noqa: E402


def _stats(ms: list[float]) -> dict:
    ms = sorted(ms)
    return {"median_ms": round(statistics.median(ms), 2),
            "p90_ms": round(ms[int(0.9 * (len(ms) - 1))], 2), "max_ms": round(ms[-1], 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mesh", type=Path, default=None,
                    help="STL to use (default: a 120 x 80 x 40 box)")
    ap.add_argument("--alphas", type=int, default=20)
    ap.add_argument("--candidates", type=int, default=20_000)
    args = ap.parse_args()
    data = (args.mesh.read_bytes() if args.mesh else
            trimesh.creation.box((120.0, 80.0, 40.0)).export(file_type="stl"))
    alphas = [round(float(a), 6) for a in np.linspace(0.05, 0.95, args.alphas)]
    with tempfile.TemporaryDirectory() as tmp:
        server = ServiceProcess(Path(tmp) / "data", workers=1).start()
        try:
            with server.client(timeout=600) as c:
                mesh = c.post("/v1/meshes", content=data,
                              headers={"Content-Type": "application/octet-stream"}).json()
                job = c.post("/v1/jobs", json={
                    "mesh_id": mesh["id"], "target_candidates": args.candidates,
                    "restarts": 1, "kicks": 0, "upper_bound": False, "alpha": 0.75}).json()
                t0 = time.time()
                while job["status"] not in ("succeeded", "failed", "cancelled"):
                    if time.time() - t0 > 600:
                        raise SystemExit("the job did not finish in 600 s")
                    time.sleep(0.2)
                    job = c.get(f"/v1/jobs/{job['id']}").json()
                if job["status"] != "succeeded":
                    raise SystemExit(f"job {job['status']}: {job['error']}")
                result = c.get(f"/v1/jobs/{job['id']}/result").json()
                server_ms, cpu_ms, client_ms, repost_ms = [], [], [], []
                for a in alphas:
                    t = time.perf_counter()
                    r = c.post(f"/v1/jobs/{job['id']}/regions", json={"alpha": a})
                    client_ms.append(1e3 * (time.perf_counter() - t))
                    assert r.status_code == 201, r.text
                    timing = dict(part.strip().split(";dur=")
                                  for part in r.headers["server-timing"].split(","))
                    server_ms.append(float(timing["regions"]))
                    cpu_ms.append(float(timing["regions-cpu"]))
                for a in alphas[:5]:
                    t = time.perf_counter()
                    r = c.post(f"/v1/jobs/{job['id']}/regions", json={"alpha": a})
                    repost_ms.append(1e3 * (time.perf_counter() - t))
                    assert r.status_code == 200
            basis_path = Path(tmp) / "data" / "jobs" / job["id"] / "regions-basis.npz"
            basis_bytes = basis_path.stat().st_size
            basis = fc.RegionBasis.load(basis_path)
            load_ms = []
            for _ in range(5):
                t = time.perf_counter()
                fc.RegionBasis.load(basis_path)
                load_ms.append(1e3 * (time.perf_counter() - t))
            fc.regions_for(basis, 0.5)  # first call fills the basis's cached arrays
            core_ms, core_cpu_ms = [], []
            for a in alphas:
                t, c = time.perf_counter(), time.process_time()
                fc.regions_for(basis, a)
                core_ms.append(1e3 * (time.perf_counter() - t))
                core_cpu_ms.append(1e3 * (time.process_time() - c))
        finally:
            server.stop()
    print(json.dumps({
        "candidates": result["frame"]["candidate_count"],
        "job_seconds": result["stats"]["seconds"]["total"],
        "alphas": len(alphas),
        "server_side (Server-Timing)": _stats(server_ms),
        "server_side_first_alpha_ms (basis read from disk)": round(server_ms[0], 2),
        "server_side_cpu (Server-Timing regions-cpu)": _stats(cpu_ms),
        "client_round_trip": _stats(client_ms),
        "stored_alpha_again": _stats(repost_ms),
        "library_regions_for": _stats(core_ms),
        "library_regions_for_cpu": _stats(core_cpu_ms),
        "basis_load_from_disk": _stats(load_ms),
        "basis_bytes": basis_bytes,
        "cpu_count": os.cpu_count(),
    }, indent=2))


if __name__ == "__main__":
    main()
