"""SHA-256 of every Part, contact-set and result field on 25 sources, before and after a change.

A speed change to loading or solving must leave every output identical to the bit. This
script loads each source, builds its default contact set and (for some) solves it, and
hashes every array and the JSON of every table:

- Part: ``mesh.vertices``, ``mesh.faces``, ``face_map``, ``offerable``, ``body_of``,
  ``center_of_mass``, ``volume``, ``size``, ``summary()`` (body table and warnings
  included), ``edge_pairs`` and the corner columns (``Part.corners``, or None);
- contact set: every array, the adjacency's CSR arrays, ``max_edge``, the corner columns;
- result: ``to_dict()`` less its ``stats``, and the stats' iteration counts.

Sources: the shared meshes (when ``../shared/meshes`` is there), the native 1,000,000-
triangle box, the 12-triangle 3 x 2 x 1 and unit boxes and generated soups (winding
inconsistent, inverted, open, three bodies one inverted, duplicate and degenerate
triangles, 500 random bodies, a jittered sphere of 30 bodies, a scaled and moved box, two
boxes sharing a vertex, a stray zero-area face, a manifold3d union and difference with
several bodies, a 300,000-triangle soup of shuffled boxes, a 60,000-triangle open,
inconsistently wound soup with duplicate and zero-area triangles); the refined 1,048,576-candidate
3 x 2 x 1 box is solved too.

Usage:
  .venv/bin/python bench/fingerprint.py --out after.json            this tree
  .venv/bin/python bench/fingerprint.py --compare main              REV in a temporary
                                                                   worktree, then this
                                                                   tree; lists differences
  .venv/bin/python bench/fingerprint.py --against before.json       against a saved run
  .venv/bin/python bench/fingerprint.py --quick ...                 without the 1M sources
  .venv/bin/python bench/fingerprint.py --compiled on|off ...       this tree's compiled load
                                                                   passes for every mesh or
                                                                   for none (default: auto)
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "meshes"
SOLVE = dict(restarts=2, kicks=3, seed=1)
BIG_SOLVE = dict(restarts=1, kicks=0, upper_bound=False)


def _h(x) -> str:
    """SHA-256 of an array (dtype, shape and bytes) or of a value's JSON."""
    d = hashlib.sha256()
    if x is None:
        d.update(b"None")
    elif isinstance(x, np.ndarray):
        d.update(f"{x.dtype.str}{x.shape}".encode())
        d.update(np.ascontiguousarray(x).tobytes())
    else:
        d.update(json.dumps(x, sort_keys=True, default=repr).encode())
    return d.hexdigest()[:16]


def _corners(c) -> str:
    return _h(None) if c is None else _h(np.stack([np.stack(k) for k in c.c]))


def _soups() -> dict:
    import trimesh

    from fixture_core.shapes import paper_box

    rng = np.random.default_rng(5)
    box = trimesh.creation.box((3.0, 2.0, 1.0)).triangles
    cube = trimesh.creation.box().triangles
    out = {}
    flipped = paper_box(3422)
    flipped[::7] = flipped[::7, ::-1]
    out["inconsistent"] = flipped
    out["inverted"] = paper_box(3422)[:, ::-1]
    out["open"] = paper_box(3422)[:-40]
    out["three_bodies_one_inverted"] = np.concatenate(
        [box, cube[:, ::-1] + 5.0, trimesh.creation.icosphere(2).triangles - 5.0])
    out["degenerate_duplicate"] = np.concatenate(
        [box, box[[2, 5]], box[[3]][:, ::-1], [[[0, 0, 0], [1, 0, 0], [2, 0, 0]]],
         [[box[0, 0], box[0, 0], box[0, 1]]]])
    shifts = rng.uniform(-50, 50, (500, 1, 1, 3))
    out["soup_500_bodies"] = (cube[None] * rng.uniform(0.1, 1, (500, 1, 1, 1))
                              + shifts).reshape(-1, 3, 3)[rng.permutation(500 * 12)]
    sphere = trimesh.creation.icosphere(2).triangles
    jitter = np.concatenate([sphere + 4.0 * i + rng.uniform(-1, 1, sphere.shape) * 1e-11
                             for i in range(30)])
    out["jittered_spheres_30"] = jitter
    out["scaled_moved_box"] = paper_box(1000) * 1e3 + np.array([1e4, -2e4, 3e4])
    out["boxes_sharing_vertex"] = np.concatenate([cube, cube + 1.0])
    out["stray_zero_area"] = np.concatenate([box, [[box[0, 0], box[0, 1],
                                                    (box[0, 0] + box[0, 1]) / 2]]])
    try:
        import manifold3d as m3d

        a = m3d.Manifold.cube((3, 2, 1), True)
        holes = m3d.Manifold.cylinder(3, 0.3, 0.3, 32, True)
        frame = a - holes - holes.translate((1, 0, 0))
        far = m3d.Manifold.sphere(0.7, 48).translate((6, 0, 0))
        apart = m3d.Manifold.cube((1, 1, 1)).translate((-6, 0, 0))
        for name, m in (("manifold_union_3_bodies", frame + far + apart),
                        ("manifold_difference", a - m3d.Manifold.sphere(0.9, 64))):
            mesh = m.to_mesh()
            v, f = np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts)
            out[name] = v.astype(np.float64)[f]
    except ImportError:
        pass
    many = np.concatenate([paper_box(20_000) + 4.0 * i for i in range(15)])
    out["boxes_300k_shuffled"] = many[rng.permutation(len(many))]
    big = paper_box(60_000)
    big[1::3] = big[1::3, ::-1]
    zero = big[:20].copy()
    zero[:, 2] = (zero[:, 0] + zero[:, 1]) / 2
    messy = np.concatenate([big[100:], big[200:250], zero])
    out["messy_60k_open"] = messy[rng.permutation(len(messy))]
    return out


def _sources(quick: bool) -> dict:
    import trimesh

    from fixture_core.shapes import paper_box

    out = {p.stem: p for p in sorted(SHARED.glob("*.stl"))} if SHARED.is_dir() else {}
    out["box_3x2x1"] = trimesh.creation.box((3.0, 2.0, 1.0)).triangles
    out["box_unit"] = trimesh.creation.box().triangles
    out.update(_soups())
    if not quick:
        out["native_1M"] = paper_box(1_000_000)
    return out


def _part_fields(part) -> dict:
    return {
        "vertices": _h(np.asarray(part.mesh.vertices)), "faces": _h(np.asarray(part.mesh.faces)),
        "face_map": _h(part.face_map), "offerable": _h(part.offerable),
        "body_of": _h(part.body_of), "center_of_mass": _h(part.center_of_mass),
        "volume": _h(part.volume), "size": _h(part.size), "summary": _h(part.summary()),
        "edge_pairs": _h(part.edge_pairs), "corners": _corners(part.corners),
    }


def _contact_fields(cs) -> dict:
    adj = cs.adjacency.tocsr()
    out = {k: _h(getattr(cs, k)) for k in ("vertices", "faces", "points", "normals", "areas",
                                           "source_face", "offerable")}
    out.update(adj_indptr=_h(adj.indptr), adj_indices=_h(adj.indices), adj_data=_h(adj.data),
               adj_shape=_h(list(adj.shape)), max_edge=_h(cs.max_edge),
               corners=_corners(cs.corners))
    return out


def _result_fields(r) -> dict:
    d = r.to_dict()
    stats = d.pop("stats", {})
    return {"result": _h(d), "iterations": _h(stats.get("iterations"))}


def _child(quick: bool, compiled: str) -> dict:
    import trimesh

    import fixture_core as fc
    from fixture_core.contacts import build_contact_set

    out = {"_fixture_core": str(Path(fc.__file__).parent)}
    try:
        from fixture_core import merge
    except ImportError:  # a revision before the compiled load passes
        merge = None
    if merge is not None and compiled != "auto":
        import numba  # noqa: F401  (the compiled passes need it loaded)

        merge.COMPILED_MIN_TRIANGLES = 0 if compiled == "on" else 2**62
        try:
            from fixture_core import compiled as compiled_module

            compiled_module.COMPILED_MIN_ROWS = 0 if compiled == "on" else 2**62
        except ImportError:  # before the compiled solve passes
            pass
    out["_compiled"] = compiled if merge is not None else "none"
    solved = {"idler_riser", "cube_7_8", "nist_ctc05", "open", "three_bodies_one_inverted",
              "manifold_union_3_bodies", "box_3x2x1"}
    for name, src in _sources(quick).items():
        part = fc.load_part(src)
        rec = {f"part.{k}": v for k, v in _part_fields(part).items()}
        big = part.file_triangles > 200_000
        rec.update({f"contacts.{k}": v for k, v in _contact_fields(
            build_contact_set(part)).items()})
        if name in solved or name == "native_1M":
            kw = BIG_SOLVE if big else SOLVE
            rigid = {"bodies": "rigid"} if part.bodies > 1 else {}
            rec.update({f"solve.{k}": v for k, v in _result_fields(
                fc.solve(part, **kw, **rigid)).items()})
        out[name] = rec
    if not quick:
        part = fc.load_part(trimesh.creation.box((3.0, 2.0, 1.0)))
        cs = build_contact_set(part, target_candidates=1_048_576)
        rec = {f"contacts.{k}": v for k, v in _contact_fields(cs).items()}
        rec.update({f"solve.{k}": v for k, v in _result_fields(
            fc.solve(part, target_candidates=1_048_576, **BIG_SOLVE)).items()})
        out["refined_1048576"] = rec
    return out


def _run(tree: Path, quick: bool, compiled: str = "auto") -> dict:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(tree))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--compiled", compiled] + (
        ["--quick"] * quick)
    done = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(done.stderr)
    return json.loads(done.stdout.strip().splitlines()[-1])


def _diff(before: dict, after: dict) -> list[str]:
    lines = []
    for name in sorted(set(before) | set(after)):
        if name.startswith("_"):
            continue
        a, b = before.get(name, {}), after.get(name, {})
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                lines.append(f"{name}: {k} differs")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare", metavar="REV")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--against", type=Path, help="compare with a file --out wrote")
    ap.add_argument("--before-out", type=Path, help="with --compare: write REV's hashes here")
    ap.add_argument("--quick", action="store_true", help="leave out the 1M sources")
    ap.add_argument("--compiled", choices=("auto", "on", "off"), default="auto",
                    help="this tree's load and solve passes: compiled for every mesh (on), "
                         "for none (off), or as they choose (auto)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_child(args.quick, args.compiled)))
        return
    after = _run(ROOT, args.quick, args.compiled)
    if args.out:
        args.out.write_text(json.dumps(after, indent=1))
    sources = [k for k in after if not k.startswith("_")]
    fields = sum(len(after[k]) for k in sources)
    print(f"{len(sources)} sources, {fields} fields ({after['_fixture_core']}, compiled load "
          f"passes: {after['_compiled']})")
    if args.against:
        before = json.loads(args.against.read_text())
        lines = _diff(before, after)
        print(f"against {args.against}: " + ("\n".join(lines) if lines else "all identical"))
        if lines:
            raise SystemExit(1)
    if args.compare:
        where = Path(tempfile.mkdtemp(prefix="fingerprint-"))
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(where),
                        args.compare], check=True, capture_output=True)
        try:
            before = _run(where, args.quick)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                            str(where)], capture_output=True)
        if args.before_out:
            args.before_out.write_text(json.dumps(before, indent=1))
        print(f"against {args.compare} ({before['_fixture_core']}):")
        lines = _diff(before, after)
        print("\n".join(lines) if lines else "all identical")
        if lines:
            raise SystemExit(1)


if __name__ == "__main__":
    main()
