"""Are section 3.4's enlarged zones safe? A search for counterexamples on random simplices.

For random form-closure 7-simplices in wrench space with 1-3 vertices fixed, sample points in
the zone of every movable vertex (Gaussian around it, kept if inside the zone) and score
random combinations in closed form. ``proven`` zones (hyperplanes parallel to the facets at
``alpha Q``) and ``paper`` zones (section 3.4: through the fixed wrenches, the root that puts
the facet's movable wrenches beyond the plane, as the paper says) both have a proof
(``shared/notes/geometry.md``) and must never fall below ``alpha Q``. ``nearer-normal`` is the
root this project used before (nearer the facet's own normal): not the paper's rule, and it
does fall below. Regions on a real part are connected subsets of these zones.

Usage: .venv/bin/python bench/zones_experiment.py [--trials 400] [--seed 1]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fixture_core.quality import simplex, simplex_quality, unit_hyperplane  # noqa: E402
from fixture_core.regions import paper_fixed_normals  # noqa: E402


def nearer_normal_root(Wf, fixed, q_r, normals):
    """The former rule: of the two roots, the one nearer the facet's own normal."""
    out = normals.copy()
    for facet in range(7):
        fx = [i for i in range(7) if i != facet and fixed[i]]
        mv = [i for i in range(7) if i != facet and not fixed[i]]
        if not fx or not mv:
            continue
        rows = [Wf[i] for i in fx] + [Wf[i] - Wf[mv[0]] for i in mv[1:]]
        rhs = [q_r] * len(fx) + [0.0] * (len(mv) - 1)
        g = unit_hyperplane(np.array(rows), np.array(rhs), normals[facet])
        if g is not None:
            out[facet] = g
    return out


def run(zones: str, trials: int, seed: int, alpha: float = 0.5, combos: int = 4000):
    rng = np.random.default_rng(seed)
    tried = violated = 0
    worst = np.inf
    base = np.vstack([np.eye(6), -np.ones((1, 6)) / np.sqrt(6)])
    for _ in range(trials):
        W = base + rng.normal(size=(7, 6)) * 0.4
        s = simplex(W)
        fixed = np.zeros(7, bool)
        fixed[rng.choice(7, rng.integers(1, 4), replace=False)] = True
        if not s.form_closure:
            continue
        q_r = alpha * s.quality
        normals = s.outward_normals()
        if zones == "paper":
            normals = paper_fixed_normals(W, fixed, q_r, normals)
        elif zones == "nearer-normal":
            normals = nearer_normal_root(W, fixed, q_r, normals)
        sample = np.repeat(W[None], combos, 0)
        usable = True
        for j in np.flatnonzero(~fixed):
            facets = [f for f in range(7) if f != j]
            cloud = W[j] + rng.normal(size=(200_000, 6)) * 0.3
            inside = cloud[np.all(cloud @ normals[facets].T >= q_r, axis=1)]
            if len(inside) < 10:
                usable = False
                break
            sample[:, j] = inside[rng.integers(0, len(inside), combos)]
        if not usable:
            continue
        tried += 1
        q, _ = simplex_quality(sample)
        ratio = q.min() / q_r
        worst = min(worst, ratio)
        violated += ratio < 1 - 1e-9
    return tried, violated, worst


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=400)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    print("| zones | simplices sampled | with a combination below alpha*Q | worst min quality / (alpha Q) |")
    print("|---|---|---|---|")
    for zones in ("proven", "paper", "nearer-normal"):
        tried, violated, worst = run(zones, args.trials, args.seed)
        print(f"| {zones} | {tried} | {violated} | {worst:.3f} |")


if __name__ == "__main__":
    main()
