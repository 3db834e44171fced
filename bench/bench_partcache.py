"""The per-mesh cache: what the upper limit costs a job on a mesh solved before, and the value.

One command (quiet machine, one process):

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/bench_partcache.py

For each part (the shared meshes when ``../shared/meshes`` exists, else a generated box),
solves ``SEEDS`` seeds with the default parameters (upper limit on) three ways and prints the
upper-limit phase's seconds and the reported limit: without a cache (each job solves the
limit over its candidates' torque box), the first job with a cache (solved once over the
allowed surface's box and stored) and the later jobs (read from the cache).
"""

from __future__ import annotations

import statistics
import sys
from pathlib import Path

import trimesh

import fixture_core as fc

SEEDS = (0, 1, 2, 3)
SHARED = Path(__file__).resolve().parents[1] / ".." / "shared" / "meshes"


def parts():
    if SHARED.is_dir():
        for path in sorted(SHARED.glob("*.stl")):
            yield path.stem, fc.load_part(path)
    else:
        yield "box_3x1x2", fc.load_part(trimesh.creation.box((3.0, 1.0, 2.0)))


def main(names: list[str]) -> None:
    print("| part | no cache: upper s (median) | limit (seed 0) | first with cache: upper s "
          "| limit | later: upper s (median) | limit | source |")
    print("|---|---|---|---|---|---|---|---|")
    for name, part in parts():
        if names and name not in names:
            continue
        plain = [fc.solve(part, seed=s).to_dict() for s in SEEDS]
        cache: dict = {}
        cached = [fc.solve(part, seed=s, cache=cache).to_dict() for s in SEEDS]
        up = lambda d: d["stats"]["seconds"]["upper_bound"]  # noqa: E731
        later = cached[1:]
        print(f"| {name} | {statistics.median(up(d) for d in plain):.3f} "
              f"| {plain[0]['upper_bound']:.5f} | {up(cached[0]):.3f} "
              f"| {cached[0]['upper_bound']:.5f} "
              f"| {statistics.median(up(d) for d in later):.4f} "
              f"| {later[-1]['upper_bound']:.5f} "
              f"| {','.join(sorted({d['stats']['upper_bound']['source'] for d in later}))} |",
              flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
