"""What exact ``min_distance`` between regions costs: the regions phase with and without it.

One solve per line (``restarts=2, kicks=5, upper_bound=False``) on two shared meshes; prints
the regions phase, the whole solve, the quality, the fixtures the regions hold and the
refinement rounds. Run it from another checkout's root with ``PYTHONPATH=.`` to compare.

Usage: .venv/bin/python bench/spacing_cost.py
"""

from __future__ import annotations

from pathlib import Path

import fixture_core as fc

MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def main():
    for name, md in [("nist_ctc03.stl", 30.0), ("featuretype.stl", 0.6)]:
        path = MESHES / name
        if not path.is_file():
            print(f"{name}: not found in {MESHES}")
            continue
        data = path.read_bytes()
        for d in (0.0, md):
            r = fc.solve(data, min_distance=d, upper_bound=False, restarts=2, kicks=5)
            s = r.stats["seconds"]
            print(f"{name} min_distance={d:g}: regions {s['regions']:.3f} s, total "
                  f"{s['total']:.3f} s, Q {r.fixture.quality:.4f}, fixtures "
                  f"{r.icr.fixture_count}, refinement rounds "
                  f"{r.stats['iterations']['region_refinement_rounds']}")


if __name__ == "__main__":
    main()
