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
