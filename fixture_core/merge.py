"""The first passes of :func:`fixture_core.part.load_part`: bounds, vertex merge, duplicates.

Each pass has two forms with the same results to the bit: numpy (always available, the
reference) and compiled (:mod:`fixture_core.loadkernel`), which :func:`compiled_kernels`
picks for large meshes where numba is already loaded (:mod:`fixture_core.compiled` says
why: the API process never takes the compiled form).
"""

from __future__ import annotations

import numpy as np

from .compiled import compiled
from .keys import _MULTIPLIERS, _exact_unique, has_repeated_rows, unique_columns, unique_rows

__all__ = ["COMPILED_MIN_TRIANGLES", "bounds", "compiled_kernels", "duplicates",
           "merge_vertices"]

#: Triangles from which a load takes the compiled passes (where numba is loaded); below,
#: the numpy ones cost a few milliseconds anyway.
COMPILED_MIN_TRIANGLES = 50_000


def compiled_kernels(n_triangles: int):
    """:mod:`fixture_core.loadkernel` when ``n_triangles`` is large and numba is already
    imported in this process, else None (the numpy passes)."""
    return compiled("loadkernel", n_triangles, COMPILED_MIN_TRIANGLES)


def bounds(flat: np.ndarray, kernels=None):
    """Whether every coordinate is finite, and the (3,) minimum and maximum corner.

    Parameters
    ----------
    flat : (n, 3) float64
    kernels : module, optional
        :func:`compiled_kernels`' answer.

    Returns
    -------
    finite : bool
    lo, hi : (3,) float64
        Only meaningful when finite.
    """
    if kernels is not None and flat.dtype == np.float64 and flat.flags.c_contiguous:
        return kernels.bounds(flat)
    if not np.isfinite(flat).all():
        return False, None, None
    # Column by column: numpy reduces an (n, 3) array along axis 0 three values at a time.
    lo = np.array([flat[:, j].min() for j in range(3)])
    hi = np.array([flat[:, j].max() for j in range(3)])
    return True, lo, hi


def merge_vertices(flat: np.ndarray, lo: np.ndarray, quantum: float, kernels=None):
    """Corners merged by grid cell ``rint((x - lo) / quantum)``, as ``np.unique(cells,
    axis=0)`` would group them.

    Parameters
    ----------
    flat : (n, 3) float64
        Corners, n > 0.
    lo : (3,) float64
        Their minimum.
    quantum : float
    kernels : module, optional

    Returns
    -------
    first : (V,) int64
        The first corner of each cell, cells in lexicographic order.
    inverse : (n,) int64
        Each corner's cell.
    """
    if (kernels is not None and flat.dtype == np.float64 and flat.flags.c_contiguous
            and len(flat) < 2**31):
        n = len(flat)
        mult = np.array(_MULTIPLIERS, np.uint64)
        # A table of at least n / 2 slots holds the n / 6 vertices of a closed mesh at low
        # load; a soup of distinct corners fills it and is redone with 2n.
        for bits in (max(int(n // 2).bit_length(), 4), int(2 * n).bit_length()):
            g, cells, first, ids = kernels.merge(flat, lo, float(quantum), bits, mult)
            if g >= 0:
                break
        cols = [np.ascontiguousarray(cells[:g, j]) for j in range(3)]
        del cells
        # Cells are distinct here: the exact sorts order them (``lex``, each cell's first
        # corner in lexicographic order; ``rank``, each cell's place).
        lex, rank, _ = _exact_unique(cols, [int(c.max()) + 1 for c in cols])
        return first[lex], rank[ids]
    # np.round((flat - lo) / quantum) column by column: the same operations on each value,
    # without the (3F, 3) temporaries.
    keys = []
    for j in range(3):
        col = flat[:, j] - lo[j]
        col /= quantum
        keys.append(np.rint(col, out=col).astype(np.int64))
        del col
    # Grouped as np.unique(keys, axis=0) would (lexicographic vertex order, the first
    # occurrence's coordinates), by sorting packed int64 words (keys.unique_columns).
    first, inverse, _ = unique_columns(keys)
    return first, inverse


def duplicates(faces: np.ndarray, kernels=None):
    """Faces with a repeated vertex, and faces with the vertex set of an earlier one.

    Parameters
    ----------
    faces : (F, 3) int64
        Vertex indices.
    kernels : module, optional

    Returns
    -------
    repeated : (F,) bool
    duplicate : (F,) bool
        Not repeated, and the same vertex set as a smaller-index face without a repeat.
    """
    F = len(faces)
    nv = int(faces.max()) + 1
    if kernels is not None and 3 * nv.bit_length() <= 63:
        faces = np.ascontiguousarray(faces, np.int64)
        repeated, key = kernels.sorted_face_keys(faces, nv)
        key.sort()
        if not np.any(key[1:] == key[:-1]):
            return repeated, np.zeros(F, bool)  # the usual file: one sort tells
    else:
        repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (
            faces[:, 0] == faces[:, 2])
    # Each face's vertex indices in increasing order (np.sort(faces, axis=1), elementwise).
    low = np.minimum(np.minimum(faces[:, 0], faces[:, 1]), faces[:, 2])
    high = np.maximum(np.maximum(faces[:, 0], faces[:, 1]), faces[:, 2])
    mid = faces[:, 0] + faces[:, 1] + faces[:, 2] - low - high
    sorted_faces = np.stack([low, mid, high], axis=1)
    candidates = np.flatnonzero(~repeated)
    duplicate = np.ones(F, bool)
    if not has_repeated_rows(sorted_faces[candidates]):
        duplicate[candidates] = False  # the usual file: one sort tells
    elif len(candidates):
        first_of, _, _ = unique_rows(sorted_faces[candidates])
        duplicate[candidates[first_of]] = False
    duplicate &= ~repeated
    return repeated, duplicate
