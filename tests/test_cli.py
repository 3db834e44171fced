"""python -m fixture_core solve: JSON out, summary on stderr, exit codes 0 / 2 / 3."""

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from fixture_core.shapes import grid_box


def run(*args):
    return subprocess.run([sys.executable, "-m", "fixture_core", *args], capture_output=True, text=True, timeout=300)


@pytest.mark.slow  # a whole solve, upper limit included, in a subprocess
def test_solve_writes_json_and_contact_mesh(tmp_path):
    part = tmp_path / "box.stl"
    tri = grid_box((3, 2, 1), (6, 4, 2))
    trimesh.Trimesh(tri.reshape(-1, 3), np.arange(len(tri) * 3).reshape(-1, 3)).export(part)
    out, cm = tmp_path / "r.json", tmp_path / "cm.stl"
    p = run("solve", str(part), "--restarts", "2", "--fixed", "0", "--json", str(out), "--contact-mesh", str(cm))
    assert p.returncode == 0, p.stderr
    d = json.loads(out.read_text())
    assert d["fixture"]["form_closure"] and d["fixture"]["contacts"][0]["fixed"]
    assert "quality" in p.stderr.splitlines()[-1]
    mesh = trimesh.load(cm)
    assert len(mesh.faces) == d["frame"]["candidate_count"]


def test_stdout_json(tmp_path):
    part = tmp_path / "box.stl"
    trimesh.creation.box((3, 2, 1)).export(part)
    p = run("solve", str(part), "--restarts", "1", "--no-upper-bound", "--target-candidates", "500")
    assert p.returncode == 0 and json.loads(p.stdout)["upper_bound"] is None


def test_bad_input_exit_2(tmp_path):
    bad = tmp_path / "x.stl"
    bad.write_bytes(b"\x89PNG\r\n" + b"\0" * 100)
    p = run("solve", str(bad))
    assert p.returncode == 2 and "not an STL" in p.stderr
    p = run("solve", str(tmp_path / "missing.stl"))
    assert p.returncode == 2
    good = tmp_path / "box.stl"
    trimesh.creation.box().export(good)
    p = run("solve", str(good), "--alpha", "1")
    assert p.returncode == 2 and "alpha" in p.stderr


def test_no_fixture_exit_3(tmp_path):
    part = tmp_path / "box.stl"
    trimesh.creation.box((3, 2, 1)).export(part)
    p = run("solve", str(part), "--forbid-faces", "0,1,2,3,4,5,6,7,8,9")
    assert p.returncode == 3 and "no form-closure fixture exists" in p.stderr


def test_every_solve_parameter_is_an_option_with_help():
    import inspect

    from fixture_core.cli import _parser
    from fixture_core.solver import solve

    sub = next(a for a in _parser()._actions if a.dest == "command").choices["solve"]
    options = {a.dest: a for a in sub._actions}
    wanted = set(inspect.signature(solve).parameters) - {"source", "progress", "tolerances", "cache"}  # cache: a mapping, library only
    wanted -= {"forbidden"}  # --forbid-faces and --params
    assert wanted <= set(options), wanted - set(options)
    assert "forbid_faces" in options and "params" in options
    for dest in wanted | {"forbid_faces", "params"}:
        assert options[dest].help, dest


def test_params_file_as_in_post_jobs_and_flags_override(tmp_path):
    part = tmp_path / "box.stl"
    trimesh.creation.box((3, 2, 1)).export(part)
    params = tmp_path / "p.json"
    params.write_text(json.dumps({
        "mesh_id": "0" * 64, "time_limit_s": 10, "restarts": 3, "seed": 4,
        "target_candidates": 800, "upper_bound": False,
        "fixed": [{"point": [0.2, 0.1, 0.5]}],
        "forbidden": {"spheres": [{"center": [1.5, 1.0, 0.0], "radius": 0.4}],
                      "boxes": [{"min": [-2, -2, -0.6], "max": [-1.2, 0, 0.6]}], "cones": []},
    }))
    out = tmp_path / "r.json"
    p = run("solve", str(part), "--params", str(params), "--restarts", "2", "--json", str(out))
    assert p.returncode == 0, p.stderr
    d = json.loads(out.read_text())
    assert d["stats"]["restarts"] == 2 and d["stats"]["seed"] == 4  # flag over file, file kept
    fixed = [c for c in d["fixture"]["contacts"] if c["fixed"]]
    assert len(fixed) == 1 and np.allclose(fixed[0]["point"], [0.2, 0.1, 0.5])
    pts = np.array([c["point"] for c in d["fixture"]["contacts"] if not c["fixed"]])
    assert np.all(np.linalg.norm(pts - [1.5, 1.0, 0.0], axis=1) > 0.4)
    assert not np.any((pts[:, 0] <= -1.2) & (pts[:, 1] <= 0))
    assert d["upper_bound"] is None


def test_params_file_errors_exit_2(tmp_path):
    part = tmp_path / "box.stl"
    trimesh.creation.box().export(part)
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"restart": 3}))
    p = run("solve", str(part), "--params", str(params))
    assert p.returncode == 2 and "restart" in p.stderr and "unknown" in p.stderr
    params.write_text("{not json")
    p = run("solve", str(part), "--params", str(params))
    assert p.returncode == 2 and "--params" in p.stderr


def test_summary_prints_warning_codes_and_auto(tmp_path):
    part = tmp_path / "open.stl"
    tri = trimesh.creation.box((3, 2, 1)).triangles[:-1]
    trimesh.Trimesh(tri.reshape(-1, 3), np.arange(len(tri) * 3).reshape(-1, 3)).export(part)
    p = run("solve", str(part), "--restarts", "1", "--target-candidates", "500",
            "--no-upper-bound", "--contacts", "auto")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["warnings"][0]["code"] == "open_mesh"
    assert "warnings: open_mesh" in p.stderr.splitlines()[-1]
    assert d["contacts_tried"][0]["contacts"] == 7
