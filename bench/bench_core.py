"""Benchmarks of fixture_core (results go to BENCHMARKS.md; never timed assertions in tests).

Sections (all by default):
  meshes    per shared mesh and the paper's 3,422-triangle box: candidates, median seconds
            per phase over --runs runs, initial/final quality, Q/Q_upper, fixture counts at
            alpha 0.75 and 0.5
  pipeline  Algorithms 1+2+3, one start, on the 3,422-triangle box with its own triangles
            as candidates (the paper's 25 s case): median of --runs
  scaling   1k, 10k, 100k, 1M candidates: seconds per phase and peak memory (one process each)
  baseline  random 7-subsets scored in closed form (Borst et al. 2003) for the same wall time
            as the default solve; ratio ours / baseline
  methods   exact vs paper Algorithm 2: best quality reached in an equal time budget

Usage: .venv/bin/python bench/bench_core.py [--sections meshes,pipeline,...] [--runs 5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import fixture_core as fc  # noqa: E402
from fixture_core.quality import simplex_quality  # noqa: E402
from fixture_core.shapes import paper_box  # noqa: E402
from fixture_core.wrench import default_torque_scale, wrenches  # noqa: E402

SHARED = ROOT.parent / "shared" / "meshes"
PHASES = ("load", "contact_set", "feasibility", "search", "optimize", "regions", "upper_bound", "total")

def parts():
    out = [("box_3422 (generated)", fc.load_part(paper_box(3422)))]
    if SHARED.is_dir():
        out += [(p.name, fc.load_part(p)) for p in sorted(SHARED.glob("*.stl"))]
    else:
        print(f"(shared meshes not found at {SHARED}: only the generated box)", file=sys.stderr)
    return out

def med(xs):
    return statistics.median(xs)

def section_meshes(runs):
    print("\n## Per mesh: default solve (restarts=5, kicks=20, target_candidates=20000, upper bound on)\n")
    print(f"Median of {runs} runs (seeds 0..{runs - 1}); seconds per phase.\n")
    head = ["mesh", "cand.", *PHASES, "Q init", "Q final", "Q/Q_up", "fixtures a=0.75", "fixtures a=0.5"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    summary = {}
    for name, part in parts():
        res = [fc.solve(part, seed=s) for s in range(runs)]
        half = fc.solve(part, seed=0, alpha=0.5, upper_bound=False)
        sec = {p: med([r.stats["seconds"].get(p, 0.0) for r in res]) for p in PHASES}
        qi = med([r.initial_fixture.quality for r in res])
        qf = med([r.quality for r in res])
        ratio = med([r.quality_ratio for r in res])
        row = [name, len(res[0].contact_set), *[f"{sec[p]:.3f}" for p in PHASES], f"{qi:.4f}",
               f"{qf:.4f}", f"{ratio:.2f}", f"{res[0].icr.fixture_count:.3g}", f"{half.icr.fixture_count:.3g}"]
        print("| " + " | ".join(map(str, row)) + " |", flush=True)
        summary[name] = {"total": sec["total"], "quality": qf}
    return summary

def section_pipeline(runs):
    print("\n## Whole pipeline on the paper's box (Algorithms 1+2+3, one start, 3,422 triangles as candidates)\n")
    part = fc.load_part(paper_box(3422))
    rows = []
    for s in range(max(runs, 5) * 4):
        r = fc.solve(part, seed=s, restarts=1, kicks=0, target_candidates=1000, upper_bound=False)
        sec = r.stats["seconds"]
        rows.append((sec["search"] + sec["optimize"] + sec["regions"], sec["total"], r.quality,
                     r.stats["iterations"]["optimize"][0]))
    alg = med([x[0] for x in rows])
    tot = med([x[1] for x in rows])
    print(f"{len(rows)} seeds: median Algorithms 1+2+3 {alg * 1e3:.1f} ms; median whole solve() call "
          f"(incl. contact set, feasibility LP) {tot * 1e3:.1f} ms; median quality {med([x[2] for x in rows]):.4f}; "
          f"median Algorithm 2 iterations {med([x[3] for x in rows])}. Paper: 25 s (Matlab, Pentium IV).")

def _scaling_child(n, native):
    import tracemalloc

    tracemalloc.start()
    t = time.perf_counter()
    if native:
        part = fc.load_part(paper_box(n))  # n triangles: the candidates are the input itself
        target = 1
    else:
        part = fc.load_part(paper_box(3422))
        target = n
    load = time.perf_counter() - t
    runs = [fc.solve(part, target_candidates=target, restarts=1, kicks=0, upper_bound=False, seed=s)
            for s in range(3)]
    _, peak = tracemalloc.get_traced_memory()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    sec = {p: med([r.stats["seconds"].get(p, 0.0) for r in runs]) for p in PHASES}
    print(json.dumps({"n": len(runs[0].contact_set), "sec": sec, "build": load,
                      "peak_traced_mib": peak / 2**20, "max_rss_mib": rss,
                      "quality": med([r.quality for r in runs]),
                      "qualities": [r.quality for r in runs],
                      "totals": [r.stats["seconds"]["total"] for r in runs]}))


def section_scaling():
    print("\n## Scaling: time and memory against the number of candidates (one start, no kicks, no upper bound)\n")
    print("Each size in its own process. *Native*: a box meshed with exactly N triangles, used as "
          "they are (the candidates are the input). *Refined*: the 3,422-triangle box refined to "
          "about N candidates (conforming midpoint splits, so the count moves in steps). Peak = "
          "allocations traced by tracemalloc (includes building the mesh); max RSS includes the "
          "interpreter and libraries. `total` is the solve() call, after the part is loaded; phase "
          "columns and quality are medians of seeds 0, 1, 2.\n")
    head = ["input", "candidates", "contact set s", "feasibility s", "search s", "optimize s",
            "regions s", "total s", "us / candidate", "peak traced MiB", "max RSS MiB", "quality",
            "totals (3 seeds) s"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for native in (True, False):
        for n in (1_000, 10_000, 100_000, 1_000_000):
            if not native and n < 3422:
                continue
            out = subprocess.run([sys.executable, __file__, "--scaling-child", str(n)] + (["--native"] if native else []),
                                 capture_output=True, text=True, check=True).stdout
            d = json.loads(out.strip().splitlines()[-1])
            s = d["sec"]
            label = f"native {n}" if native else f"refined to ~{n}"
            row = [label, d["n"], *[f"{s[p]:.3f}" for p in ("contact_set", "feasibility", "search", "optimize", "regions", "total")],
                   f"{s['total'] / d['n'] * 1e6:.2f}", f"{d['peak_traced_mib']:.0f}", f"{d['max_rss_mib']:.0f}", f"{d['quality']:.4f}",
                   " / ".join(f"{t:.2f}" for t in d["totals"])]
            print("| " + " | ".join(map(str, row)) + " |", flush=True)


def random_baseline(part, seconds, seed=0, batch=4096, target_candidates=20_000):
    """Best closed-form quality of uniform random 7-subsets of the same candidates in ``seconds``."""
    cs = fc.build_contact_set(part, target_candidates=target_candidates)
    c = part.center_of_mass
    W = wrenches(cs.points, cs.normals, c, default_torque_scale(cs.points, c))
    pool = np.flatnonzero(cs.offerable)
    rng = np.random.default_rng(seed)
    best, tried = 0.0, 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        idx = pool[rng.integers(0, len(pool), size=(batch, 7))]
        q, _ = simplex_quality(W[idx])
        best = max(best, float(q.max()))
        tried += batch
    return best, tried

def section_baseline(summary=None):
    print("\n## Random-sampling baseline at equal wall time\n")
    print("Ours: default solve (5 starts, 20 kicks, upper bound included in its time). Baseline: uniform random "
          "7-subsets of the same candidates, closed-form quality, batches of 4096, for the same seconds.\n")
    print("| mesh | seconds | ours Q | baseline Q | subsets tried | ours / baseline |")
    print("|---|---|---|---|---|---|")
    for name, part in parts():
        if summary and name in summary:
            secs, ours = summary[name]["total"], summary[name]["quality"]
        else:
            r = fc.solve(part)
            secs, ours = r.stats["seconds"]["total"], r.quality
        base, tried = random_baseline(part, secs)
        ratio = ours / base if base > 0 else float("inf")
        print(f"| {name} | {secs:.2f} | {ours:.4f} | {base:.4f} | {tried} | {ratio:.2f} |", flush=True)

def section_methods(budget=2.0):
    print(f"\n## Algorithm 2 variants: best quality in an equal budget of {budget:.0f} s (repeated single starts, no kicks)\n")
    print("| mesh | exact: starts | exact: best Q | exact: mean s / start | paper: starts | paper: best Q | paper: mean s / start |")
    print("|---|---|---|---|---|---|---|")
    for name, part in parts():
        row = [name]
        for method in ("exact", "paper"):
            t0, best, n, per = time.perf_counter(), 0.0, 0, []
            while time.perf_counter() - t0 < budget:
                r = fc.solve(part, method=method, seed=n, restarts=1, kicks=0, upper_bound=False)
                best = max(best, r.quality)
                per.append(r.stats["seconds"]["search"] + r.stats["seconds"]["optimize"])
                n += 1
            row += [n, f"{best:.4f}", f"{statistics.mean(per):.3f}"]
        print("| " + " | ".join(map(str, row)) + " |", flush=True)

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sections", default="meshes,pipeline,scaling,baseline,methods")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--scaling-child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--native", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.scaling_child:
        _scaling_child(args.scaling_child, args.native)
        return

    print(f"# fixture_core benchmarks\n\nMachine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, numpy {np.__version__}; one process, BLAS threads as the "
          f"environment sets them (OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}).")
    sections = args.sections.split(",")
    summary = None
    if "meshes" in sections:
        summary = section_meshes(args.runs)
    if "pipeline" in sections:
        section_pipeline(args.runs)
    if "scaling" in sections:
        section_scaling()
    if "baseline" in sections:
        section_baseline(summary)
    if "methods" in sections:
        section_methods()

if __name__ == "__main__":
    main()
