"""The time budget of solve(): the search stops at its deadline, the result stays true.

No timed assertion is tighter than the budget plus several seconds (a busy 2-core machine):
the promises checked are the stats and the result's validity, recomputed with Qhull.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest
import trimesh

import fixture_core as fc
from fixture_core import anytime, stages
from fixture_core.problem import Clock, Reporter, Settings
from tests import independent as ind

#: Slack on the wall time of a budgeted solve: generous, for a loaded CI machine.
SLACK_S = 10.0


@pytest.fixture(scope="module", autouse=True)
def warm_kernels():
    """Load numba and the cached search kernels before any budget runs, as a service worker
    has them (forkserver preload): on a loaded machine that import alone can take a 1 s
    budget, and the tests below check what the search does with its time, not the import."""
    fc.solve(fc.load_part(trimesh.creation.box()), target_candidates=200, time_budget_s=0.2,
             upper_bound=False)


def qhull_quality(result) -> float:
    return ind.hull_quality(ind.fixture_wrenches(result.to_dict()))


def test_budget_stops_the_search_and_keeps_a_valid_result(bracket_part):
    t0 = time.perf_counter()
    r = fc.solve(bracket_part, time_budget_s=0.5, restarts=1000, kicks=10_000)
    wall = time.perf_counter() - t0
    b = r.stats["budget"]
    assert b["seconds"] == 0.5 and b["reached"] is True
    # restarts=1000 cannot all run in half a second: the deadline stopped the starts.
    assert 1 <= b["starts"] < 1000 and b["kicks"] < 10_000
    assert r.fixture.form_closure
    assert qhull_quality(r) == pytest.approx(r.quality, abs=ind.QUALITY_TOL)
    assert r.icr.regions and r.upper_bound is not None and r.upper_bound >= r.quality
    assert wall < 0.5 + SLACK_S


def test_budget_runs_kicks_past_the_effort_settings(wedge_mesh):
    """With a budget, kicks go on until the deadline: more than kicks=1 on a small part."""
    r = fc.solve(wedge_mesh, time_budget_s=2.0, restarts=1, kicks=1, target_candidates=1500,
                 upper_bound=False)
    b = r.stats["budget"]
    assert b["reached"] is True and b["kicks"] > 1
    assert r.stats["iterations"]["kicks"] == b["kicks"]
    assert qhull_quality(r) == pytest.approx(r.quality, abs=ind.QUALITY_TOL)


def test_budget_without_kicks_makes_more_starts(wedge_mesh):
    r = fc.solve(wedge_mesh, time_budget_s=2.0, restarts=1, kicks=0, target_candidates=1500,
                 upper_bound=False)
    b = r.stats["budget"]
    assert b["kicks"] == 0 and b["starts"] > 1 and b["reached"] is True
    assert len(r.stats["iterations"]["search"]) == b["starts"] - len(r.stats["failed_restarts"])


def test_plain_solve_is_deterministic_and_says_no_budget(bracket_part):
    a = fc.solve(bracket_part, restarts=2, kicks=6, target_candidates=3000, upper_bound=False)
    b = fc.solve(bracket_part, restarts=2, kicks=6, target_candidates=3000, upper_bound=False)
    assert a.stats["budget"] == {"seconds": None, "reached": False, "starts": 2, "kicks": 6,
                                 "reserve_seconds": None}
    assert [c.candidate for c in a.fixture.contacts] == [c.candidate for c in b.fixture.contacts]
    assert a.quality == b.quality


@pytest.mark.parametrize("bad", [0, -1, math.nan, math.inf, 1e9, "1", True])
def test_budget_is_validated(bad):
    with pytest.raises(fc.InvalidParameterError) as err:
        fc.validate_params(time_budget_s=bad)
    assert err.value.details["parameter"] == "time_budget_s"


def test_random_seed_respects_fixed_forbidden_and_min_distance(box_part):
    forbidden_faces = list(range(0, 400))
    settings = Settings(target_candidates=2000, min_distance=0.3)
    problem = stages.prepare(box_part, settings, [1500, 3000], {"faces": forbidden_faces}, None,
                             Reporter(), Clock())
    rng = np.random.default_rng(0)
    for _ in range(5):
        init = anytime.random_seed(problem, problem.pool, rng)
        assert init is not None
        rows = init.contacts
        assert list(rows[:2]) == [problem.N, problem.N + 1]  # the fixed contacts, first
        free = rows[2:]
        assert np.isin(free, problem.pool).all() and len(set(free.tolist())) == 5
        faces = problem.cs.source_face[free]
        assert not np.isin(faces, forbidden_faces).any()
        p = problem.P[rows]
        d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(7) * 1e9
        assert d.min() >= 0.3
        W = problem.W[rows]
        assert ind.hull_quality(W) > 0  # form closure, by Qhull


@pytest.mark.parametrize("policy", [{}, {"KICK": 1}, {"KICK_SIZES": (1, 2, 3)},
                                    {"KICK_BIAS": 1.0}, {"KICK_PICK": "best"}])
def test_kick_respects_fixed_forbidden_and_min_distance(box_part, monkeypatch, policy):
    """The batched kick draw (every policy) keeps the fixed contacts, the pool and the
    distance, and its result's quality is the Qhull quality of its contacts."""
    for k, v in policy.items():
        monkeypatch.setattr(anytime, k, v)
    forbidden_faces = list(range(0, 400))
    settings = Settings(target_candidates=2000, min_distance=0.3)
    problem = stages.prepare(box_part, settings, [1500, 3000], {"faces": forbidden_faces}, None,
                             Reporter(), Clock())
    rng = np.random.default_rng(1)
    init = anytime.random_seed(problem, problem.pool, rng)
    movable = init.contacts < problem.N
    best = stages.OPTIMIZERS["exact"](problem.W, init.contacts, movable, problem.pool, problem.P,
                                      0.3)
    for _ in range(8):
        kicked, up = anytime._kick(problem, stages.OPTIMIZERS["exact"], best, movable,
                                   problem.pool, problem.W[problem.pool], rng, None)
        rows = kicked.contacts
        assert list(rows[:2]) == [problem.N, problem.N + 1]  # fixed contacts never move
        free = rows[2:]
        assert np.isin(free, problem.pool).all() and len(set(free.tolist())) == 5
        assert not np.isin(problem.cs.source_face[free], forbidden_faces).any()
        p = problem.P[rows]
        d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(7) * 1e9
        assert d.min() >= 0.3
        assert ind.hull_quality(problem.W[rows]) == pytest.approx(kicked.quality,
                                                                   abs=ind.QUALITY_TOL)
        assert kicked.quality >= best.quality  # a kick never loses quality
        assert up == (kicked.quality > best.quality)
        best = kicked


def test_cli_time_budget(tmp_path, wedge_mesh):
    part = tmp_path / "wedge.stl"
    wedge_mesh.export(part)
    out = tmp_path / "r.json"
    p = subprocess.run([sys.executable, "-m", "fixture_core", "solve", str(part),
                        "--time-budget", "0.5", "--target-candidates", "1500", "--json",
                        str(out)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert json.loads(out.read_text())["stats"]["budget"]["seconds"] == 0.5
    bad = subprocess.run([sys.executable, "-m", "fixture_core", "solve", str(part),
                          "--time-budget", "-1"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "time_budget_s" in bad.stderr
