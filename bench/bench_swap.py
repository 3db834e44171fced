"""Exact swap scoring (issue 13): the numpy kernel before, a fused numpy one, and numba's.

Realistic inputs: every call of ``optimize_exact`` that a default solve makes (restarts=5,
kicks=20, target_candidates=20000, no upper limit) on each part, recorded, then replayed
(the recorder stands in for optimize_exact, so the kicks climb by steepest ascent here too,
as before issue 13: the old kernel has no first-improvement to compare with):

  solve     each recorded ``optimize_exact`` call with the old kernel and the new one:
            seconds per call and per step (steps = candidate scans), and whether both
            give the same contacts and the same quality history
  step      the recorded steps' ``_best_swap`` alone (the candidate filter included), with
            the old numpy kernel, the fused numpy alternative and the numba kernel; same
            answer (quality to 1e-12 relative, row and vertex) for each step
  compile   the numba kernels in a fresh process: compiled (empty cache) and loaded from
            the cache, seconds from import to the first result

Parts: nist_ctc05 (shared meshes, skipped with a note when absent), the paper's
3,422-triangle box, and the box again with min_distance (the spacing path of the kernel).

Usage: .venv/bin/python bench/bench_swap.py [--parts nist_ctc05,box,box_spaced] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os  # noqa: I001
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core, as the targets

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import fixture_core as fc  # noqa: E402
from fixture_core import optimize, stages  # noqa: E402
from fixture_core.errors import SolveCancelled  # noqa: E402
from fixture_core.quality import simplex  # noqa: E402
from fixture_core.shapes import paper_box  # noqa: E402
from fixture_core.tolerances import DEFAULT_TOLERANCES  # noqa: E402

SHARED = ROOT.parent / "shared" / "meshes"


# -- the kernel before issue 13 (fixture_core/optimize.py at main, verbatim) --------------

_SCREENS = 3
_BLOCK = 8192


def old_swap_scores(ZT, a, b, movable, eps, floor=-np.inf):
    G = a @ a.T
    diag = G.diagonal()[:, None]
    out = np.full(ZT.shape, -np.inf)
    closest_first = np.argsort(b / np.sqrt(G.diagonal()))
    with np.errstate(divide="ignore", invalid="ignore"):
        for m in np.flatnonzero(movable):
            cols = np.flatnonzero(ZT[m] > eps)
            if floor > 0:
                for i in [i for i in closest_first if i != m][:_SCREENS]:
                    zr = ZT[m, cols]
                    t = ZT[i, cols] / zr
                    bi = b[i] - t * b[m]
                    ni = G[i, i] - t * (2 * G[i, m] - t * G[m, m])
                    cols = cols[bi > floor * np.sqrt(np.maximum(ni, 0.0))]
            if not len(cols):
                continue
            z = ZT[:, cols]
            zr = z[m]
            t = z / zr
            bp = b[:, None] - t * b[m]
            n2 = diag - t * (2 * G[:, m][:, None] - t * G[m, m])
            bp[m] = b[m] / zr
            n2[m] = G[m, m] / (zr * zr)
            dist = bp / np.sqrt(np.maximum(n2, 1e-300))
            good = np.logical_and.reduce(bp > eps, axis=0)
            out[m, cols] = np.where(good, np.minimum.reduce(dist, axis=0), -np.inf)
    return out


def old_best_swap(W, Wp, pool, rows, s, mask, contacts, points, min_distance, eps, floor=-np.inf,
                  scores=old_swap_scores):
    best = (floor, -1, -1)
    for start in range(0, len(rows), _BLOCK):
        block = rows[start:start + _BLOCK]
        ZT = s.a @ Wp[block].T + s.b[:, None]
        score = scores(ZT, s.a, s.b, mask, eps, floor)
        if min_distance > 0:
            cand = pool[block]
            d2 = ((points[None, contacts, :] - points[cand, None, :]) ** 2).sum(-1).T
            close = (d2 < min_distance**2).astype(np.int64)
            score[(close.sum(0, keepdims=True) - close) > 0] = -np.inf
        m, k = np.unravel_index(int(np.argmax(score)), score.shape)
        if score[m, k] > best[0]:
            best = (float(score[m, k]), int(pool[block[k]]), int(m))
    return best


def old_rows(Wp, e_q, floor, pool, contacts):
    rows = np.flatnonzero(Wp @ e_q > floor)
    return rows[~np.isin(pool[rows], contacts)]


def old_optimize_exact(W, contacts, movable, pool, points, min_distance=0.0, max_iterations=10_000,
                       tolerances=DEFAULT_TOLERANCES, progress=None, steps=None):
    """optimize_exact at main with the old kernel; ``steps`` collects each step's inputs."""
    contacts = np.array(contacts, np.int64)
    movable = np.asarray(movable, bool)
    s = simplex(W[contacts], tolerances)
    history = [s.quality]
    eps = tolerances.barycentric
    pool = np.asarray(pool, np.int64)
    Wp = np.ascontiguousarray(W[pool])
    for it in range(1, max_iterations + 1):
        if progress is not None and progress("optimize", it, s.quality):
            raise SolveCancelled("stopped")
        q_idx = s.closest
        e_q = -s.a[q_idx] / np.linalg.norm(s.a[q_idx])
        floor = s.quality * (1 + tolerances.improve)
        rows = old_rows(Wp, e_q, floor, pool, contacts)
        if not len(rows):
            break
        mask = movable.copy()
        mask[q_idx] = False
        if steps is not None:
            steps.append((Wp, pool, s, mask, contacts.copy(), e_q, floor, min_distance))
        q_new, k, m = old_best_swap(W, Wp, pool, rows, s, mask, contacts, points, min_distance,
                                    eps, floor)
        if not q_new > floor:
            break
        trial = contacts.copy()
        trial[m] = k
        t = simplex(W[trial], tolerances)
        if not (t.form_closure and t.quality > s.quality * (1 + tolerances.improve)):
            break
        contacts, s = trial, t
        history.append(s.quality)
    return optimize.Optimized(contacts, s.quality, tuple(history), 0)


# -- the alternative: one fused numpy pass per block, all vertices at once ---------------

def fused_numpy_best_swap(W, Wp, pool, rows, s, mask, contacts, points, min_distance, eps,
                          floor=-np.inf):
    """Vertices stacked: the closest facet screens every (vertex, candidate) pair in one dense
    (6, P) pass, two more facets screen the survivors as flat arrays, and those left are
    scored in one (7, S) pass; no Python loop over vertices."""
    a, b = s.a, s.b
    G = a @ a.T
    gd = G.diagonal()
    order = np.argsort(b / np.sqrt(gd))
    ms = np.flatnonzero(mask)
    best = (floor, -1, -1)
    for start in range(0, len(rows), _BLOCK):
        block = rows[start:start + _BLOCK]
        ZT = a @ Wp[block].T + b[:, None]
        thr = best[0]
        Zm = ZT[ms]
        fi = np.where(ms == order[0], order[1], order[0])  # closest facet other than m
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ZT[fi] / Zm
            bi = b[fi, None] - t * b[ms, None]
            ni = gd[fi, None] - t * (2 * G[fi, ms][:, None] - t * gd[ms, None])
            keep = (Zm > eps) & (bi > eps) & (bi > thr * np.sqrt(np.maximum(ni, 0.0)))
        mm, kk = np.nonzero(keep)  # m-major, as argmax over (m, candidate)
        mm = ms[mm]
        if min_distance > 0 and len(mm):
            cand = pool[block]
            d2 = ((points[None, contacts, :] - points[cand, None, :]) ** 2).sum(-1).T
            close = (d2 < min_distance**2).astype(np.int64)
            ok = ((close.sum(0, keepdims=True) - close) == 0)[mm, kk]
            mm, kk = mm[ok], kk[ok]
        zm = ZT[mm, kk]
        for i in order[1:3]:
            t = ZT[i, kk] / zm
            bi = b[i] - t * b[mm]
            ni = gd[i] - t * (2 * G[i, mm] - t * gd[mm])
            keep = (mm == i) | ((bi > eps) & (bi > thr * np.sqrt(np.maximum(ni, 0.0))))
            mm, kk, zm = mm[keep], kk[keep], zm[keep]
        if not len(mm):
            continue
        t = ZT[:, kk] / zm
        bp = b[:, None] - t * b[mm]
        n2 = gd[:, None] - t * (2 * G[:, mm] - t * gd[mm])
        cols = np.arange(len(mm))
        bp[mm, cols] = b[mm] / zm
        n2[mm, cols] = gd[mm] / (zm * zm)
        dist = bp / np.sqrt(np.maximum(n2, 1e-300))
        score = np.where(np.logical_and.reduce(bp > eps, axis=0), dist.min(axis=0), -np.inf)
        j = int(np.argmax(score))
        if score[j] > best[0]:
            best = (float(score[j]), int(pool[block[kk[j]]]), int(mm[j]))
    return best


# -- recording and replay ------------------------------------------------------------------

def record(part, **kw):
    """The inputs of every optimize_exact call of one default solve (the new kernel)."""
    calls = []
    real = stages._OPTIMIZERS["exact"]

    def recorder(W, contacts, movable, pool, points, min_distance=0.0, **k):
        calls.append((W, np.array(contacts), np.array(movable), np.array(pool), points,
                      min_distance))
        return real(W, contacts, movable, pool, points, min_distance, **k)

    stages._OPTIMIZERS["exact"] = recorder
    try:
        fc.solve(part, upper_bound=False, **kw)
    finally:
        stages._OPTIMIZERS["exact"] = real
    return calls


def timed(fn, repeat):
    best = np.inf
    for _ in range(repeat):
        t = time.process_time()  # CPU time: the shared machine's load changes wall time more
        out = fn()
        best = min(best, time.process_time() - t)
    return best, out


def section_solve(name, calls, repeat):
    t_old = t_new = 0.0
    steps = same = 0
    worst = 0.0
    for W, c, mv, pool, P, md in calls:
        dt_o, o = timed(lambda: old_optimize_exact(W, c, mv, pool, P, md), repeat)  # noqa: B023
        dt_n, n = timed(lambda: optimize.optimize_exact(W, c, mv, pool, P, md), repeat)  # noqa: B023
        t_old += dt_o
        t_new += dt_n
        steps += len(o.history)  # accepted steps + the last scan that found nothing
        h_o, h_n = np.array(o.history), np.array(n.history)
        ok = np.array_equal(o.contacts, n.contacts) and len(h_o) == len(h_n)
        if ok:
            worst = max(worst, float(np.max(np.abs(h_o - h_n) / h_o)))
        same += ok
    print(f"| {name} | {len(calls)} | {steps} | {t_old:.3f} | {t_new:.3f} | "
          f"{1e3 * t_old / steps:.2f} | {1e3 * t_new / steps:.2f} | {t_old / t_new:.1f}x | "
          f"{same}/{len(calls)} | {worst:.1e} |")
    return t_old / t_new


def section_step(name, calls, repeat):
    steps = []
    for W, c, mv, pool, P, md in calls:
        old_optimize_exact(W, c, mv, pool, P, md, steps=steps)
    W, P = calls[0][0], calls[0][4]
    eps = DEFAULT_TOLERANCES.barycentric
    kernel = {"old": old_best_swap, "fused numpy": fused_numpy_best_swap,
              "numba": optimize._best_swap}

    taken = np.zeros(len(W), bool)

    def run(kind):
        out = []
        for Wp, pool, s, mask, contacts, e_q, floor, md in steps:
            if kind == "numba":
                rows = optimize._candidates(Wp, e_q, floor, pool, contacts, taken)
            else:
                rows = old_rows(Wp, e_q, floor, pool, contacts)
            out.append(kernel[kind](W, Wp, pool, rows, s, mask, contacts, P, md, eps, floor))
        return out

    res = {k: timed(lambda k=k: run(k), repeat) for k in ("old", "fused numpy", "numba")}
    ref = res["old"][1]
    cells = []
    for k in ("old", "fused numpy", "numba"):
        dt, out = res[k]
        agree = sum(o[1:] == r[1:] and abs(o[0] - r[0]) <= 1e-12 * abs(r[0]) for o, r in zip(out, ref, strict=True))
        cells += [f"{1e3 * dt / len(steps):.2f}", f"{res['old'][0] / dt:.1f}x", f"{agree}/{len(steps)}"]
    rows = np.mean([len(old_rows(Wp, e_q, f, pool, c)) for Wp, pool, _, _, c, e_q, f, _ in steps])
    print(f"| {name} | {len(steps)} | {rows:.0f} | " + " | ".join(cells) + " |")


COMPILE = r"""
import time, numpy as np
t = time.perf_counter()
from fixture_core import optimize
from fixture_core.quality import simplex
rng = np.random.default_rng(0)
W = rng.normal(size=(500, 6))
s = simplex(W[:7])
optimize._swap_scores(s.a @ W.T + s.b[:, None], s.a, s.b, np.ones(7, bool), 1e-12)
optimize.optimize_exact(W, np.arange(7), np.ones(7, bool), np.arange(500), rng.normal(size=(500, 3)), 0.1)
print(time.perf_counter() - t)
"""


def section_compile():
    """A fresh copy of fixture_core (no __pycache__, as in a fresh clone): compiled once by
    the first process, loaded from the cache by the next."""
    with tempfile.TemporaryDirectory() as tmp:
        shutil.copytree(ROOT / "fixture_core", Path(tmp) / "fixture_core",
                        ignore=shutil.ignore_patterns("__pycache__"))
        env = dict(os.environ, PYTHONPATH=tmp)
        out = []
        for code in (COMPILE, COMPILE, "import time; t = time.perf_counter(); "
                     "import fixture_core; print(time.perf_counter() - t)"):
            r = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp,
                               capture_output=True, text=True, check=True)
            out.append(float(r.stdout.split()[-1]))
    print(f"\nFresh copy of fixture_core: import + first optimize_exact, empty cache (compiles): "
          f"{out[0]:.2f} s; the next process (loads the cache): {out[1]:.2f} s; "
          f"import fixture_core alone: {out[2]:.2f} s")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", default="nist_ctc05,box,box_spaced")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    optimize._kernels()  # compile (or load) before any timing
    parts = {}
    for name in args.parts.split(","):
        if name == "nist_ctc05":
            if not (SHARED / "nist_ctc05.stl").exists():
                print(f"(skipped nist_ctc05: {SHARED} not found)")
                continue
            parts[name] = record(fc.load_part(SHARED / "nist_ctc05.stl"))
        elif name == "box":
            parts[name] = record(fc.load_part(paper_box(3422)))
        elif name == "box_spaced":
            parts[name] = record(fc.load_part(paper_box(3422)), min_distance=0.3)
    print(f"\n## optimize_exact per solve: old numpy kernel vs numba (best of {args.repeat})\n")
    print("| part | calls | steps | old s | new s | old ms/step | new ms/step | speed-up | "
          "same contacts | max rel. diff of Q |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, calls in parts.items():
        section_solve(name, calls, args.repeat)
    print(f"\n## _best_swap + candidate filter per step (best of {args.repeat})\n")
    print("| part | steps | mean rows | old ms | | same | fused numpy ms | speed-up | same | "
          "numba ms | speed-up | same |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, calls in parts.items():
        section_step(name, calls, args.repeat)
    section_compile()


if __name__ == "__main__":
    main()
