"""Grouping rows of small integers by sorting one int64 per row.

``np.unique(rows, axis=0)`` sorts rows as byte records, about 30x slower than sorting one
int64 per row. The mesh code groups integer rows everywhere: quantised vertex coordinates
(the merge of :mod:`fixture_core.part`), a face's sorted vertex indices (duplicates), an
edge's two ends (watertightness, bodies, neighbours). Here a row becomes one int64 key
whose numeric order is the rows' lexicographic order, and the row's own index is packed
into the low bits of the same word, so a single ``np.sort`` (not an ``argsort``) both
groups equal rows and keeps each group in input order. Columns whose spans do not fit in
63 bits together are first replaced by their dense ranks, which keeps the order.

:func:`unique_rows` returns exactly what ``np.unique(rows, axis=0, return_index=True,
return_inverse=True, return_counts=True)`` returns, without the unique rows themselves.
"""

from __future__ import annotations

import numpy as np

__all__ = ["dense_rank", "has_repeated_rows", "unique_rows"]

_WORD = 63  # bits of a non-negative int64


def _bits(n: int) -> int:
    """Bits needed for the values 0 .. n - 1."""
    return max(int(n - 1).bit_length(), 1)


def dense_rank(key: np.ndarray, span: int, return_order: bool = False):
    """Group equal integer keys, in key order.

    Parameters
    ----------
    key : (n,) int64
        Values in ``[0, span)``, n > 0.
    span : int

    Returns
    -------
    rank : (n,) int64
        Index of each key's group; groups are numbered in increasing key order.
    first : (g,) int64
        The smallest input index in each group (its first occurrence).
    counts : (g,) int64
        Group sizes.
    order : (n,) int64
        Only with ``return_order``: the indices sorted by key, then index (each group's
        members are consecutive, in input order).
    """
    key = np.asarray(key, np.int64)
    n = len(key)
    b = _bits(n)
    start = np.empty(n, bool)
    start[0] = True
    # In place where it can be: every fresh array of n words costs page faults.
    if _bits(span) + b <= _WORD:
        # Key and index in one word: a plain sort (SIMD, no argsort) orders by key, then
        # by index, so each group lists its rows in input order.
        packed = np.left_shift(key, b)
        packed |= np.arange(n, dtype=np.int64)
        packed.sort()
        # Neighbours with equal keys differ in the index bits only.
        diff = np.bitwise_xor(packed[1:], packed[:-1])
        np.greater_equal(diff, 1 << b, out=start[1:])
        del diff
        packed &= (1 << b) - 1
        order = packed
    else:
        order = np.argsort(key, kind="stable")
        sorted_key = key[order]
        np.not_equal(sorted_key[1:], sorted_key[:-1], out=start[1:])
        del sorted_key
    ids = np.cumsum(start)
    ids -= 1
    rank = np.empty(n, np.int64)
    rank[order] = ids
    del ids
    starts = np.flatnonzero(start)
    counts = np.diff(np.append(starts, n))
    if return_order:
        return rank, order[starts], counts, order
    return rank, order[starts], counts


def unique_rows(rows: np.ndarray):
    """``np.unique(rows, axis=0, return_index, return_inverse, return_counts)`` of integers.

    Parameters
    ----------
    rows : (n, k) int64
        n > 0; any integer values (each column is shifted to start at 0).

    Returns
    -------
    first : (g,) int64
        Index of the first occurrence of each distinct row, rows in lexicographic order.
    inverse : (n,) int64
        The distinct row of each row.
    counts : (g,) int64
    """
    rows = np.asarray(rows, np.int64)
    cols = [rows[:, j] for j in range(rows.shape[1])]
    # Column by column: numpy reduces an (n, 3) array along axis 0 three values at a time.
    cols = [c - c.min() for c in cols]
    spans = [int(c.max()) + 1 for c in cols]
    # Keys are kept within the bits that leave room for the row index, so that the sorts
    # below are the fast ones.
    budget = _WORD - _bits(len(rows))
    if sum(_bits(s) for s in spans) > budget:
        # Columns by their distinct values instead where that is narrower (quantised
        # coordinates span 2^30 grid steps but take far fewer values): same order.
        for j, col in enumerate(cols):
            if _bits(spans[j]) > _bits(len(rows)):
                cols[j], spans[j] = _compact(col, spans[j])
    key, span = cols[0], spans[0]
    for col, col_span in zip(cols[1:], spans[1:], strict=True):
        if _bits(span) + _bits(col_span) > budget:
            key, span = _compact(key, span)
        key, span = key * col_span + col, span * col_span
    inverse, first, counts = dense_rank(key, span)
    return first, inverse, counts


def has_repeated_rows(rows: np.ndarray) -> bool:
    """Whether two rows of small non-negative integers are equal (one sort, no index)."""
    rows = np.asarray(rows, np.int64)
    if len(rows) < 2:
        return False
    spans = [int(s) + 1 for s in rows.max(0)]
    if sum(_bits(s) for s in spans) > _WORD:
        return bool(np.any(unique_rows(rows)[2] > 1))
    key = rows[:, 0].copy()
    for j in range(1, rows.shape[1]):
        key *= spans[j]
        key += rows[:, j]
    key.sort()
    return bool(np.any(key[1:] == key[:-1]))


def _compact(key: np.ndarray, span: int):
    """The dense ranks of ``key`` (same order, span at most ``len(key)``)."""
    rank, first, _ = dense_rank(key, span)
    return rank, len(first)
