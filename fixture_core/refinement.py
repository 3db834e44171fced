"""What the contact mesh's refinement makes of a face, from its squared edge lengths alone.

:func:`fixture_core.contacts.refine` splits every edge longer than ``h`` at its midpoint,
round after round. A face's children depend on that face alone (a shared edge has one
length, so both of its faces split it alike), and a triangle is known up to congruence by
its three squared edge lengths, the children's following from the parent's: halves,
midlines and medians (Apollonius). Two uses:

- :func:`refined_counts`: how many triangles the refinement makes of each face, without
  building them (``_choose_h`` picks ``h`` for a target count with it, then refines once);
- :func:`_short_children`: which children of a round certainly have no long edge, so that
  the next round need not measure them (the last round of a uniform refinement: all).
"""

from __future__ import annotations

import numpy as np

__all__ = ["refined_counts"]

_MAX_ROUNDS = 64  # refinement rounds at most (fixture_core.contacts.refine)
_NEXT = np.array([1, 2, 0])

#: ``_ROT[k]`` lists a face's corners (or edges) starting from ``k``.
_ROT = (np.arange(3)[None, :] + np.arange(3)[:, None]) % 3


def refined_counts(vertices: np.ndarray, faces: np.ndarray, h: float,
                   rounds: int = _MAX_ROUNDS) -> np.ndarray:
    """Triangles that :func:`refine` makes of each face, without building them.

    A face's children depend on that face alone (a shared edge has one length, so both of
    its faces split it alike), and a triangle is known up to congruence by its three edge
    lengths in winding order. So the refinement is followed on squared edge lengths: the
    four children of a face split on all three edges are one shape at half scale (one row,
    weight times 4), and the children of a face split on one or two edges are rows whose
    new edges are medians (Apollonius: ``m_c^2 = (a^2 + b^2) / 2 - c^2 / 4``). The rows
    follow :func:`_split`'s rotation and child order, so a face gets the same diagonal as
    there. Work is one row per non-similar descendant: a box face refined to 10^5 triangles
    takes a dozen rows.

    Exact as long as no edge length lies within rounding (about 1e-15 relative) of ``h``:
    lengths here come from formulas, there from midpoint coordinates.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    h : float
    rounds : int
        As :func:`refine`: faces still too long after this many rounds stay as they are.

    Returns
    -------
    (F,) float64
        Integer counts (exact below 2^53).
    """
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    d = V[F] - V[F[:, _NEXT]]
    L = np.einsum("ijk,ijk->ij", d, d)  # as refine computes them, so round 0 is identical
    h2 = float(h) * float(h)
    n = len(F)
    owner = np.arange(n, dtype=np.int64)
    weight = np.ones(n)
    counts = np.zeros(n)
    for _ in range(rounds):
        s = L > h2
        k = s.sum(1)
        done = k == 0
        counts += np.bincount(owner[done], weight[done], n)
        if done.all():
            return counts
        rows_L, rows_w, rows_o = [], [], []
        r = k == 3
        rows_L.append(0.25 * L[r])
        rows_w.append(4.0 * weight[r])
        rows_o.append(owner[r])
        for n_split in (1, 2):
            r = np.flatnonzero(k == n_split)
            # Rotate each face so its odd edge (the split one, or the unsplit one) is edge 0.
            odd = np.argmax(s[r] if n_split == 1 else ~s[r], axis=1)
            l0, l1, l2 = np.take_along_axis(L[r], _ROT[odd], 1).T
            w, o = weight[r], owner[r]
            if n_split == 1:
                # [a, mab, c] and [mab, b, c]: the median from c is their shared edge.
                mc = np.maximum(0.5 * (l1 + l2) - 0.25 * l0, 0.0)
                rows_L += [np.c_[0.25 * l0, mc, l2], np.c_[0.25 * l0, l1, mc]]
                rows_w += [w, w]
                rows_o += [o, o]
            else:
                # [a, b, mbc], [a, mbc, mca], [mbc, c, mca]: the median from a, the midline
                # (half of ab), and the corner at c, the parent at half scale.
                ma = np.maximum(0.5 * (l0 + l2) - 0.25 * l1, 0.0)
                rows_L += [np.c_[l0, 0.25 * l1, ma], np.c_[ma, 0.25 * l0, 0.25 * l2],
                           np.c_[0.25 * l1, 0.25 * l2, 0.25 * l0]]
                rows_w += [w, w, w]
                rows_o += [o, o, o]
        L, weight, owner = np.concatenate(rows_L), np.concatenate(rows_w), np.concatenate(rows_o)
    return counts + np.bincount(owner, weight, n)


def _short_children(L: np.ndarray, s: np.ndarray, h: float, scale: float) -> np.ndarray:
    """Which faces :func:`_split` makes of ``s`` ((F, 3) bool) cannot have a long edge.

    A child's edges are an unsplit edge of its parent (the same two vertices, so the same
    computed length: not long), half of a split edge, a midline (half of the parent's
    third edge) or a median (Apollonius: ``m_c^2 = (a^2 + b^2) / 2 - c^2 / 4``), so its
    squared lengths are bounded by the parent's ``L`` ((F, 3) squared edge lengths, as
    :func:`_long_edges` measured them). A child is taken as short when that bound stays
    below ``h^2`` by far more than the rounding of midpoints and differences (relative
    1e-9 of the lengths, and 1e-13 of the largest coordinate ``scale`` in each length,
    against about 1e-16); the others are measured. In a uniform refinement's last round
    this is every face.

    Returns
    -------
    (F',) bool
        In :func:`_split`'s output order: unsplit faces first, then the children of faces
        split on one, two and three edges, each group in blocks of one child per face.
    """
    count = s.sum(1)
    e = 1e-13 * scale
    limit = h * h * (1.0 - 1e-9) - 2.0 * h * e - e * e

    def fits(bound, lmax):
        return bound + 1e-9 * lmax < limit

    parts = [np.ones(int(np.count_nonzero(count == 0)), bool)]
    for n_split in (1, 2):
        r = np.flatnonzero(count == n_split)
        if not len(r):
            continue
        odd = np.argmax(s[r] if n_split == 1 else ~s[r], axis=1)  # as _split rotates
        l0, l1, l2 = np.take_along_axis(L[r], _ROT[odd], 1).T
        lmax = np.maximum(np.maximum(l0, l1), l2)
        if n_split == 1:
            # Split edge ab: children [a, mab, c], [mab, b, c]; new edges ab / 2 and the
            # median from c.
            bound = np.maximum(0.25 * l0, 0.5 * (l1 + l2) - 0.25 * l0)
        else:
            # Unsplit edge ab: children [a, b, mbc], [a, mbc, mca], [mbc, c, mca]; new
            # edges bc / 2, ca / 2, the midline ab / 2 and the median from a.
            bound = np.maximum(np.maximum(0.25 * l1, 0.25 * l2),
                               np.maximum(0.25 * l0, 0.5 * (l0 + l2) - 0.25 * l1))
        parts.append(np.tile(fits(bound, lmax), n_split + 1))
    r = count == 3
    if r.any():
        lmax = L[r].max(1)
        parts.append(np.tile(fits(0.25 * lmax, lmax), 4))  # halves and midlines
    return np.concatenate(parts)
