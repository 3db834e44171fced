"""fixture_core.keys: packed-key grouping equals numpy's row-wise unique."""

import numpy as np
import pytest

from fixture_core.keys import dense_rank, has_repeated_rows, unique_rows


def _numpy(rows):
    _, first, inverse, counts = np.unique(rows, axis=0, return_index=True,
                                          return_inverse=True, return_counts=True)
    return first, inverse.ravel(), counts


@pytest.mark.parametrize("n, k, span", [
    (1, 3, 5), (7, 2, 3), (5000, 3, 50), (5000, 3, 2**30), (5000, 2, 2**40),
    (3000, 3, 2**62), (4000, 1, 2**20), (20_000, 3, 70_000), (2000, 4, 2**25),
])
def test_unique_rows_is_numpy_unique(n, k, span):
    rng = np.random.default_rng(n + k)
    rows = rng.integers(-span // 2, span // 2, (n, k))
    # Repeats in random places, so groups have several members in shuffled order.
    rows = np.concatenate([rows, rows[rng.integers(0, n, n)]])[rng.permutation(2 * n)]
    for got, want in zip(unique_rows(rows), _numpy(rows), strict=True):
        np.testing.assert_array_equal(got, want)


def test_unique_rows_of_few_distinct_values_in_a_wide_span():
    # Quantised coordinates: a 2^30 grid, a handful of values per axis (the column-rank path).
    rng = np.random.default_rng(0)
    values = rng.integers(0, 2**30, (3, 40))
    rows = np.stack([rng.choice(values[j], 30_000) for j in range(3)], axis=1)
    for got, want in zip(unique_rows(rows), _numpy(rows), strict=True):
        np.testing.assert_array_equal(got, want)


def test_dense_rank_orders_groups_and_keeps_first_occurrence():
    key = np.array([5, 3, 5, 9, 3, 3])
    rank, first, counts = dense_rank(key, 10)
    np.testing.assert_array_equal(rank, [1, 0, 1, 2, 0, 0])
    np.testing.assert_array_equal(first, [1, 0, 3])
    np.testing.assert_array_equal(counts, [3, 2, 1])
    # Keys too wide to share a word with the index take the argsort path: same answer.
    wide = key * (1 << 58)
    for got, want in zip(dense_rank(wide, 10 << 58), (rank, first, counts), strict=True):
        np.testing.assert_array_equal(got, want)


def test_has_repeated_rows():
    rng = np.random.default_rng(1)
    rows = np.unique(rng.integers(0, 1000, (5000, 3)), axis=0)[rng.permutation(4000)]
    assert not has_repeated_rows(rows)
    assert has_repeated_rows(np.concatenate([rows, rows[17:18]]))
    wide = rows * (1 << 40)  # too wide to pack: the grouping path
    assert not has_repeated_rows(wide) and has_repeated_rows(np.concatenate([wide, wide[:1]]))
    assert not has_repeated_rows(rows[:1])


@pytest.mark.parametrize("collide", [False, True])
def test_hashed_grouping_of_many_wide_rows_is_numpy_unique(monkeypatch, collide):
    # Above keys._HASH_MIN_ROWS rows too wide to pack: the hash groups them, and a hash
    # that puts every row in one group (a collision everywhere) falls back to the sorts.
    from fixture_core import keys

    if collide:
        monkeypatch.setattr(keys, "_MULTIPLIERS", (0, 0, 0, 0))
    rng = np.random.default_rng(11)
    values = rng.integers(0, 2**30, (3, 300))
    n = 2 * keys._HASH_MIN_ROWS
    rows = np.stack([rng.choice(values[j], n) for j in range(3)], axis=1)
    rows[::7, 0] = -rows[::7, 0]  # negative values too (columns are shifted)
    for got, want in zip(unique_rows(rows), _numpy(rows), strict=True):
        np.testing.assert_array_equal(got, want)
