"""Glue between solved results and the independent checks of ``tests/independent.py``.

Nothing here imports fixture_core's geometry: the library's result provides the JSON and its
contact mesh (the triangles the regions list), the test provides the raw file's triangles,
and everything geometric is recomputed by ``tests.independent``.
"""

from __future__ import annotations

import time

import numpy as np

from . import independent as ind

#: Fixtures per part whose quality is also computed by Qhull, to cross-check the closed form.
QHULL_SUBSET = 300


def contact_triangles(result) -> np.ndarray:
    """(N, 3, 3): the result's contact mesh, triangle k = candidate k."""
    cs = result.contact_set
    return np.asarray(cs.vertices, np.float64)[np.asarray(cs.faces)]


def sample_guarantee(result, file_triangles, samples=10_000, seed=0, source="mixed",
                     at="uniform"):
    """Qualities of ``samples`` random fixtures drawn from the result's regions.

    Each fixture takes, for every region, a uniform random point inside a uniformly chosen
    member triangle (a contact-mesh candidate, or a file face listed in ``whole_faces``),
    with that triangle's own normal (``at="corners"``: at a random corner of it); fixed
    contacts stay. The qualities come from
    ``independent.qualities``; for 7 contacts the first :data:`QHULL_SUBSET` of them are
    recomputed by Qhull and must agree.

    Returns
    -------
    q : (samples,) float64
    figures : dict
        ``samples``, ``min_ratio`` (smallest sampled quality over ``icr.min_quality``),
        ``seconds`` (sampling and checking only, not the solve).
    """
    t0 = time.perf_counter()
    d = result.to_dict()
    regions = ind.region_triangles(d, np.asarray(file_triangles, np.float64),
                                   contact_triangles(result), result.contact_set.source_face)
    W = ind.sample_fixtures(d, regions, samples, np.random.default_rng(seed), source, at)
    q = ind.qualities(W)
    if W.shape[1] == 7:
        k = min(QHULL_SUBSET, samples)
        by_qhull = np.array([ind.hull_quality(w) for w in W[:k]])
        np.testing.assert_allclose(q[:k], by_qhull, atol=1e-9, rtol=0)
    floor = d["icr"]["min_quality"]
    figures = {"samples": samples, "min_ratio": float(q.min() / floor),
               "seconds": time.perf_counter() - t0}
    return q, figures
