"""Anytime curve: quality / best known against the time budget, and random sampling.

For every shared mesh (../shared/meshes/*.stl; skipped with a message when absent; ``--parts``
adds the generated box, bracket and wedge by name): ``solve(part, time_budget_s=b, seed=s)``
with every other parameter at its default, for each budget b and seed s; the quality is
divided by the part's best known value (bench/best_known.json, from bench/best_known.py).
Against it, random sampling: the best of random 7-subsets of the same candidates, scored in
closed form, for the same seconds of sampling (given the candidate set for free, so the
comparison flatters sampling). Prints a table per part (median and worst seed), the summary of
the issue's targets (1 s: median >= 98 %, worst >= 95 %; 3 s: median >= 99.5 %), writes
bench/anytime.json and plots bench/anytime.png.

A fixture better than the best known is checked with Qhull (bench/best_known.py) and, with
``--update-best``, recorded there.

Before the clock, one small solve (``parts.warm``) loads numba and the compiled kernels, as a
service worker has them loaded (forkserver) before its first job; without it the first solve
of the process would pay that import (about 0.5 s under load) inside its budget.

Usage: OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/anytime.py
       [--budgets 0.1,0.3,1,3,10] [--seeds 0,1,2,3] [--parts a,b] [--no-random]
       [--random-seeds 0] [--update-best]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import best_known  # noqa: E402
from parts import GENERATED, ROOT, all_parts, load, shared_parts, warm  # noqa: E402

import fixture_core as fc  # noqa: E402
from fixture_core.quality import simplex_quality  # noqa: E402

OUT = ROOT / "bench" / "anytime.json"
PNG = ROOT / "bench" / "anytime.png"


def random_sampling(result, seconds: float, seed: int, batch: int = 2048) -> float:
    """Best closed-form quality of random 7-subsets of ``result``'s candidates in ``seconds``."""
    from fixture_core.wrench import wrenches

    cs, fr = result.contact_set, result.frame
    W = wrenches(cs.points, cs.normals, np.asarray(fr.center_of_mass), fr.torque_scale)
    rng = np.random.default_rng(seed)
    best, t0 = 0.0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        q, _ = simplex_quality(W[rng.integers(0, len(W), size=(batch, 7))])
        best = max(best, float(q.max()))
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budgets", default="0.1,0.3,1,3,10")
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--parts", default="", help="comma-separated names (default: shared meshes)")
    ap.add_argument("--no-random", action="store_true")
    ap.add_argument("--random-seeds", default="", help="seeds that also run random sampling "
                    "(default: all)")
    ap.add_argument("--update-best", action="store_true")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--png", default=str(PNG))
    args = ap.parse_args(argv)
    budgets = [float(b) for b in args.budgets.split(",")]
    seeds = [int(s) for s in args.seeds.split(",")]
    parts = shared_parts()
    if args.parts:
        wanted = args.parts.split(",")
        parts = {k: v for k, v in all_parts().items() if k in wanted}
    known = best_known.read()["parts"]
    print(f"load average at start {os.getloadavg()}; commit "
          f"{os.popen(f'git -C {ROOT} rev-parse --short HEAD').read().strip()}", flush=True)
    print(f"kernels loaded before the clock in {warm():.2f} s", flush=True)
    table = {}
    for name, src in parts.items():
        best = (known.get(name) or {}).get("quality")
        if not best:
            print(f"{name}: no best-known value in {best_known.JSON}; run bench/best_known.py")
            continue
        source = load(src)
        rows = []
        for b in budgets:
            for seed in seeds:
                t0 = time.perf_counter()
                r = fc.solve(source, time_budget_s=b, seed=seed)
                wall = time.perf_counter() - t0
                sampled = not args.no_random and (
                    not args.random_seeds or str(seed) in args.random_seeds.split(","))
                rand = random_sampling(r, b, seed) if sampled else None
                st = r.stats["budget"]
                rows.append({"budget": b, "seed": seed, "quality": r.quality,
                             "ratio": r.quality / best, "wall": wall, "starts": st["starts"],
                             "kicks": st["kicks"], "reached": st["reached"],
                             "random": rand, "random_ratio": None if rand is None else rand / best})
                if r.quality > best * (1 + 1e-12):
                    entry = best_known.checked(r)  # raises unless Qhull agrees
                    print(f"  {name}: {r.quality:.6f} beats the best known {best:.6f} (Qhull "
                          f"{entry['quality']:.6f})")
                    if args.update_best:
                        best_known.record(name, r, {"solver": "solve", "time_budget_s": b,
                                                    "seed": seed, "by": "bench/anytime.py"})
        table[name] = {"best_known": best, "runs": rows}
        print(f"\n{name} (best known {best:.5f})")
        print(f"{'budget':>7s} {'median':>7s} {'worst':>7s} {'wall max':>8s} {'starts':>6s} "
              f"{'kicks':>6s} {'random':>7s}")
        for b in budgets:
            rs = [x for x in rows if x["budget"] == b]
            ratios = [x["ratio"] for x in rs]
            rnd = [x["random_ratio"] for x in rs if x["random_ratio"] is not None]
            print(f"{b:7.1f} {statistics.median(ratios):7.3f} {min(ratios):7.3f} "
                  f"{max(x['wall'] for x in rs):8.2f} "
                  f"{statistics.median(x['starts'] for x in rs):6.0f} "
                  f"{statistics.median(x['kicks'] for x in rs):6.0f} "
                  f"{statistics.median(rnd) if rnd else float('nan'):7.3f}", flush=True)
    summary = targets(table)
    print("\n" + markdown(table, budgets))
    Path(args.out).write_text(json.dumps({"load_average_end": os.getloadavg(), "parts": table,
                                          "targets": summary}, indent=1) + "\n")
    plot(table, budgets, Path(args.png))
    return 0


def targets(table: dict) -> dict:
    """The issue's targets per part: 1 s median >= 0.98 and worst >= 0.95, 3 s median >= 0.995."""
    out = {}
    print("\ntargets (ratio to best known)")
    for name, t in table.items():
        def at(b, t=t):
            return [x["ratio"] for x in t["runs"] if x["budget"] == b]
        one, three = at(1.0), at(3.0)
        row = {}
        if one:
            row["1s_median"], row["1s_worst"] = statistics.median(one), min(one)
            row["1s_ok"] = row["1s_median"] >= 0.98 and row["1s_worst"] >= 0.95
        if three:
            row["3s_median"] = statistics.median(three)
            row["3s_ok"] = row["3s_median"] >= 0.995
        out[name] = row
        print(f"  {name:14s} " + " ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                                         for k, v in row.items()))
    return out


def markdown(table: dict, budgets: list) -> str:
    """Median (worst) ratio to the best known per part and budget; random sampling beside."""
    head = "| part | " + " | ".join(f"{b:g} s" for b in budgets) + " | random, " + \
        " / ".join(f"{b:g}" for b in budgets) + " s |"
    rows = [head, "|---" * (len(budgets) + 2) + "|"]
    for name, t in table.items():
        cells = []
        rnd = []
        for b in budgets:
            rs = [x for x in t["runs"] if x["budget"] == b]
            r = [x["ratio"] for x in rs]
            cells.append(f"{statistics.median(r):.3f} ({min(r):.3f})")
            q = [x["random_ratio"] for x in rs if x["random_ratio"] is not None]
            rnd.append(f"{statistics.median(q):.2f}" if q else "-")
        rows.append(f"| {name} | " + " | ".join(cells) + " | " + " / ".join(rnd) + " |")
    return "\n".join(rows)


def plot(table: dict, budgets: list, path: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed (pip install -e '.[bench]'): no plot")
        return
    names = list(table)
    if not names:
        return
    cols = min(3, len(names))
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
    for ax, name in zip(axes.ravel(), names, strict=False):
        runs = table[name]["runs"]
        med = [statistics.median(x["ratio"] for x in runs if x["budget"] == b) for b in budgets]
        lo = [min(x["ratio"] for x in runs if x["budget"] == b) for b in budgets]
        ax.plot(budgets, med, "o-", label="solve (median)")
        ax.plot(budgets, lo, "v:", color="C0", label="solve (worst seed)")
        rnd = [[x["random_ratio"] for x in runs if x["budget"] == b and x["random_ratio"]]
               for b in budgets]
        if all(rnd):
            ax.plot(budgets, [statistics.median(v) for v in rnd], "s--", color="C1",
                    label="random subsets")
        ax.axhline(0.98, color="grey", lw=0.5)
        ax.set_xscale("log")
        ax.set_ylim(0, 1.05)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("time_budget_s")
        ax.set_ylabel("Q / best known")
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    print(f"wrote {path}")


if __name__ == "__main__":
    np.seterr(all="ignore")
    _ = GENERATED
    raise SystemExit(main())
