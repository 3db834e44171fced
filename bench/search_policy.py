"""Equal-time comparison of the anytime search's choices (fixture_core.anytime constants).

Each variant sets module constants of :mod:`fixture_core.anytime` (PATIENCE, SAMPLE,
KICK, NEAR, and SEEDING: "mixed" = random subsets on even starts and Algorithm 1 on odd ones,
"paper" = Algorithm 1 on every start) and solves each part with the same ``time_budget_s``
and seeds; variants alternate seed by seed, so that they share the machine's load. Prints
the median and worst ratio to the best known value (bench/best_known.json) per variant.
Before the clock, one small solve (``parts.warm``) loads numba and the compiled kernels, as a
service worker has them loaded before its first job (else the process's first solve, always
the first variant's, pays about 0.5 s of its budget for the import).

Usage: OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/search_policy.py [--budget 1]
       [--seeds 0,1,2,3] [--parts cube_7_8,adis16480,cast_manifold]
"""

from __future__ import annotations

import argparse
import importlib
import os
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import best_known  # noqa: E402
from parts import all_parts, load, warm  # noqa: E402

import fixture_core as fc  # noqa: E402
from fixture_core import anytime  # noqa: E402

VARIANTS = {
    "default": {},
    "round1": {"KICK": 2, "PATIENCE": 12, "KICK_BATCH": 1},  # the defaults before round 2
    "round1-batched": {"KICK": 2, "PATIENCE": 12},
    "no-restart": {"PATIENCE": 10**9},
    "patience4": {"PATIENCE": 4},
    "no-sample": {"SAMPLE": 10**9},
    "sample2000": {"SAMPLE": 2000},
    "kick3": {"KICK": 3},
    "paper-seeds": {"SEEDING": "paper"},
    "near0": {"NEAR": 0.0},
    "near5": {"NEAR": 0.05},
    "subsets500": {"SUBSETS": 500},
    "restarts1": {"restarts": 1},
    "restarts2": {"restarts": 2},
    "restarts5": {"restarts": 5},
    "restarts8": {"restarts": 8},
    "patience25": {"PATIENCE": 25},
    "kick1": {"KICK": 1},
    "kick23": {"KICK_SIZES": (2, 3)},
    "kick123": {"KICK_SIZES": (1, 2, 3)},
    "bias50": {"KICK_BIAS": 0.5},
    "bias100": {"KICK_BIAS": 1.0},
    "sample8000": {"SAMPLE": 8000},
    "kick1-s8000": {"KICK": 1, "SAMPLE": 8000},
    "kick1-walk3": {"KICK": 1, "WALK": 0.03},
    "kick1-p6": {"KICK": 1, "PATIENCE": 6},
    "kick1-p25": {"KICK": 1, "PATIENCE": 25},
    "kick1-p50": {"KICK": 1, "PATIENCE": 50},
    "kick12": {"KICK_SIZES": (1, 2)},
    "kick1-bias": {"KICK": 1, "KICK_BIAS": 1.0},
    "pick-best": {"KICK_PICK": "best"},
    "batch1": {"KICK_BATCH": 1},
    "kick1-best": {"KICK": 1, "KICK_PICK": "best"},
    "kick3-best": {"KICK": 3, "KICK_PICK": "best"},
    "walk0": {"WALK": 1e-12},
    "walk1": {"WALK": 0.01},
    "walk3": {"WALK": 0.03},
    # Round 3 (h13-search): the climbs and kick draws in compiled code, or in Python as before.
    "round2": {"optimize.COMPILED_CLIMB": False, "COMPILED_KICK": False,
               "COMPILED_SEED": False},
    "numpy-seed": {"COMPILED_SEED": False},
    "seed-once": {"SEEDING": "once"},
    "round3a": {"START_FIRST": False, "FINE_FIRST": False},  # before the first-improvement starts
    "start-first": {"START_FIRST": True},
    "fine-first": {"FINE_FIRST": True},
    "all-first": {"START_FIRST": True, "FINE_FIRST": True},
    "all-first-once": {"START_FIRST": True, "FINE_FIRST": True, "SEEDING": "once"},
    "climb-only": {"COMPILED_KICK": False},
    "late25": {"LATE": 0.25},
    "late50": {"LATE": 0.5},
    "p50": {"PATIENCE": 50},
    "p25": {"PATIENCE": 25},  # round 3's default before patience 50
    "p100": {"PATIENCE": 100},
    "late25-p50": {"LATE": 0.25, "PATIENCE": 50},
    "s2000": {"SAMPLE": 2000},
    "s8000": {"SAMPLE": 8000},
    "s16000": {"SAMPLE": 16000},
    "s8000-p50": {"SAMPLE": 8000, "PATIENCE": 50},
    "s6000-p50": {"SAMPLE": 6000, "PATIENCE": 50},
    # Round 4 (h13-search2): the kicks climb on a wrench-space-distinct sample (relinking,
    # near kicks and tabu were tried at commit 37eeb3e,
    # DISTINCT_SHARE (mixed samples) at e8045da: BENCHMARKS.md, round 4).
    "random-sample": {"DISTINCT": False},  # round 3's default
    # Round 5 (h13-quality): the variable-depth move (CHAIN, off); new draws of the distinct
    # sample's cells (RESAMPLE, at commit 69d49d0) and kick floors (KICK_FLOOR, at a8b648c)
    # were tried and removed (BENCHMARKS.md "Search policy, round 5").
    "chain0": {"CHAIN": 0},
    "confirm-all": {"CONFIRM_ALL": True},
    "chain2": {"CHAIN": 2},
    "chain3": {"CHAIN": 3},
    "chain4": {"CHAIN": 4},
}
#: Variant keys that are solve() arguments rather than module constants.
SOLVE_ARGS = ("restarts", "kicks")


def _target(key: str):
    """``(module, name)`` of a variant's key: ``NAME`` in fixture_core.anytime, or
    ``module.NAME`` in that module of fixture_core (``optimize.COMPILED_CLIMB``)."""
    if "." in key:
        mod, name = key.split(".", 1)
        return importlib.import_module(f"fixture_core.{mod}"), name
    return anytime, key


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=1.0)
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--parts", default="cube_7_8,adis16480,cast_manifold")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    args = ap.parse_args(argv)
    known = best_known.read()["parts"]
    parts = {k: v for k, v in all_parts().items() if k in args.parts.split(",")}
    names = args.variants.split(",")
    keys = {k for v in names for k in VARIANTS[v] if k not in SOLVE_ARGS}
    base = {k: getattr(*_target(k)) for k in keys | {"PATIENCE", "SAMPLE", "KICK", "NEAR",
                                                     "SEEDING", "SUBSETS", "KICK_SIZES",
                                                     "KICK_BIAS", "WALK", "KICK_PICK",
                                                     "KICK_BATCH", "LATE",
                                                     "START_FIRST", "FINE_FIRST", "DISTINCT",
                                                     "CHAIN",
                                                     "CONFIRM_ALL"}}
    ratios = {v: [] for v in names}
    per_part = {}  # (part, variant) -> ratios
    print(f"load average {os.getloadavg()}, budget {args.budget} s; kernels loaded before "
          f"the clock in {warm():.2f} s", flush=True)
    for name, src in parts.items():
        part = fc.load_part(load(src))
        best = known[name]["quality"]
        for seed in [int(s) for s in args.seeds.split(",")]:
            for v in names:
                kw = {k: val for k, val in VARIANTS[v].items() if k in SOLVE_ARGS}
                for k, val in {**base, **VARIANTS[v]}.items():
                    if k not in SOLVE_ARGS:
                        setattr(*_target(k), val)
                r = fc.solve(part, time_budget_s=args.budget, seed=seed, **kw)
                ratios[v].append(r.quality / best)
                per_part.setdefault((name, v), []).append(r.quality / best)
        for k, val in base.items():
            setattr(*_target(k), val)
    print("per part, median (worst): " + " | ".join(names))
    for name in parts:
        print(f"{name:14s} " + " | ".join(
            f"{statistics.median(per_part[name, v]):.3f} ({min(per_part[name, v]):.3f})"
            for v in names if (name, v) in per_part))
    print(f"{'variant':12s} {'median':>7s} {'mean':>7s} {'worst':>7s}")
    for v in names:
        x = ratios[v]
        print(f"{v:12s} {statistics.median(x):7.3f} {statistics.mean(x):7.3f} {min(x):7.3f}")
    print(f"load average {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
