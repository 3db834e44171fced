"""Size targets of issue 13: large contact sets and a fast load (results go to BENCHMARKS.md).

Four cases, each in a fresh process (OPENBLAS_NUM_THREADS=1), timed end to end (wall, and
the process's CPU time, which a busy machine inflates less) with its peak RSS
(``ru_maxrss`` of that process, interpreter and libraries included). The refined and native
cases first solve a 12-triangle box outside the clock, so that the swap kernel is compiled
(numba caches it beside the source: a fresh checkout, such as the --compare worktree,
would otherwise pay its compilation inside the clock), and the compiled load and solve
passes (fixture_core.loadkernel, passkernel) are imported, as a worker's forkserver
preloads them:

  refined   ``trimesh.creation.box((3, 2, 1))`` (12 triangles, the paper's 3 x 2 x 1
            parallelepiped) refined to ``target_candidates = 1_048_576``; load_part +
            solve(restarts=1, kicks=0, upper_bound=False). Target: <= 2.5 s, <= 1 GiB.
            (A cube's 12 equal triangles refine to 12 x 4^k only, 786,432 at this
            target; the 3 x 2 x 1 box reaches exactly 1,048,576.)
  native    a box meshed with 1,000,000 triangles (``fixture_core.shapes.paper_box``),
            taken as it is: the default ``target_candidates`` (20,000) is below the input's
            count, so ``max_edge`` is inf and the candidates are the input triangles.
            load_part + the same solve. Target: <= 2 s. The triangles are generated
            before the clock starts (they stand for a parsed file).
  load      ``load_part("../shared/meshes/nist_ctc05.stl")`` (66,896 triangles), the file
            read included: the first call and the best of --repeat. Target: <= 0.1 s.
  inspect   ``load_part`` of the 1,000,000-triangle box written as a binary STL (what an
            upload's inspection does): seconds, and the peak address space per triangle
            (VmPeak less the interpreter's before the call), against the service's
            ``INSPECT_BYTES_PER_TRIANGLE`` = 1000.

Usage:
  .venv/bin/python bench/bench_size.py                 current figures
  .venv/bin/python bench/bench_size.py --compare main  before (REV, checked out in a
                                                       temporary worktree) and after
  .venv/bin/python bench/bench_size.py --no-thp        the same without numpy's huge-page
                                                       advice (NUMPY_MADVISE_HUGEPAGE=0)
  .venv/bin/python bench/bench_size.py --cold-kernels  the compiled load and solve passes
                                                       loaded inside the clock (numba and the
                                                       search kernels are loaded before it)
The machine is shared: the load average is printed before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NIST = ROOT.parent / "shared" / "meshes" / "nist_ctc05.stl"
CASES = ("refined", "native", "load", "inspect")
SOLVE = dict(restarts=1, kicks=0, upper_bound=False)
#: The refined case's box: 1,048,576 candidates at the 1,048,576 target (a cube gives 786,432).
REFINED_EXTENTS = (3.0, 2.0, 1.0)
TARGETS = {"refined": (2.5, 1024), "native": (2.0, None), "load": (0.1, None),
           "inspect": (None, None)}


def _child(case: str, repeat: int, cold_kernels: bool = False) -> dict:
    import numpy as np  # imported before the clock, as in a worker
    import trimesh

    import fixture_core as fc

    out = {"case": case, "fixture_core": str(Path(fc.__file__).parent)}
    if case in ("refined", "native"):
        # A worker's steady state: the swap kernel compiled (numba caches it next to the
        # source, so a fresh checkout would otherwise pay the compilation inside the clock).
        fc.solve(fc.load_part(trimesh.creation.box()), target_candidates=200, **SOLVE)
        try:
            # The compiled load passes, which a worker's forkserver preloads with the
            # search kernels (absent before them: a --compare revision may not have them).
            if not cold_kernels:
                import fixture_core.loadkernel  # noqa: F401
                import fixture_core.passkernel  # noqa: F401
        except ImportError:
            pass
    if case == "refined":
        mesh = trimesh.creation.box(REFINED_EXTENTS)
        t, cpu = time.perf_counter(), time.process_time()
        part = fc.load_part(mesh)
        r = fc.solve(part, target_candidates=1_048_576, **SOLVE)
        out.update(seconds=time.perf_counter() - t, candidates=len(r.contact_set),
                   phases=r.stats["seconds"], quality=r.quality)
    elif case == "native":
        from fixture_core.shapes import paper_box

        tri = paper_box(1_000_000)
        t, cpu = time.perf_counter(), time.process_time()
        part = fc.load_part(tri)
        loaded, loaded_cpu = time.perf_counter(), time.process_time()
        r = fc.solve(part, **SOLVE)
        out.update(seconds=time.perf_counter() - t, load_part=loaded - t,
                   load_part_cpu=loaded_cpu - cpu,
                   candidates=len(r.contact_set), phases=r.stats["seconds"], quality=r.quality)
    elif case == "inspect":
        from fixture_core.shapes import paper_box

        tri = paper_box(1_000_000)
        records = np.zeros(len(tri), [("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("a", "<u2")])
        records["v"] = tri
        path = Path(tempfile.mkdtemp(prefix="bench-size-")) / "box.stl"
        path.write_bytes(b"\0" * 80 + np.uint32(len(tri)).tobytes() + records.tobytes())
        del tri, records
        base = _vm_peak()
        t, cpu = time.perf_counter(), time.process_time()
        part = fc.load_part(path)
        out.update(seconds=time.perf_counter() - t, triangles=part.file_triangles,
                   bytes_per_triangle=(_vm_peak() - base) / part.file_triangles)
        path.unlink()
    else:
        times, cpus = [], []
        for _ in range(repeat):
            t, cpu = time.perf_counter(), time.process_time()
            part = fc.load_part(NIST)
            times.append(time.perf_counter() - t)
            cpus.append(time.process_time() - cpu)
        out.update(seconds=min(times), first=times[0], times=times, cpu_seconds=min(cpus),
                   first_cpu=cpus[0], triangles=part.file_triangles)
    out.setdefault("cpu_seconds", time.process_time() - cpu)
    out["max_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def _vm_peak() -> int:
    """Peak address space of this process, bytes (Linux)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmPeak:"):
            return int(line.split()[1]) * 1024
    return 0


def _run(case: str, tree: Path, repeat: int, no_thp: bool = False,
         cold_kernels: bool = False) -> dict:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(tree))
    if no_thp:
        # numpy asks the kernel for transparent huge pages on every array of 4 MiB or more
        # (madvise); where THP defrag is "madvise", each such fault may compact memory
        # synchronously, which on this VM costs about 1 s of system time per 1M case.
        env["NUMPY_MADVISE_HUGEPAGE"] = "0"
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", case, "--repeat", str(repeat)]
    cmd += ["--cold-kernels"] * cold_kernels
    done = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True)
    if done.returncode:
        return {"case": case, "error": done.stderr.strip().splitlines()[-1:]}
    return json.loads(done.stdout.strip().splitlines()[-1])


def _cell(d: dict) -> str:
    if "error" in d:
        return f"failed: {d['error']}"
    s = f"{d['seconds']:.3f} s (CPU {d['cpu_seconds']:.3f} s), {d['max_rss_mib']:.0f} MiB"
    if d["case"] == "inspect":
        s += f", {d['bytes_per_triangle']:.0f} B per triangle (VmPeak)"
    elif d["case"] == "load":
        s += f" (first call {d['first']:.3f} s, CPU {d.get('first_cpu', 0):.3f} s)"
    else:
        p = d["phases"]
        s += (f"; {d['candidates']} candidates; contact set {p['contact_set']:.2f}, "
              f"feasibility {p['feasibility']:.2f}, search {p['search']:.2f}, optimize "
              f"{p['optimize']:.2f}, regions {p['regions']:.2f}")
        if "load_part" in d:
            s += f", load_part {d['load_part']:.2f} (CPU {d.get('load_part_cpu', 0):.2f})"
    return s


def _worktree(rev: str) -> Path:
    where = Path(tempfile.mkdtemp(prefix="bench-size-"))
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(where), rev],
                   check=True, capture_output=True)
    return where


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare", metavar="REV", help="also measure this revision (before)")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--repeat", type=int, default=5, help="load_part calls in the load case")
    ap.add_argument("--no-thp", action="store_true",
                    help="run the cases with NUMPY_MADVISE_HUGEPAGE=0 (no huge-page advice)")
    ap.add_argument("--cold-kernels", action="store_true",
                    help="do not import the compiled load and solve passes before the clock "
                         "(as a process that has loaded only the search kernels)")
    ap.add_argument("--child", choices=CASES, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_child(args.child, args.repeat, args.cold_kernels)))
        return
    cases = [c for c in args.cases.split(",") if c]
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} "
          f"({os.cpu_count()} CPUs){'; NUMPY_MADVISE_HUGEPAGE=0' if args.no_thp else ''}")
    trees = [("current", ROOT)]
    old = None
    if args.compare:
        old = _worktree(args.compare)
        trees.insert(0, (f"before ({args.compare})", old))
    try:
        results = {name: {c: _run(c, tree, args.repeat, args.no_thp, args.cold_kernels)
                          for c in cases}
                   for name, tree in trees}
    finally:
        if old is not None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)],
                           capture_output=True)
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
    print("| case | target | " + " | ".join(name for name, _ in trees) + " |")
    print("|---|---|" + "---|" * len(trees))
    for c in cases:
        sec, mib = TARGETS[c]
        target = (f"<= {sec} s" if sec else "(memory per triangle)") + (
            f", <= {mib} MiB" if mib else "")
        print(f"| {c} | {target} | " + " | ".join(_cell(results[n][c]) for n, _ in trees) + " |")


if __name__ == "__main__":
    main()
