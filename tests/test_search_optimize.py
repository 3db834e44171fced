"""Algorithms 1 and 2: termination, monotone quality, the exact swap scores, the paper's box."""

import numpy as np
import pytest

import fixture_core as fc
from fixture_core.optimize import _swap_scores, optimize_exact, optimize_paper
from fixture_core.quality import simplex
from fixture_core.search import initial_fixture
from fixture_core.wrench import default_torque_scale, wrenches

from . import independent as ind


@pytest.fixture(scope="module")
def box_wrenches(box_part):
    cs = fc.build_contact_set(box_part, target_candidates=1000)  # the box's own triangles
    L = default_torque_scale(cs.points, box_part.center_of_mass)
    return wrenches(cs.points, cs.normals, box_part.center_of_mass, L), cs


def run(W, cs, seed, method):
    pool = np.flatnonzero(cs.offerable)
    init = initial_fixture(W, pool, np.zeros(0, np.int64), np.random.default_rng(seed), cs.points)
    opt = {"exact": optimize_exact, "paper": optimize_paper}[method]
    return init, opt(W, init.contacts, np.ones(7, bool), pool, cs.points)


def test_initial_fixture_is_form_closure(box_wrenches):
    W, cs = box_wrenches
    for seed in range(10):
        init, _ = run(W, cs, seed, "exact")
        assert ind.hull_quality(W[init.contacts]) > 0  # form closure, by Qhull
        assert init.alternatives >= 1


def test_rank_one_swap_scores_are_exact(box_wrenches):
    W, cs = box_wrenches
    init, _ = run(W, cs, 3, "exact")
    s = simplex(W[init.contacts])
    rng = np.random.default_rng(0)
    cand = rng.choice(len(W), 400, replace=False)
    ZT = s.a @ W[cand].T + s.b[:, None]
    score = _swap_scores(ZT, s.a, s.b, np.ones(7, bool), 1e-12)
    # Every swap's true quality, by the tests' own closed form (checked against Qhull).
    trials = np.repeat(init.contacts[None], 7 * len(cand), 0).reshape(7, len(cand), 7)
    trials[np.arange(7), :, np.arange(7)] = cand
    truth = ind.simplex_qualities(W[trials.reshape(-1, 7)]).reshape(7, len(cand))
    closure = truth > 1e-9  # the origin on a facet (quality ~1e-17) is no closure either
    np.testing.assert_allclose(score[closure], truth[closure], atol=1e-9, rtol=0)
    assert np.all((score[~closure] == -np.inf) | (score[~closure] <= 1e-9))
    assert closure.sum() > 50
    some = np.flatnonzero(closure.ravel())[:20]
    for k in some:
        assert ind.hull_quality(W[trials.reshape(-1, 7)[k]]) == pytest.approx(truth.ravel()[k], abs=1e-9)


def test_screening_keeps_every_swap_that_beats_the_floor(box_wrenches):
    W, cs = box_wrenches
    for seed in range(5):
        init, opt = run(W, cs, seed, "exact")
        for contacts in (init.contacts, opt.contacts):
            s = simplex(W[contacts])
            ZT = s.a @ W.T + s.b[:, None]
            mask = np.arange(7) != s.closest
            full = _swap_scores(ZT, s.a, s.b, mask, 1e-12)
            screened = _swap_scores(ZT, s.a, s.b, mask, 1e-12, floor=s.quality)
            above = full > s.quality
            np.testing.assert_array_equal(screened[above], full[above])
            assert np.all(screened[~above] <= s.quality)


@pytest.mark.parametrize("method", ["exact", "paper"])
def test_quality_strictly_increases(box_wrenches, method):
    W, cs = box_wrenches
    for seed in range(8):
        init, opt = run(W, cs, seed, method)
        h = np.array(opt.history)
        assert h[0] == pytest.approx(ind.hull_quality(W[init.contacts]), abs=1e-9)
        assert np.all(np.diff(h) > 0)
        assert opt.quality == pytest.approx(ind.hull_quality(W[opt.contacts]), abs=1e-9)


def test_paper_box_improvement_factor(box_wrenches):
    """Section 4: initial quality far below the optimised one; mean factor >= 9 over 50 seeds."""
    W, cs = box_wrenches
    initial, final = [], []
    for seed in range(50):
        init, opt = run(W, cs, seed, "exact")
        initial.append(opt.history[0])
        final.append(opt.quality)
    initial, final = np.array(initial), np.array(final)
    factor = final / initial
    assert np.mean(factor) >= 9, np.mean(factor)
    assert np.median(final) > 5 * np.median(initial)


def test_exact_reaches_at_least_the_paper_rule_on_average(box_wrenches):
    W, cs = box_wrenches
    exact = np.mean([run(W, cs, s, "exact")[1].quality for s in range(10)])
    paper = np.mean([run(W, cs, s, "paper")[1].quality for s in range(10)])
    assert exact >= paper


def test_six_fixed_contacts_that_cannot_close_end_cleanly(box_part):
    bottom = np.flatnonzero(box_part.mesh.face_normals[:, 2] < -0.9)[:6]
    with pytest.raises(fc.NoFormClosureError) as exc:
        fc.solve(box_part, fixed=[int(box_part.face_map[f]) for f in bottom], target_candidates=1000)
    assert exc.value.kind == "search_exhausted"
