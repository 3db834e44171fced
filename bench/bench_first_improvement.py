"""First improvement in random order against best improvement (steepest ascent), equal CPU time.

Both climb by exact single swaps to a local optimum, then kick (two random movable
contacts replaced, as ``iterated_local_search``) and climb again, keeping the better
fixture, until the CPU budget is spent. The only difference is the step:

  best   ``optimize_exact``: every candidate beyond the closest facet scored, the best
         swap taken (the numba kernel of fixture_core.swapkernel)
  first  ``optimize_exact(..., rng=rng)``: the same candidates in a random order (a new
         permutation per step), vertices in random order for each, the first swap that
         raises the quality taken (fixture_core.swapkernel.first_swap)
  hybrid best for the climb from Algorithm 1's start (far from an optimum, where the best
         swap makes long steps), first for the climbs after kicks (iterated_local_search)

Each start is Algorithm 1's initial fixture of that seed; the quality reached by a CPU time
is that of the best fixture completed by then (a climb cut off by the budget does not
count). Same contact set per part (the default 20,000 target), same seeds for both.

Usage: .venv/bin/python bench/bench_first_improvement.py [--parts a,b] [--seeds 4]
       [--budget 2.0] [--strategies best,first,hybrid]
"""

from __future__ import annotations

import argparse
import os  # noqa: I001
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fixture_core import stages  # noqa: E402
from fixture_core.optimize import optimize_exact  # noqa: E402
from fixture_core.problem import Settings  # noqa: E402
from fixture_core.quality import simplex  # noqa: E402
from fixture_core.search import initial_fixture, pairwise_ok  # noqa: E402
from fixture_core.tolerances import DEFAULT_TOLERANCES  # noqa: E402

SHARED = ROOT.parent / "shared" / "meshes"
PARTS = "cube_7_8,fanuc_link3,featuretype,nist_ctc05"
CHECKPOINTS = (0.1, 0.25, 0.5, 1.0, 2.0)


def anytime(problem, strategy, seed, budget):
    """[(cpu seconds, best quality so far)] of one climb-and-kick run."""
    W, P, pool = problem.W, problem.P, problem.pool
    rng = np.random.default_rng([seed, 7])
    t0 = time.process_time()
    init = initial_fixture(W, pool, problem.fixed_rows, rng, P, 0.0)
    movable = init.contacts < problem.N

    def climb(contacts, first_climb=False):
        if strategy == "best" or (strategy == "hybrid" and first_climb):
            return optimize_exact(W, contacts, movable, pool, P)
        return optimize_exact(W, contacts, movable, pool, P, rng=rng)

    best = climb(init.contacts, first_climb=True)
    curve = [(time.process_time() - t0, best.quality)]
    free = np.flatnonzero(movable)
    while time.process_time() - t0 < budget:
        for _ in range(50):
            trial = best.contacts.copy()
            trial[rng.choice(free, 2, replace=False)] = rng.choice(pool, 2)
            if (len(np.unique(trial)) == 7 and pairwise_ok(P, trial, 0.0)
                    and simplex(W[trial]).form_closure):
                break
        else:
            continue
        o = climb(trial)
        if o.quality > best.quality * (1 + DEFAULT_TOLERANCES.improve):
            best = o
        curve.append((time.process_time() - t0, best.quality))
    return curve


def at(curve, t):
    done = [q for c, q in curve if c <= t]
    return max(done) if done else 0.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", default=PARTS)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--budget", type=float, default=2.0)
    ap.add_argument("--strategies", default="best,first,hybrid")
    args = ap.parse_args()
    if not SHARED.is_dir():
        sys.exit(f"shared meshes not found at {SHARED}")
    rng = np.random.default_rng(0)
    for r in (None, rng):  # load the kernels before timing
        optimize_exact(rng.normal(size=(50, 6)), np.arange(7), np.ones(7, bool), np.arange(50),
                       rng.normal(size=(50, 3)), rng=r)
    checkpoints = [t for t in CHECKPOINTS if t <= args.budget]
    print(f"\n## First vs best improvement: best quality by CPU time (seeds 0..{args.seeds - 1}, "
          f"median / worst seed; climb + kicks, OPENBLAS_NUM_THREADS=1)\n")
    head = ["part", "candidates", "strategy", *[f"{t:g} s" for t in checkpoints], "climbs"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for name in args.parts.split(","):
        problem = stages.prepare(SHARED / f"{name}.stl", Settings())
        for strategy in args.strategies.split(","):
            curves = [anytime(problem, strategy, seed, args.budget) for seed in range(args.seeds)]
            cells = []
            for t in checkpoints:
                qs = [at(c, t) for c in curves]
                cells.append(f"{statistics.median(qs):.4f} / {min(qs):.4f}")
            climbs = statistics.median(len(c) for c in curves)
            print(f"| {name} | {len(problem.pool)} | {strategy} | " + " | ".join(cells)
                  + f" | {climbs:g} |", flush=True)


if __name__ == "__main__":
    main()
