"""``python -m fixture_core solve --glb OUT.glb`` and the progress bar on a terminal."""

from __future__ import annotations

import io
import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from fixture_core import cli, export
from fixture_core.shapes import grid_box
from tests.test_export import glb_face_colors


def _part(tmp_path):
    path = tmp_path / "box.stl"
    tri = grid_box((3, 2, 1), (6, 4, 2))
    trimesh.Trimesh(tri.reshape(-1, 3), np.arange(len(tri) * 3).reshape(-1, 3),
                    process=False).export(path)
    return path


@pytest.mark.slow  # a whole solve in a subprocess
def test_glb_option_writes_the_coloured_fixture(tmp_path):
    part, out, glb = _part(tmp_path), tmp_path / "r.json", tmp_path / "r.glb"
    p = subprocess.run([sys.executable, "-m", "fixture_core", "solve", str(part), "--restarts",
                        "2", "--target-candidates", "2000", "--json", str(out), "--glb",
                        str(glb)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    result = json.loads(out.read_text())
    scene = trimesh.load(glb, file_type="glb", process=False)
    surface = scene.geometry["contact_mesh"]
    assert len(surface.faces) == result["frame"]["candidate_count"]
    colors = glb_face_colors(surface)
    palette = export.contact_colors(len(result["fixture"]["contacts"]))
    for region in result["icr"]["regions"]:
        assert (colors[region["candidates"]] == palette[region["contact"]]).all()
    for i in range(len(result["fixture"]["contacts"])):
        assert f"contact_{i}" in scene.graph.nodes and f"contact_{i}_arrow" in scene.graph.nodes
    # Not a terminal: no progress bar in the captured stderr, only the summary line.
    assert "starts" not in p.stderr and p.stderr.strip().startswith("quality")


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_on_a_terminal_counts_the_starts(tmp_path, monkeypatch):
    part = _part(tmp_path)
    err = _Terminal()
    monkeypatch.setattr(sys, "stderr", err)
    monkeypatch.setattr(cli._Progress, "MIN_INTERVAL_S", 0.0)  # draw every update
    seen = []
    original = cli._Progress.__call__

    def spy(self, phase, iteration, best):
        out = original(self, phase, iteration, best)
        seen.append((phase, self.starts))
        return out

    monkeypatch.setattr(cli._Progress, "__call__", spy)
    code = cli.main(["solve", str(part), "--restarts", "3", "--target-candidates", "2000",
                     "--no-upper-bound", "--json", str(tmp_path / "r.json")])
    assert code == 0
    text = err.getvalue()
    assert "/3 starts" in text and "best Q" in text
    counts = [n for _, n in seen]
    assert counts == sorted(counts) and counts[-1] == 3   # never backwards, all starts done
    assert all(n < 3 for phase, n in seen if phase in ("search", "optimize"))
    assert text.split("\r")[-1].startswith("quality")  # the bar cleared its line
