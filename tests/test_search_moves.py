"""The variable-depth move of the anytime search (fixture_core.climb.chain_swap) against
the tests' own code: brute force over every swap with tests/independent.py's closed form,
Qhull for the end."""

import numpy as np
import pytest

from fixture_core.climb import chain_swap
from fixture_core.optimize import optimize_exact
from fixture_core.tolerances import DEFAULT_TOLERANCES

from . import independent as ind
from .test_compiled_search import pairwise_gap
from .test_swap_kernel import admissible, random_case, truth_of_swaps


def brute_chains(W, contacts, movable, points, spacing, depth, improve=1e-9, tie=1e-11):
    """Every result the chain can have, written out: per step a best admissible swap by the
    true quality (every vertex, every candidate; swaps within ``tie`` of the best are all
    followed, since swapping the vertex opposite the closest facet often keeps the quality
    exactly), no position changed twice, no contact taken out put back; each path ends at
    its first fixture better than the start, or at None."""
    q0 = ind.hull_quality(W[contacts])
    ends = set()

    def walk(cur, locked, out, left):
        if not left:
            ends.add(None)
            return
        cand = np.setdiff1d(np.arange(len(W)), np.r_[cur, out].astype(np.int64))
        ok = admissible(points, cur, cand, movable & ~locked, spacing)
        score = np.where(ok, truth_of_swaps(W, cur, cand), 0.0)
        top = score.max()
        if not top > 0:
            ends.add(None)
            return
        for m, k in zip(*np.nonzero(score >= top * (1 - tie)), strict=True):
            nxt = cur.copy()
            nxt[m] = cand[k]
            if ind.hull_quality(W[nxt]) > q0 * (1 + improve):
                ends.add(tuple(nxt.tolist()))
                continue
            lk = locked.copy()
            lk[m] = True
            walk(nxt, lk, out + [int(cur[m])], left - 1)

    walk(contacts.copy(), np.zeros(7, bool), [], depth)
    return ends


@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("spacing", [0.0, 0.25])
def test_chain_swap_is_the_chain_of_best_swaps(seed, spacing):
    """From a local optimum (the library's climb, checked here by brute force), the compiled
    chain gives the brute-force chain's fixture (or None with it), strictly better by Qhull,
    with the fixed contact kept and the spacing respected."""
    W, contacts, points, rng = random_case(300 + seed, n=40)
    if spacing:  # a start that keeps the spacing, as in test_compiled_search
        points[:7] = np.array([[i, 0, 0] for i in range(7)], float)
    movable = np.ones(7, bool)
    movable[rng.integers(7)] = False
    pool = np.arange(len(W))
    opt = optimize_exact(W, contacts, movable, pool, points, spacing,
                         rng=np.random.default_rng(seed))
    rest = np.setdiff1d(pool, opt.contacts)
    assert np.where(admissible(points, opt.contacts, rest, movable, spacing),
                    truth_of_swaps(W, opt.contacts, rest), 0).max() <= opt.quality * (1 + 1e-9)
    for depth in (1, 2, 3):
        got = chain_swap(W, opt.contacts, movable, pool, points, spacing, depth,
                         DEFAULT_TOLERANCES)
        ends = brute_chains(W, opt.contacts, movable, points, spacing, depth)
        if depth == 1:
            assert got is None  # a local optimum has no improving single swap
        assert (None if got is None else tuple(got.tolist())) in ends
        if got is None:
            continue
        assert ind.hull_quality(W[got]) > opt.quality
        assert np.array_equal(got[~movable], opt.contacts[~movable])
        assert len(set(got.tolist())) == 7
        if spacing:
            assert pairwise_gap(points, got) >= spacing


def test_chain_swap_finds_improvements_on_some_cases():
    """The move is not vacuous: over the cases above some chain of depth 3 improves."""
    hits = 0
    for seed in range(300, 320):
        W, contacts, points, _ = random_case(seed, n=40)
        pool = np.arange(len(W))
        movable = np.ones(7, bool)
        opt = optimize_exact(W, contacts, movable, pool, points, 0.0,
                             rng=np.random.default_rng(seed))
        got = chain_swap(W, opt.contacts, movable, pool, points, 0.0, 3, DEFAULT_TOLERANCES)
        if got is not None:
            assert ind.hull_quality(W[got]) > opt.quality
            hits += 1
    assert hits >= 1


def test_a_solve_with_the_move_is_deterministic_and_its_quality_is_qhulls(monkeypatch):
    """With ``anytime.CHAIN`` on, a plain solve runs the move (counted among the kicks),
    gives the same fixture twice for a seed, and reports the Qhull quality of its contacts."""
    import trimesh

    import fixture_core as fc
    from fixture_core import anytime

    calls = []
    real = anytime._chain_kick

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(anytime, "CHAIN", 2)
    monkeypatch.setattr(anytime, "_chain_kick", counted)
    part = fc.load_part(trimesh.creation.box(extents=(3.0, 2.0, 1.0)))
    runs = [fc.solve(part, target_candidates=600, seed=4, kicks=60) for _ in range(2)]
    assert calls
    a, b = runs
    assert [c.candidate for c in a.fixture.contacts] == [c.candidate for c in b.fixture.contacts]
    assert a.quality == b.quality
    assert a.fixture.form_closure
    assert ind.hull_quality(ind.fixture_wrenches(a.to_dict())) == pytest.approx(
        a.quality, abs=ind.QUALITY_TOL)


@pytest.mark.parametrize("seed", range(4))
def test_a_climb_below_its_bar_is_dropped_and_one_above_is_the_plain_climb(seed):
    """``bar``: a climb that cannot reach it is None (not confirmed); with a bar below the
    start the result is the climb without a bar, its quality Qhull's."""
    from fixture_core.climb import climb_first_improvement

    W, contacts, points, _ = random_case(500 + seed, n=60)
    pool, movable = np.arange(len(W)), np.ones(7, bool)
    args = (W, contacts, movable, pool, points, 0.0, 10_000, DEFAULT_TOLERANCES, None)
    plain = climb_first_improvement(*args, np.random.default_rng(seed))
    low = climb_first_improvement(*args, np.random.default_rng(seed), bar=0.0)
    high = climb_first_improvement(*args, np.random.default_rng(seed), bar=10 * plain.quality)
    assert high is None
    assert np.array_equal(low.contacts, plain.contacts) and low.quality == plain.quality
    assert plain.quality == pytest.approx(ind.hull_quality(W[plain.contacts]), rel=1e-9)
