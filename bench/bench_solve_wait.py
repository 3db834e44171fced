"""How soon ``/v1/solve?wait=`` answers after its job ends (the job's ``finished_at``).

One command, against a service it starts on a free loopback port with a fresh data folder:

    .venv/bin/python bench/bench_solve_wait.py [runs]

Each run uploads a small box and solves it with ``?wait=60``; the delay is the time the
answer arrived minus the job's ``finished_at`` (one machine, one clock). Before the end
event, the handler re-read the job every 100 ms, so the delay was up to 100 ms plus the
request's own cost.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.service_support.server import ServiceProcess  # noqa: E402
from tests.service_support.stl import binary_stl, box_triangles  # noqa: E402


def main(runs: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        proc = ServiceProcess(Path(tmp) / "data", workers=1, log_level="warning").start()
        try:
            delays = []
            with httpx.Client(base_url=proc.base_url, timeout=120) as c:
                for k in range(runs):
                    data = binary_stl(box_triangles((3.0 + 0.01 * k, 1.0, 2.0), 1))
                    r = c.post("/v1/solve", params={"wait": 60},
                               files={"file": ("p.stl", data, "model/stl")},
                               data={"params": json.dumps({"target_candidates": 1000,
                                                           "restarts": 1, "kicks": 0,
                                                           "upper_bound": False})})
                    arrived = time.time()
                    job = r.json()
                    assert r.status_code == 200 and job["status"] == "succeeded", r.text[:300]
                    finished = datetime.fromisoformat(
                        job["finished_at"].replace("Z", "+00:00")).timestamp()
                    delays.append(1000 * (arrived - finished))
            print(f"runs {runs}: answer after finished_at, ms: median "
                  f"{statistics.median(delays):.1f}, max {max(delays):.1f}, "
                  f"min {min(delays):.1f}")
        finally:
            proc.stop()


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 10)
