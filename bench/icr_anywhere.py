"""Do the ICRs hold anywhere on their triangles, or only at the triangles' centroids?

A locator is placed at a point, not at a contact-mesh centroid. For each part this solves
once (default parameters but no upper bound), then builds the regions of the same fixture
two ways and samples fixtures from each, every contact a random point of a random member
triangle (every other sample at one of its corners):

  centroids  membership decided at the centroids only (``contact_regions`` without
             ``triangles``; what the solver did before 2026-12-13)
  corners    membership decided at the three corners (the solver's default now); on a seed
             triangle that is not ``seed_whole`` only the contact point itself is used

and reports the promised floor ``alpha * Q``, the smallest sampled quality (Qhull), how many
samples fell below the floor, and the region sizes.

Usage: .venv/bin/python bench/icr_anywhere.py [--samples 2000] [--target-candidates 20000]
       [--alpha 0.75]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import fixture_core as fc  # noqa: E402
from fixture_core.regions import contact_regions  # noqa: E402
from fixture_core.shapes import paper_box  # noqa: E402
from fixture_core.wrench import TriangleWrenches, wrenches  # noqa: E402

SHARED = ROOT.parent / "shared" / "meshes"


def sample(cs, Wf, members, seed_whole, c, L, samples, rng) -> np.ndarray:
    n = len(Wf)
    combos = np.repeat(Wf[None], samples, axis=0)
    for j in range(n):
        m = members[j]
        pick = rng.choice(m, samples)
        bary = rng.dirichlet(np.ones(3), samples)
        corner = np.arange(samples) % 2 == 1
        bary[corner] = np.eye(3)[rng.integers(0, 3, corner.sum())]
        if seed_whole is not None and not seed_whole[j]:
            bary[pick == m[0]] = 1.0 / 3.0
        p = np.einsum("sk,skd->sd", bary, cs.vertices[cs.faces[pick]])
        combos[:, j] = wrenches(p, cs.normals[pick], c, L)
    return np.array([fc.hull_quality(w)[0] for w in combos])


def run(label, source, samples, target_candidates, alpha):
    r = fc.solve(source, target_candidates=target_candidates, alpha=alpha, upper_bound=False)
    d = r.to_dict()
    cs = r.contact_set
    c, L = np.asarray(d["frame"]["center_of_mass"]), d["frame"]["torque_scale"]
    Wc = wrenches(cs.points, cs.normals, c, L)
    seeds = np.array([x["candidate"] for x in d["fixture"]["contacts"]])
    Wf = Wc[seeds]
    movable = np.ones(len(seeds), bool)
    rows = []
    for mode in ("centroids", "corners"):
        tri = TriangleWrenches(cs.vertices, cs.faces, cs.normals, c, L) if mode == "corners" \
            else None
        reg = contact_regions(Wc, Wf, movable, seeds, cs.offerable.copy(), cs.adjacency,
                              alpha, triangles=tri)
        q = sample(cs, Wf, reg.members, reg.seed_whole if tri is not None else None, c, L,
                   samples, np.random.default_rng(0))
        sizes = [len(m) for m in reg.members]
        whole = "-" if tri is None else f"{sum(reg.seed_whole)}/7"
        rows.append((label, mode, len(cs), reg.min_quality, q.min(),
                     int((q < reg.min_quality * (1 - 1e-9)).sum()), sizes, whole))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--target-candidates", type=int, default=20_000)
    ap.add_argument("--alpha", type=float, default=0.75)
    args = ap.parse_args(argv)
    parts = [("paper box (3,422 triangles)", paper_box(3422))]
    if SHARED.is_dir():
        parts += [(p.name, p) for p in sorted(SHARED.glob("*.stl"))]
    else:
        print(f"(no {SHARED}: only the generated box)")
    print(f"\nalpha {args.alpha}, target_candidates {args.target_candidates}, "
          f"{args.samples} sampled fixtures per row (half with contacts at triangle corners)\n")
    print("| part | membership | candidates | floor alpha*Q | min sampled | below floor | "
          "region sizes | seed triangles whole |")
    print("|---|---|---|---|---|---|---|---|")
    for label, source in parts:
        for row in run(label, source, args.samples, args.target_candidates, args.alpha):
            name, mode, n, floor, qmin, bad, sizes, whole = row
            print(f"| {name} | {mode} | {n} | {floor:.4f} | {qmin:.4f} | {bad} | "
                  f"{sizes} | {whole} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
