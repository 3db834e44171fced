"""Reference parts built in code, for tests, benchmarks and examples.

The paper's first example is a parallelepiped meshed with 3,422 triangles; a structured
grid box cannot have exactly that many (a grid box has ``4 (ab + bc + ca)``), so
:func:`grid_box` builds the nearest grid below the target and splits triangles at their
centroid (+2 each) until the count matches.
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = ["grid_box", "paper_box"]


def _face_grid(origin, u, v, nu, nv):
    """Triangles of a planar grid, wound so the normal is ``u x v``; (2 nu nv, 3, 3)."""
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    i, j = i.ravel(), j.ravel()

    def p(a, b):
        return origin + np.outer(a / nu, u) + np.outer(b / nv, v)

    p00, p10, p11, p01 = p(i, j), p(i + 1, j), p(i + 1, j + 1), p(i, j + 1)
    return np.concatenate([np.stack([p00, p10, p11], 1), np.stack([p00, p11, p01], 1)])


def grid_box(extents=(3.0, 2.0, 1.0), cells=(10, 10, 10), extra_splits: int = 0) -> np.ndarray:
    """Closed box centred at the origin, outward winding.

    Parameters
    ----------
    extents : (3,) float
    cells : (3,) int
        Grid cells along x, y, z.
    extra_splits : int
        Triangles split at their centroid afterwards (each adds 2 triangles).

    Returns
    -------
    (4 (ab + bc + ca) + 2 extra_splits, 3, 3) float64
        Triangles (feed to :func:`fixture_core.load_part` or ``trimesh.Trimesh``).
    """
    ex = np.asarray(extents, float)
    a, b, c = cells
    h = ex / 2
    X, Y, Z = np.eye(3) * ex
    faces = [
        _face_grid(np.array([-h[0], -h[1], -h[2]]), Y, X, b, a),  # z = -h, normal -z
        _face_grid(np.array([-h[0], -h[1], h[2]]), X, Y, a, b),  # z = +h, normal +z
        _face_grid(np.array([-h[0], -h[1], -h[2]]), X, Z, a, c),  # y = -h, normal -y
        _face_grid(np.array([-h[0], h[1], -h[2]]), Z, X, c, a),  # y = +h, normal +y
        _face_grid(np.array([-h[0], -h[1], -h[2]]), Z, Y, c, b),  # x = -h, normal -x
        _face_grid(np.array([h[0], -h[1], -h[2]]), Y, Z, b, c),  # x = +h, normal +x
    ]
    tri = np.concatenate(faces)
    if extra_splits:
        # Split the first triangles (on the bottom face) at their centroids.
        head, tail = tri[:extra_splits], tri[extra_splits:]
        g = head.mean(1)
        parts = [np.stack([head[:, 0], head[:, 1], g], 1), np.stack([head[:, 1], head[:, 2], g], 1),
                 np.stack([head[:, 2], head[:, 0], g], 1)]
        tri = np.concatenate(parts + [tail])
    return tri


def paper_box(triangles: int = 3422, extents=(3.0, 2.0, 1.0)) -> np.ndarray:
    """A parallelepiped with exactly ``triangles`` triangles (even, at least 12).

    The grid is chosen with cells roughly proportional to the extents, as a mesher would.

    Returns
    -------
    (triangles, 3, 3) float64
    """
    if triangles < 12 or triangles % 2:
        raise ValueError(f"a closed triangle mesh of a box has an even count >= 12, got {triangles}")
    ex = np.asarray(extents, float)
    best = None
    for a, b in itertools.product(range(1, 200), repeat=2):
        c = (triangles // 4 - a * b) // (a + b)  # the largest c that does not overshoot
        if c < 1:
            continue
        n = 4 * (a * b + b * c + c * a)
        shape = np.array([a, b, c]) / ex
        score = (triangles - n, float(np.ptp(shape) / shape.mean()))
        if best is None or score < best[0]:
            best = (score, (a, b, c), n)
    _, cells, n = best
    return grid_box(extents, cells, (triangles - n) // 2)
