"""Each stage of solve() on its own, and the torque scale of the final contact mesh.

Geometric checks use Qhull and plain numpy on wrenches built here.
"""

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

import fixture_core as fc
from fixture_core import outcome, stages
from fixture_core.problem import Settings

S = Settings(target_candidates=1500, restarts=2, kicks=3, upper_bound=True)


def qhull_q(W):
    """Quality of the hull of ``W`` ((n, 6)); -1 when the origin is not strictly inside."""
    eq = ConvexHull(W).equations
    return float(np.min(-eq[:, -1])) if np.all(eq[:, -1] < 0) else -1.0


def own_wrenches(problem, rows):
    """Wrenches of rows of ``problem.W``, from points and normals, in the problem's frame."""
    cs, fx, N = problem.cs, problem.fx, problem.N
    p = np.array([cs.points[r] if r < N else fx.points[r - N] for r in rows])
    n = np.array([cs.normals[r] if r < N else fx.normals[r - N] for r in rows])
    return np.hstack([n, np.cross(p - problem.center, n) / problem.L])


@pytest.fixture(scope="module")
def problem(box_part):
    return stages.prepare(box_part, S, fixed=[0])


@pytest.fixture(scope="module")
def runs(problem):
    return stages.starts(problem)[0]


def test_prepare_builds_rows_and_the_surface_torque_scale(problem, box_part):
    assert problem.W.shape == (problem.N + 1, 6) and problem.k == 1
    assert np.array_equal(problem.fixed_rows, [problem.N])
    L = np.sqrt(((problem.cs.vertices - box_part.center_of_mass) ** 2).sum(1)).max()
    assert problem.L == pytest.approx(L)
    np.testing.assert_allclose(problem.W[:5], own_wrenches(problem, range(5)), atol=1e-12)


def test_feasibility_gives_the_twist_or_refuses(problem, box_part):
    twist = stages.feasibility(problem)
    assert {"kind", "strength", "relative_strength"} <= set(twist)
    six = stages.prepare(box_part, S, forbidden={"cones": [{"direction": [0, 0, 1],
                                                            "angle_deg": 10}]})
    with pytest.raises(fc.NoFormClosureError):
        stages.feasibility(six)


def test_initial_is_a_form_closure_fixture_keeping_the_fixed_row(problem):
    init, levels = stages.initial(problem, 0)
    assert len(init.contacts) == 7 and problem.N in init.contacts
    assert np.array_equal(levels[-1], problem.pool)
    assert qhull_q(own_wrenches(problem, init.contacts)) > 0


def test_optimise_raises_the_quality(problem):
    init, levels = stages.initial(problem, 1)
    opt = stages.optimise(problem, init, levels)
    q0, q1 = qhull_q(own_wrenches(problem, init.contacts)), qhull_q(own_wrenches(problem, opt.contacts))
    assert q1 >= q0 and q1 == pytest.approx(opt.quality, abs=1e-9)
    assert problem.N in opt.contacts


def test_starts_records_a_failing_restart_and_goes_on(problem, monkeypatch):
    real = stages.initial_fixture
    calls = []

    def flaky(*args, **kw):
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("boom")
        return real(*args, **kw)

    monkeypatch.setattr(stages, "initial_fixture", flaky)
    runs, failed = stages.starts(problem)
    assert [r.restart for r in runs] == [1]
    assert failed == [{"restart": 0, "stage": "search", "error": "RuntimeError: boom"}]


def test_starts_raise_when_every_restart_fails(problem, monkeypatch):
    def broken(*args, **kw):
        raise fc.NoFormClosureError("none", kind="search_exhausted")

    monkeypatch.setattr(stages, "initial_fixture", broken)
    with pytest.raises(fc.NoFormClosureError):
        stages.starts(problem)


def test_solve_reports_failed_restarts(box_part, monkeypatch):
    # Every start (random-subset or Algorithm 1 seed) goes through stages.optimise.
    real = stages.optimise
    calls = []

    def flaky(*args, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise ValueError("unlucky")
        return real(*args, **kw)

    monkeypatch.setattr(stages, "optimise", flaky)
    r = fc.solve(box_part, restarts=3, kicks=0, target_candidates=1000, upper_bound=False)
    d = r.to_dict()
    assert d["stats"]["failed_restarts"] == [
        {"restart": 1, "stage": "search", "error": "ValueError: unlucky"}]
    assert any(w["code"] == "restart_failed" for w in d["warnings"])
    assert len(d["stats"]["iterations"]["search"]) == 2 and d["fixture"]["form_closure"]


def test_kick_never_lowers_the_best(problem, runs):
    kicked, improved = stages.kick(problem, runs)
    best = max(r.opt.quality for r in runs)
    assert max(r.opt.quality for r in kicked) >= best and improved >= 0
    assert len(kicked) == len(runs)


def test_grow_adds_contacts_without_losing_quality(problem, runs):
    grown = stages.grow(problem, runs, 9)
    for before, after in zip(runs, grown, strict=True):
        assert len(after.opt.contacts) == 9 and len(set(after.opt.contacts.tolist())) == 9
        q = qhull_q(own_wrenches(problem, after.opt.contacts))
        assert q >= before.opt.quality - 1e-12
    assert stages.grow(problem, runs, 7) == runs


def test_choose_orders_and_deduplicates(runs):
    chosen = stages.choose(runs + runs, alternatives=5)
    best = max(runs, key=lambda r: r.opt.quality)
    assert np.array_equal(chosen.best, best.opt.contacts)
    keys = {tuple(sorted(a.tolist())) for a in chosen.alternatives}
    assert len(keys) == len(chosen.alternatives) <= len(runs) - 1


def test_regions_refinement_keeps_every_contact_point(box_part):
    s = Settings(alpha=0.9, restarts=1, target_candidates=1000, upper_bound=False)
    problem = stages.prepare(box_part, s)
    runs, _ = stages.starts(problem)
    chosen = stages.choose(runs, 0)
    before = problem.cs.points[chosen.rows()]
    new, remapped, found, rounds = outcome.regions(problem, chosen)
    assert rounds >= 1 and new.N > problem.N
    np.testing.assert_allclose(new.cs.points[remapped.rows()], before, atol=1e-12)
    assert found.members[0][0] == remapped.best[0]


def test_upper_limit_only_for_seven(problem, runs):
    chosen = stages.choose(runs, 0)
    q = runs[0].opt.quality
    ub, info = outcome.upper_limit(problem, chosen.best, q)
    assert ub >= q and "SLSQP" in info["method"]
    grown = stages.choose(stages.grow(problem, runs, 8), 0)
    assert outcome.upper_limit(problem, grown.best, q)[0] is None


def test_assemble_builds_the_result(problem, runs):
    chosen = stages.choose(runs, 1)
    problem2, chosen2, found, _ = outcome.regions(problem, chosen)
    icr = outcome.icr_of(problem2, found)
    r = outcome.assemble(problem2, chosen2, icr, None, {"kind": "rotation"}, [], {"x": 1},
                        [{"contacts": 7, "quality": 0.1}])
    d = r.to_dict()
    assert d["frame"]["candidate_count"] == problem2.N
    assert d["contacts_tried"] == [{"contacts": 7, "quality": 0.1}]
    assert d["fixture"]["contacts"][0]["fixed"] or any(c["fixed"] for c in d["fixture"]["contacts"])


def test_torque_scale_covers_the_final_contact_mesh(box_part):
    # alpha 0.9 on a coarse mesh makes the regions refine around the contacts (corners of the
    # box included when a contact sits there), which once moved candidates past the scale.
    for kw in ({"alpha": 0.9, "target_candidates": 1000},
               {"alpha": 0.9, "max_edge": 0.5}):
        r = fc.solve(box_part, restarts=2, upper_bound=False, **kw)
        d = r.to_dict()
        cs = r.contact_set
        assert d["stats"]["iterations"]["region_refinement_rounds"] >= 1
        c, L = np.asarray(d["frame"]["center_of_mass"]), d["frame"]["torque_scale"]
        mesh = trimesh.Trimesh(cs.vertices, cs.faces, process=False)
        centroid_dist = np.linalg.norm(mesh.triangles_center - c, axis=1)
        corner_dist = np.linalg.norm(mesh.vertices - c, axis=1)
        assert centroid_dist.max() <= L * (1 + 1e-12)
        assert corner_dist.max() <= L * (1 + 1e-12)  # every point of every candidate
        assert d["frame"]["candidate_count"] == len(mesh.faces)
