"""How well fixture_core.check_job predicts a job before it runs (results go to BENCHMARKS.md).

Sections (all by default):
  candidates  per mesh (the shared meshes, a 30 x 20 x 10 box, an icosphere) and max_edge =
              size / 10 ... size / 300: the real contact-mesh size (``refine``) against
              ``predict_candidates``, and the same for target_candidates 5k, 20k, 100k
  memory      one process per job on the box: peak address space (VmPeak, what RLIMIT_AS
              limits) and result JSON bytes against the prediction, and bytes per region
              member

Usage: .venv/bin/python bench/bench_job_size.py [--sections candidates,memory] [--quick]
(``--quick``: three edge lengths, no shared meshes, the two smallest memory jobs.)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import trimesh  # noqa: E402

import fixture_core as fc  # noqa: E402
from fixture_core.contacts import build_contact_set, refine  # noqa: E402
from fixture_core.params import predict_candidates  # noqa: E402

SHARED = ROOT.parent / "shared" / "meshes"
BOX = (30, 20, 10)
#: Refinements beyond this many triangles are skipped (they take minutes and gigabytes).
MAX_REFINED = 2_500_000

MEMORY_JOBS = [
    {"target_candidates": 20_000},
    {"target_candidates": 20_000, "contacts": 20, "alpha": 0.01},
    {"target_candidates": 20_000, "contacts": 64, "alpha": 0.01},
    {"target_candidates": 60_000},
    {"target_candidates": 200_000},
    {"target_candidates": 60_000, "contacts": 64, "alpha": 0.01},
]


def _parts(quick: bool):
    parts = [("box30x20x10", fc.load_part(trimesh.creation.box(BOX))),
             ("icosphere4", fc.load_part(trimesh.creation.icosphere(4)))]
    if not quick and SHARED.is_dir():
        parts = [(p.name, fc.load_part(p)) for p in sorted(SHARED.glob("*.stl"))] + parts
    return parts


def candidates(quick: bool) -> None:
    divs = (10, 30, 100) if quick else (10, 14, 20, 30, 45, 70, 100, 150, 220, 300)
    ratios, target_ratios = [], []
    print("| mesh | triangles | max_edge | real | predicted | predicted / real |")
    print("|---|---|---|---|---|---|")
    for name, part in _parts(quick):
        measure = fc.PartMeasure.of(part)
        for div in divs:
            h = part.size / div
            if predict_candidates(measure, h, 0) > 2 * MAX_REFINED:
                break
            real = len(refine(part.mesh.vertices, part.mesh.faces, h)[1])
            pred = predict_candidates(measure, h, 0)
            ratios.append(pred / real)
            print(f"| {name} | {measure.triangles} | size/{div} | {real} | {pred} | "
                  f"{pred / real:.2f} |")
        for target in (5000, 20_000, 100_000):
            real = len(build_contact_set(part, None, target))
            target_ratios.append(predict_candidates(measure, None, target) / real)
    r, t = np.array(ratios), np.array(target_ratios)
    print(f"\nmax_edge: predicted/real {r.min():.2f}-{r.max():.2f}, rms log factor "
          f"{np.exp(np.sqrt(np.mean(np.log(r) ** 2))):.2f} ({len(r)} cases); "
          f"target_candidates: {t.min():.2f}-{t.max():.2f} ({len(t)} cases)")


_CHILD = r"""
import json, sys
import trimesh, fixture_core as fc
def vm(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1]) * 1024
kw = json.loads(sys.argv[1])
part = fc.load_part(trimesh.creation.box(BOX_EXTENTS))
est = fc.check_job(kw, fc.PartMeasure.of(part))
r = fc.solve(part, **kw)
text = json.dumps(r.to_dict(), separators=(",", ":"))
regs = r.to_dict()["icr"]["regions"]
members = sum(len(x["candidates"]) for x in regs)
reg_bytes = len(json.dumps(regs, separators=(",", ":")))
print(json.dumps({"N": len(r.contact_set), "peak_vm": vm("VmPeak"), "bytes": len(text),
                  "members": members, "reg_bytes": reg_bytes, "est": est.to_dict()}))
"""


def memory(quick: bool) -> None:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    print("| job | candidates | peak VmPeak MB | predicted MB | ratio | result bytes | "
          "predicted (worst) | B per member |")
    print("|---|---|---|---|---|---|---|---|")
    for job in MEMORY_JOBS[:2] if quick else MEMORY_JOBS:
        kw = {"restarts": 1, "kicks": 0, "upper_bound": False, **job}
        child = f"BOX_EXTENTS = {BOX!r}\n" + _CHILD
        out = subprocess.run([sys.executable, "-c", child, json.dumps(kw)], env=env,
                             capture_output=True, text=True, check=True, cwd=ROOT)
        m = json.loads(out.stdout.strip().splitlines()[-1])
        est = m["est"]
        print(f"| {job} | {m['N']} | {m['peak_vm'] / 2**20:.0f} | "
              f"{est['memory_bytes'] / 2**20:.0f} | {est['memory_bytes'] / m['peak_vm']:.2f} | "
              f"{m['bytes']} | {est['result_bytes']} | "
              f"{m['reg_bytes'] / max(m['members'], 1):.1f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", default="candidates,memory")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    for section in args.sections.split(","):
        print(f"\n## {section}\n")
        {"candidates": candidates, "memory": memory}[section](args.quick)


if __name__ == "__main__":
    main()
