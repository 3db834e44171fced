"""Seconds per phase of a default ``solve(part)`` (stats["seconds"]), per shared mesh.

Phases: load, contact_set, feasibility, search, optimize, diagnose, regions, upper_bound and
the total, the median of ``--runs`` runs each, with the quality reached and the number of
candidates. ``--json`` writes the table for BENCHMARKS.md's before/after comparison.

Usage: OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/phases.py [--runs 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from parts import all_parts, load  # noqa: E402

import fixture_core as fc  # noqa: E402

PHASES = ("load", "contact_set", "feasibility", "search", "optimize", "diagnose", "regions",
          "upper_bound", "total")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--parts", default="")
    ap.add_argument("--json", default="")
    args = ap.parse_args(argv)
    parts = all_parts()
    if args.parts:
        parts = {k: v for k, v in parts.items() if k in args.parts.split(",")}
    print(f"load average {os.getloadavg()}")
    print(f"{'part':13s} {'cand':>6s} " + " ".join(f"{p[:8]:>8s}" for p in PHASES) + "  quality")
    table = {}
    for name, src in parts.items():
        source = load(src)
        rows, qs = [], []
        for _ in range(args.runs):
            r = fc.solve(source)
            rows.append(r.stats["seconds"])
            qs.append(r.quality)
        med = {p: statistics.median(s.get(p, 0.0) for s in rows) for p in PHASES}
        table[name] = {"candidates": r.frame.candidate_count, "seconds": med,
                       "quality": statistics.median(qs)}
        print(f"{name:13s} {r.frame.candidate_count:6d} "
              + " ".join(f"{med[p]:8.3f}" for p in PHASES) + f"  {statistics.median(qs):.4f}",
              flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"load": os.getloadavg(), "parts": table},
                                              indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
