"""Helpers shared by the core tests: wrench sets of solved parts and guarantee sampling."""

from __future__ import annotations

import numpy as np

import fixture_core as fc
from fixture_core.wrench import wrenches


def result_wrenches(result):
    """(candidate wrenches (N, 6), fixture wrenches (n, 6)) in the result's own frame."""
    d = result.to_dict()
    c = np.asarray(d["frame"]["center_of_mass"])
    L = d["frame"]["torque_scale"]
    cs = result.contact_set
    Wc = wrenches(cs.points, cs.normals, c, L)
    pts = np.array([x["point"] for x in d["fixture"]["contacts"]])
    nrm = np.array([x["normal"] for x in d["fixture"]["contacts"]])
    return Wc, wrenches(pts, nrm, c, L)


def sample_icr_qualities(result, samples=10_000, seed=0, method="qhull"):
    """Qualities of ``samples`` random fixtures drawn one candidate per region.

    Fixed contacts stay where they are. The first sample is the fixture itself.

    Returns
    -------
    (samples,) float64
    """
    d = result.to_dict()
    Wc, Wf = result_wrenches(result)
    regions = {r["contact"]: np.asarray(r["candidates"]) for r in d["icr"]["regions"]}
    rng = np.random.default_rng(seed)
    n = len(Wf)
    combos = np.empty((samples, n, 6))
    for j in range(n):
        if j in regions:
            pick = rng.choice(regions[j], samples)
            pick[0] = regions[j][0]
            combos[:, j] = Wc[pick]
        else:
            combos[:, j] = Wf[j]
    if method == "qhull":
        return np.array([fc.hull_quality(w)[0] for w in combos])
    return fc.simplex_quality(combos)[0]
