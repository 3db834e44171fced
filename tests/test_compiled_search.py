"""The compiled pieces of the search (fixture_core.searchkernel via fixture_core.climb):
the first-improvement climb, the kick draw and the random-subset seed, against the tests'
own closed form and Qhull (tests/independent.py) on small random cases."""

import numpy as np
import pytest

from fixture_core import optimize
from fixture_core.climb import best_subset, distinct_sample, kick_draw
from fixture_core.optimize import optimize_exact
from fixture_core.tolerances import DEFAULT_TOLERANCES

from . import independent as ind
from .test_swap_kernel import admissible, random_case, truth_of_swaps


def pairwise_gap(points, rows):
    d = np.linalg.norm(points[rows][:, None] - points[rows][None], axis=2)
    return d[~np.eye(len(rows), dtype=bool)].min()


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("spacing", [0.0, 0.2])
def test_compiled_climb_matches_the_python_loop_in_what_it_promises(seed, spacing):
    """Both first-improvement climbs (compiled and the Python loop) end at a fixture that no
    admissible single swap improves (brute force), with the quality Qhull gives it; the
    compiled one is the same climb for the same seed."""
    W, contacts, points, rng = random_case(200 + seed, n=90)
    if spacing:
        points[:7] = np.array([[i, 0, 0] for i in range(7)], float)
    movable = np.ones(7, bool)
    movable[rng.integers(7)] = False
    pool = np.arange(len(W))
    ends = []
    for compiled in (True, False, True):
        optimize.COMPILED_CLIMB = compiled
        try:
            opt = optimize_exact(W, contacts, movable, pool, points, spacing,
                                 rng=np.random.default_rng(seed))
        finally:
            optimize.COMPILED_CLIMB = True
        assert opt.quality == pytest.approx(ind.hull_quality(W[opt.contacts]), rel=1e-9)
        assert opt.history[-1] == opt.quality and np.all(np.diff(opt.history) > 0)
        assert np.all(opt.contacts[~movable] == contacts[~movable])
        if spacing:
            assert pairwise_gap(points, opt.contacts) >= spacing
        rest = np.setdiff1d(pool, opt.contacts)
        truth = truth_of_swaps(W, opt.contacts, rest)
        ok = admissible(points, opt.contacts, rest, movable, spacing)
        assert np.where(ok, truth, 0).max() <= opt.quality * (1 + 1e-9) + 1e-12
        ends.append(opt)
    assert np.array_equal(ends[0].contacts, ends[2].contacts)
    assert ends[0].history == ends[2].history


def test_compiled_climb_stops_in_pieces_and_reports_progress():
    W, contacts, points, _ = random_case(7, n=120)
    calls = []
    opt = optimize_exact(W, contacts, np.ones(7, bool), np.arange(len(W)), points,
                         rng=np.random.default_rng(0), max_iterations=2,
                         progress=lambda *a: calls.append(a))
    assert opt.iterations <= 2 and calls and calls[0][0] == "optimize"


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("k", [1, 2])
@pytest.mark.parametrize("spacing", [0.0, 0.15])
def test_kick_draw_keeps_form_closure_and_the_rules(seed, k, spacing):
    W, contacts, points, rng = random_case(300 + seed, n=80)
    if spacing:
        points[:7] = np.array([[i, 0, 0] for i in range(7)], float)
    free = np.sort(rng.choice(7, 5, replace=False))
    pool = np.arange(7, len(W))
    seen = set()
    for draw in range(20):
        trial = kick_draw(W, contacts, free, pool, points, k, spacing, DEFAULT_TOLERANCES,
                          np.random.default_rng([seed, draw]))
        if trial is None:
            continue
        changed = np.flatnonzero(trial != contacts)
        assert len(changed) == k and set(changed) <= set(free)
        assert len(np.unique(trial)) == 7 and np.isin(trial[changed], pool).all()
        assert ind.hull_quality(W[trial]) > 0  # form closure, by Qhull
        if spacing:
            assert pairwise_gap(points, trial) >= spacing
        seen.add(tuple(trial))
    assert len(seen) >= 5  # random kicks, not one


def test_kick_draw_returns_none_when_no_draw_keeps_form_closure():
    rng = np.random.default_rng(0)
    W = rng.normal(size=(30, 6))
    W[:, 0] = np.abs(W[:, 0]) + 0.1  # every wrench on one side of a hyperplane
    trial = kick_draw(W, np.arange(7), np.arange(7), np.arange(7, 30), rng.uniform(size=(30, 3)),
                      2, 0.0, DEFAULT_TOLERANCES, rng)
    assert trial is None


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("fixed", [0, 2])
def test_best_subset_is_the_best_of_all_subsets_on_a_small_pool(seed, fixed):
    """On 10 candidates every subset is drawn many times in 20,000 draws: the result is the
    best form-closure subset of all (exhaustive, the tests' own closed form), with the
    fixed contacts first and the spacing kept."""
    from itertools import combinations

    W, _, points, rng = random_case(400 + seed, n=10 + fixed)  # rows 0..6 hold the origin
    fixed_rows = np.arange(fixed)
    pool = np.arange(fixed, len(W))
    spacing = 0.05
    rows, count = best_subset(W, pool, points, fixed_rows, 20_000, spacing, DEFAULT_TOLERANCES,
                              rng)
    assert rows is not None and count > 0
    assert np.array_equal(rows[:fixed], fixed_rows) and np.isin(rows[fixed:], pool).all()
    assert len(np.unique(rows)) == 7 and pairwise_gap(points, rows) >= spacing
    every = np.array([np.r_[fixed_rows, c] for c in combinations(pool, 7 - fixed)])
    ok = np.array([pairwise_gap(points, e) >= spacing for e in every])
    truth = ind.simplex_qualities(W[every[ok]])
    assert ind.hull_quality(W[rows]) == pytest.approx(truth.max(), rel=1e-9)


def test_best_subset_without_form_closure_is_none():
    rng = np.random.default_rng(0)
    W = rng.normal(size=(30, 6))
    W[:, 0] = np.abs(W[:, 0]) + 0.1  # every wrench on one side of a hyperplane
    rows, count = best_subset(W, np.arange(30), rng.uniform(size=(30, 3)), np.arange(0),
                              500, 0.0, DEFAULT_TOLERANCES, rng)
    assert rows is None and count == 0


def test_distinct_sample_is_one_candidate_per_wrench_cell():
    """A sorted subset of the pool, near the size asked, with no two candidates in one cell of
    some grid while every pool candidate shares a cell with one of them (checked here by brute
    force over the grids the function can pick); a large cluster of nearly equal wrenches is
    thinned, scattered ones kept; the same rng gives the same sample."""
    rng = np.random.default_rng(3)
    scattered = rng.uniform(-1, 1, (600, 6))
    cluster = 0.5 + 1e-4 * rng.standard_normal((3000, 6))  # one large flat face, say
    W = np.vstack([scattered, cluster])
    pool = np.arange(len(W))[::-1].copy()  # any order of rows
    got = distinct_sample(W, pool, np.random.default_rng(0), 400)
    assert np.all(np.diff(got) > 0) and np.isin(got, pool).all()
    assert 200 <= len(got) <= 800
    assert (got >= 600).sum() <= 3  # the cluster falls in (nearly) one cell
    assert np.array_equal(got, distinct_sample(W, pool, np.random.default_rng(0), 400))
    lo, span = W.min(0), W.max(0) - W.min(0)
    U = (W - lo) / span
    fits = []
    for cells in np.geomspace(1, 64, 4000):
        g = np.minimum((U * cells).astype(np.int64), int(cells))
        keys = [tuple(r) for r in g]
        chosen = {keys[i] for i in got}
        if len(chosen) == len(got) and chosen == set(keys):
            fits.append(cells)
    assert fits, "no grid has exactly one sampled candidate per occupied cell"
