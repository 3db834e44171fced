"""Best-known fixture quality per part, from long solves, each value checked with Qhull.

For every shared mesh (../shared/meshes/*.stl, skipped with a message when absent) and the
tests' generated box, bracket and wedge: ``solve`` with many restarts and kicks (default
parameters otherwise: 20,000 target candidates, 7 contacts, no upper limit) for each seed;
the best fixture's quality is recomputed with independent code (scipy's ConvexHull of the 7
reported wrenches, ``tests/independent.py``) and kept only when it agrees with the reported
one. bench/best_known.json keeps, per part, the best value ever recorded (a run only ever
raises it) with its contacts and how it was found; bench/anytime.py reads it and may raise it
too (:func:`record`).

Usage: nice -n 15 .venv/bin/python bench/best_known.py [--restarts 40] [--kicks 1000]
       [--seeds 0,1] [--parts cube_7_8,box]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from parts import ROOT, all_parts, load  # noqa: E402

import fixture_core as fc  # noqa: E402
from tests.independent import fixture_wrenches, hull_quality  # noqa: E402

JSON = ROOT / "bench" / "best_known.json"
#: Reported and Qhull quality must agree to this (wrench units) for a value to be kept.
CHECK_TOL = 1e-8


def read() -> dict:
    return json.loads(JSON.read_text()) if JSON.exists() else {"parts": {}}


def checked(result) -> dict:
    """The entry of a result's best fixture, its quality recomputed by Qhull."""
    d = result.to_dict()
    q_hull = hull_quality(fixture_wrenches(d))
    q = float(d["fixture"]["quality"])
    if not abs(q_hull - q) <= CHECK_TOL:
        raise AssertionError(f"reported quality {q!r} but Qhull says {q_hull!r}")
    return {
        "quality": q_hull,
        "reported_quality": q,
        "candidates": int(d["frame"]["candidate_count"]),
        "contacts": [{k: c[k] for k in ("candidate", "face", "point", "normal")}
                     for c in d["fixture"]["contacts"]],
        "frame": {k: d["frame"][k] for k in ("center_of_mass", "torque_scale")},
    }


def record(name: str, result, how: dict) -> bool:
    """Raise part ``name``'s best-known value to ``result``'s when better; True if raised."""
    entry = checked(result)
    data = read()
    old = data["parts"].get(name)
    if old is not None and old.get("quality") is not None and old["quality"] >= entry["quality"]:
        return False
    entry["found_by"] = how
    entry["recorded"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    data["parts"][name] = entry
    data["check"] = (f"quality = min over facets of -offset of scipy ConvexHull of the 7 "
                     f"reported wrenches (tests/independent.py), equal to the reported "
                     f"quality within {CHECK_TOL}")
    JSON.write_text(json.dumps(data, indent=1) + "\n")
    return True


def markdown() -> str:
    """bench/best_known.json as the BENCHMARKS.md table."""
    rows = ["| part | best known Q (Qhull) | reported Q | found by | candidates |",
            "|---|---|---|---|---|"]
    for name, e in read()["parts"].items():
        if e.get("quality") is None:
            rows.append(f"| {name} | none: {e.get('no_form_closure', '')} | | | |")
            continue
        how = e["found_by"]
        what = ", ".join(f"{k}={v}" for k, v in how.items() if k not in ("solver",))
        rows.append(f"| {name} | {e['quality']:.6f} | {e['reported_quality']:.6f} | {what} | "
                    f"{e['candidates']} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--restarts", type=int, default=40)
    ap.add_argument("--kicks", type=int, default=1000)
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--parts", default="", help="comma-separated names (default: all)")
    ap.add_argument("--extra", default="{}", help="JSON of further solve() arguments")
    ap.add_argument("--markdown", action="store_true", help="print the table for BENCHMARKS.md")
    args = ap.parse_args(argv)
    if args.markdown:
        print(markdown())
        return 0
    parts = all_parts()
    if args.parts:
        parts = {k: v for k, v in parts.items() if k in args.parts.split(",")}
    extra = json.loads(args.extra)
    # The solver this process runs is the one imported now: later commits do not change it.
    commit = os.popen(f"git -C {ROOT} describe --always --dirty").read().strip()
    print(f"load {os.getloadavg()}", flush=True)
    for name, source in parts.items():
        for seed in [int(s) for s in args.seeds.split(",")]:
            t0 = time.perf_counter()
            try:
                r = fc.solve(load(source), restarts=args.restarts, kicks=args.kicks, seed=seed,
                             upper_bound=False, **extra)
            except fc.NoFormClosureError as exc:
                print(f"{name}: no form closure ({exc.kind}); no best-known value", flush=True)
                data = read()
                data["parts"].setdefault(name, {"quality": None, "no_form_closure": str(exc)})
                JSON.write_text(json.dumps(data, indent=1) + "\n")
                break
            dt = time.perf_counter() - t0
            how = {"solver": "solve", "restarts": args.restarts, "kicks": args.kicks,
                   "seed": seed, "seconds": round(dt, 1), **extra, "commit": commit}
            raised = record(name, r, how)
            q = r.fixture.quality
            print(f"{name}: seed {seed} Q={q:.6f} in {dt:.0f} s "
                  f"(candidates {r.frame.candidate_count}){' NEW BEST' if raised else ''} "
                  f"load {os.getloadavg()[0]:.1f}", flush=True)
    table = read()["parts"]
    for name, e in table.items():
        print(f"{name:14s} {e.get('quality')}")
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    raise SystemExit(main())
