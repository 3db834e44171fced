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

__all__ = ["dense_rank", "has_repeated_rows", "unique_columns", "unique_rows"]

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
    return unique_columns([rows[:, j] for j in range(rows.shape[1])])


def unique_columns(cols):
    """:func:`unique_rows` of the rows whose columns are ``cols``.

    Columns arrive separately so that callers that build them one at a time (the vertex
    merge's quantised coordinates) need not interleave them into an (n, k) array first.

    Parameters
    ----------
    cols : sequence of k (n,) int64
        n > 0; any integer values.

    Returns
    -------
    first : (g,) int64
    inverse : (n,) int64
    counts : (g,) int64
        As :func:`unique_rows`.
    """
    cols = [np.asarray(c, np.int64) for c in cols]
    n = len(cols[0])
    # Column by column: numpy reduces an (n, 3) array along axis 0 three values at a time.
    cols = [c - m if (m := c.min()) else c for c in cols]
    spans = [int(c.max()) + 1 for c in cols]
    # Keys are kept within the bits that leave room for the row index, so that the sorts
    # below are the fast ones.
    if sum(_bits(s) for s in spans) > _WORD - _bits(n) and n >= _HASH_MIN_ROWS:
        # Too wide for one packed sort: group equal rows by a hash first (one sort of n),
        # then order only the g distinct rows exactly (sorts of g, often n / 6 for a mesh).
        for attempt in range(2):
            order, gid, first, counts = _hashed_groups(cols, n, attempt)
            # Groups have distinct hashes, so their first rows are distinct rows: rank is
            # each group's lexicographic place.
            lex, rank, _ = _exact_unique([c[first] for c in cols], spans)
            inverse = np.empty(n, np.int64)
            inverse[order] = rank[gid]
            del order, gid
            first = first[lex]
            # Exact: every row equals its group's first row, or two rows collided (about
            # one mesh in twenty at 500,000 distinct vertices with 41 hash bits): then the
            # other multipliers, then the sorts. Compared in row order, where a row's
            # group's first row is usually near it (cache-friendly).
            rep = first[inverse]
            if all(np.array_equal(c, c[rep]) for c in cols):
                return first, inverse, counts[lex]
            del rep, inverse
    return _exact_unique(cols, spans)


#: Below this many rows the exact sorts are cheap enough; the hash pays above.
_HASH_MIN_ROWS = 50_000
#: Odd 64-bit multipliers of the row hash (splitmix64's constants); a test may replace
#: them to force collisions.
_MULTIPLIERS = (0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB,
                0xD6E8FEB86659FD93)


def _hashed_groups(cols, n: int, attempt: int):
    """Rows grouped by one sort of (hash, index) words (equal rows share a group; two
    distinct rows may too, which the caller checks).

    Returns ``order`` (rows sorted by hash, then index), ``gid`` (each sorted row's
    group), ``first`` (each group's smallest row index) and ``counts``; groups come in
    hash order. ``attempt`` rotates the multipliers.
    """
    b = _bits(n)
    hash_bits = _WORD - b
    u64 = np.uint64
    mult = [u64(m) for m in _MULTIPLIERS[attempt:] + _MULTIPLIERS[:attempt]]
    # Multiply-xor of the columns, then a last multiply that carries every bit up into
    # the top ones, which are kept.
    h = np.multiply(cols[0].view(u64), mult[0])
    t = np.empty_like(h)
    for col, m in zip(cols[1:], mult[1:], strict=False):
        np.multiply(col.view(u64), m, out=t)
        h ^= t
    del t
    h *= mult[-1]
    h >>= u64(64 - hash_bits)
    packed = h.view(np.int64)
    packed <<= b
    packed |= np.arange(n, dtype=np.int64)
    packed.sort()
    start = np.empty(n, bool)
    start[0] = True
    diff = np.bitwise_xor(packed[1:], packed[:-1])
    np.greater_equal(diff, 1 << b, out=start[1:])
    del diff
    packed &= (1 << b) - 1
    order = packed
    gid = np.cumsum(start)
    gid -= 1
    starts = np.flatnonzero(start)
    return order, gid, order[starts], np.diff(np.append(starts, n))


def _exact_unique(cols, spans):
    """:func:`unique_columns` by sorts of packed keys (columns shifted to start at 0)."""
    n = len(cols[0])
    budget = _WORD - _bits(n)
    cols, spans = list(cols), list(spans)
    if sum(_bits(s) for s in spans) > budget:
        # Columns by their distinct values instead where that is narrower (quantised
        # coordinates span 2^30 grid steps but take far fewer values): same order.
        for j, col in enumerate(cols):
            if _bits(spans[j]) > _bits(n):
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
