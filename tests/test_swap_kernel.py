"""The compiled swap scoring (fixture_core.swapkernel) against brute force on small random cases.

Every single swap's true quality comes from the tests' own closed form
(``independent.simplex_qualities``, Qhull where it is ill-conditioned, and Qhull itself on a
sample), never from the library: the scores, the screening floor, the min_distance rule, the
fixed contacts, the order in which ties are broken, and the end point of optimize_exact
(no single swap left that raises the quality).
"""

from types import SimpleNamespace

import numpy as np
import pytest

from fixture_core import optimize
from fixture_core.optimize import _best_swap, _swap_scores, optimize_exact

from . import independent as ind

EPS = 1e-12  # Tolerances.barycentric
TOL = 1e-9


def inverse_rows(W7):
    """(a (7, 6), b (7,)): rows of the inverse of [[w_1 .. w_7], [1 .. 1]], by numpy."""
    A = np.vstack([W7.T, np.ones(7)])
    inv = np.linalg.inv(A)
    return SimpleNamespace(a=np.ascontiguousarray(inv[:, :6]), b=np.ascontiguousarray(inv[:, 6]))


def random_case(seed, n=60):
    """Wrenches W (n, 6) with a form-closure fixture in rows 0..6, and points (n, 3)."""
    rng = np.random.default_rng(seed)
    while True:
        W = rng.normal(size=(n, 6))
        if ind.hull_quality(W[:7]) > 0.02:
            break
    return W, np.arange(7), rng.uniform(0, 1, size=(n, 3)), rng


def truth_of_swaps(W, contacts, cand):
    """(7, C) true quality of the fixture with contact m (row) replaced by cand[k] (column)."""
    trials = np.repeat(contacts[None], 7 * len(cand), 0).reshape(7, len(cand), 7)
    trials[np.arange(7), :, np.arange(7)] = cand
    return ind.simplex_qualities(W[trials.reshape(-1, 7)]).reshape(7, len(cand))


def admissible(points, contacts, cand, movable, min_distance):
    """(7, C) bool: contact m may be swapped for cand[k] (m movable, no other contact too near)."""
    d = np.linalg.norm(points[cand][None, :, :] - points[contacts][:, None, :], axis=2)  # (7, C)
    ok = np.repeat(movable[:, None], len(cand), 1)
    if min_distance > 0:
        near = d < min_distance
        for m in range(7):
            ok[m] &= ~np.delete(near, m, axis=0).any(axis=0)
    return ok


@pytest.mark.parametrize("seed", range(12))
def test_scores_of_every_swap_match_brute_force(seed):
    W, contacts, _, _ = random_case(seed)
    s = inverse_rows(W[contacts])
    cand = np.arange(7, len(W))
    ZT = s.a @ W[cand].T + s.b[:, None]
    truth = truth_of_swaps(W, contacts, cand)
    score = _swap_scores(ZT, s.a, s.b, np.ones(7, bool), EPS)
    closure = truth > TOL
    assert closure.sum() > 20 and (~closure).sum() > 20  # both kinds occur
    np.testing.assert_allclose(score[closure], truth[closure], rtol=1e-9, atol=1e-12)
    # No closure: -inf (a swap on the boundary may score about 0).
    assert np.all((score[~closure] == -np.inf) | (np.abs(score[~closure]) <= TOL))
    assert (score[~closure] == -np.inf).mean() > 0.9
    for m, k in np.argwhere(closure)[:: max(1, closure.sum() // 10)]:  # and Qhull itself
        trial = contacts.copy()
        trial[m] = cand[k]
        assert score[m, k] == pytest.approx(ind.hull_quality(W[trial]), abs=1e-9)
    # Fixed contacts are never scored.
    fixed = np.array([True, False, True, True, False, True, True])
    part = _swap_scores(ZT, s.a, s.b, fixed, EPS)
    assert np.all(part[~fixed] == -np.inf)
    np.testing.assert_array_equal(part[fixed], score[fixed])


@pytest.mark.parametrize("seed", range(12))
def test_screening_floor_keeps_exactly_the_swaps_above_it(seed):
    W, contacts, _, _ = random_case(seed)
    s = inverse_rows(W[contacts])
    cand = np.arange(7, len(W))
    ZT = s.a @ W[cand].T + s.b[:, None]
    truth = truth_of_swaps(W, contacts, cand)
    floor = float(np.quantile(truth[truth > 0], 0.6))  # some swaps above, most below
    score = _swap_scores(ZT, s.a, s.b, np.ones(7, bool), EPS, floor=floor)
    above, below = truth > floor * (1 + 1e-9), truth < floor * (1 - 1e-9)
    assert above.sum() > 5
    np.testing.assert_allclose(score[above], truth[above], rtol=1e-9)
    assert np.all(score[below] == -np.inf)


@pytest.mark.parametrize("seed", range(16))
@pytest.mark.parametrize("spacing", [0.0, 0.25])
def test_best_swap_is_the_brute_force_best(seed, spacing, monkeypatch):
    """Floor, fixed contacts and min_distance; small blocks so that several are merged."""
    W, contacts, points, rng = random_case(seed)
    monkeypatch.setattr(optimize, "_BLOCK", 7)
    s = inverse_rows(W[contacts])
    pool = np.arange(len(W))
    rows = np.arange(7, len(W))
    movable = rng.random(7) < 0.8
    truth = truth_of_swaps(W, contacts, pool[rows])
    ok = admissible(points, contacts, pool[rows], movable, spacing) & (truth > TOL)
    if spacing:
        assert (~admissible(points, contacts, pool[rows], np.ones(7, bool), spacing)).any()
    for floor in (0.0, float(np.quantile(truth[ok], 0.9)) if ok.sum() > 10 else 0.0, 10.0):
        q, row, m = _best_swap(W, np.ascontiguousarray(W[pool]), pool, rows, s, movable,
                               contacts, points, spacing, EPS, floor)
        best = np.where(ok, truth, -np.inf).max()
        if not best > floor * (1 + 1e-9):
            assert best <= floor * (1 + 1e-9)
            assert row == -1 or q == pytest.approx(best, rel=1e-9)
            continue
        assert q == pytest.approx(best, rel=1e-9)
        k = int(np.flatnonzero(pool[rows] == row)[0])
        assert ok[m, k], "the chosen swap breaks a rule (fixed contact or min_distance)"
        assert truth[m, k] == pytest.approx(best, rel=1e-9)
        trial = contacts.copy()
        trial[m] = row
        assert ind.hull_quality(W[trial]) == pytest.approx(q, rel=1e-9)


@pytest.mark.parametrize("block", [8192, 3])
def test_ties_go_to_the_first_in_block_vertex_candidate_order(block, monkeypatch):
    """Copies of the best candidate score bit for bit alike: the first one wins, and
    within a block a smaller vertex index before a smaller candidate index."""
    W, contacts, points, _ = random_case(5)
    s = inverse_rows(W[contacts])
    cand = np.arange(7, len(W))
    truth = truth_of_swaps(W, contacts, cand)
    m0, k0 = np.unravel_index(int(np.argmax(truth)), truth.shape)
    W2 = np.vstack([W, W[cand[k0]], W[cand[k0]]])  # two copies at the end
    P2 = np.vstack([points, points[cand[k0]], points[cand[k0]]])
    monkeypatch.setattr(optimize, "_BLOCK", block)
    pool = np.arange(len(W2))
    for rows in (np.arange(7, len(W2)), np.arange(len(W), len(W2))):
        q, row, m = _best_swap(W2, np.ascontiguousarray(W2), pool, rows, s, np.ones(7, bool),
                               contacts, P2, 0.0, EPS, 0.0)
        assert (row, m) == (int(rows[0] if rows[0] >= len(W) else cand[k0]), int(m0))
        assert q == pytest.approx(truth[m0, k0], rel=1e-9)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("spacing", [0.0, 0.2])
@pytest.mark.parametrize("first", [False, True], ids=["best", "first"])
def test_optimize_exact_ends_where_no_single_swap_helps(seed, spacing, first):
    W, contacts, points, rng = random_case(100 + seed, n=80)
    movable = np.ones(7, bool)
    movable[rng.integers(7)] = False
    pool = np.arange(len(W))
    if spacing:  # a start that respects the spacing: the first 7 rows moved apart
        points[:7] = np.array([[i, 0, 0] for i in range(7)], float)
    opt = optimize_exact(W, contacts, movable, pool, points, spacing,
                         rng=np.random.default_rng(seed) if first else None)
    assert opt.quality == pytest.approx(ind.hull_quality(W[opt.contacts]), rel=1e-9)
    assert np.all(np.diff(opt.history) > 0)
    assert opt.iterations >= 1
    rest = np.setdiff1d(pool, opt.contacts)
    truth = truth_of_swaps(W, opt.contacts, rest)
    ok = admissible(points, opt.contacts, rest, movable, spacing)
    assert np.where(ok, truth, 0).max() <= opt.quality * (1 + 1e-9) + 1e-12
    assert np.all(opt.contacts[~movable] == contacts[~movable])


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("spacing", [0.0, 0.25])
def test_first_swap_raises_the_quality_and_keeps_the_rules(seed, spacing):
    """First improvement: the swap it takes is admissible and raises the true quality past
    the floor, and it finds none only when brute force finds none."""
    W, contacts, points, rng = random_case(seed)
    s = inverse_rows(W[contacts])
    pool = np.arange(len(W))
    rows = np.arange(7, len(W))
    movable = rng.random(7) < 0.8
    truth = truth_of_swaps(W, contacts, pool[rows])
    ok = admissible(points, contacts, pool[rows], movable, spacing) & (truth > TOL)
    for floor in (0.0, float(np.quantile(truth[ok], 0.9)) if ok.sum() > 10 else 0.0, 10.0):
        (q, row, m), scanned = optimize._first_swap(
            np.ascontiguousarray(W[pool]), pool, rows, s, movable, contacts, points, spacing,
            EPS, floor, np.random.default_rng(seed))
        best = np.where(ok, truth, -np.inf).max()
        if row < 0:
            assert best <= floor * (1 + 1e-9) and scanned == len(rows)
            continue
        k = int(np.flatnonzero(pool[rows] == row)[0])
        assert ok[m, k], "the chosen swap breaks a rule (fixed contact or min_distance)"
        assert q == pytest.approx(truth[m, k], rel=1e-9) and q > floor
        assert 1 <= scanned <= len(rows)
