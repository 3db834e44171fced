"""Cost of one kick of the anytime search: the kick draw and the first-improvement climb.

On one shared mesh (default adis16480), a 1 s budgeted solve gives a local optimum; then
``--kicks`` random single-contact kicks of it on a 4,000-candidate sample are climbed back
by first improvement, the same kicks (same seeds) in compiled code
(``optimize.COMPILED_CLIMB``, ``anytime.COMPILED_KICK``) and in the Python loop around the
kernel as before. Prints the median milliseconds per kick and per climb step of each, the
minimum of ``--repeats`` passes (robust to a busy machine), and the mean quality reached.

Usage: OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/bench_climb.py [--part adis16480]
       [--kicks 200] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from parts import shared_parts  # noqa: E402

import fixture_core as fc  # noqa: E402
from fixture_core import climb, optimize  # noqa: E402
from fixture_core.tolerances import DEFAULT_TOLERANCES  # noqa: E402
from fixture_core.wrench import wrenches  # noqa: E402


def kicks(W, P, start, pool, n, compiled, seed=0):
    """(seconds per kick, steps per kick, mean quality) of ``n`` kicks and climbs."""
    optimize.COMPILED_CLIMB = compiled
    movable, free = np.ones(7, bool), np.arange(7)
    Wp = np.ascontiguousarray(W[pool])
    t, steps, q = 0.0, 0, []
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        t0 = time.perf_counter()
        if compiled:
            trial = climb.kick_draw(W, start, free, pool, P, 1, 0.0, DEFAULT_TOLERANCES, rng,
                                    Wpool=Wp)
        else:
            for _ in range(256):  # one draw at a time, as iterated_local_search draws
                trial = start.copy()
                trial[rng.integers(7)] = rng.choice(pool)
                if len(np.unique(trial)) == 7 and optimize.simplex(W[trial]).form_closure:
                    break
        if trial is None:
            continue
        o = optimize.optimize_exact(W, trial, movable, pool, P, rng=rng,
                                    **({"Wpool": Wp} if compiled else {}))
        t += time.perf_counter() - t0
        steps += o.iterations
        q.append(o.quality)
    optimize.COMPILED_CLIMB = True
    return t / n, steps / n, float(np.mean(q))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", default="adis16480")
    ap.add_argument("--kicks", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    r = fc.solve(shared_parts()[args.part], time_budget_s=1, seed=0)
    cs, fr = r.contact_set, r.frame
    W = wrenches(cs.points, cs.normals, np.asarray(fr.center_of_mass), fr.torque_scale)
    P = np.ascontiguousarray(cs.points)
    pool = np.sort(np.random.default_rng(0).choice(len(W), min(4000, len(W)), replace=False))
    start = np.array([c.candidate for c in r.fixture.contacts], np.int64)
    print(f"load average {os.getloadavg()}; {args.part}, {len(W)} candidates, sample "
          f"{len(pool)}, start Q {r.quality:.5f}")
    for compiled in (False, True):
        runs = [kicks(W, P, start, pool, args.kicks, compiled) for _ in range(args.repeats)]
        sec, steps, q = min(runs)
        print(f"{'compiled' if compiled else 'python  '}: {sec * 1e3:.3f} ms per kick, "
              f"{steps:.1f} steps, {sec / max(steps, 1e-9) * 1e6:.1f} us per step, "
              f"mean Q after {q:.5f}")
    print(f"load average {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
