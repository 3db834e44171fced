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


def sample_icr_qualities(result, samples=10_000, seed=0, method="qhull", anywhere=True):
    """Qualities of ``samples`` random fixtures drawn one contact per region.

    Fixed contacts stay where they are. The first sample is the fixture itself. With
    ``anywhere`` (the default) each contact is a random point of a random member triangle,
    every other sample at one of the triangle's corners (where the zone is tightest); only
    on a seed triangle that is not ``seed_whole`` is the contact point itself used. Without
    it, contacts are member centroids (the candidates' own wrenches).

    Returns
    -------
    (samples,) float64
    """
    d = result.to_dict()
    c = np.asarray(d["frame"]["center_of_mass"])
    L = d["frame"]["torque_scale"]
    cs = result.contact_set
    Wc, Wf = result_wrenches(result)
    regions = {r["contact"]: r for r in d["icr"]["regions"]}
    rng = np.random.default_rng(seed)
    n = len(Wf)
    combos = np.empty((samples, n, 6))
    for j in range(n):
        if j not in regions:
            combos[:, j] = Wf[j]
            continue
        members = np.asarray(regions[j]["candidates"])
        pick = rng.choice(members, samples)
        pick[0] = members[0]
        if not anywhere:
            combos[:, j] = Wc[pick]
            continue
        bary = rng.dirichlet(np.ones(3), samples)
        corner = np.arange(samples) % 2 == 1
        bary[corner] = np.eye(3)[rng.integers(0, 3, corner.sum())]
        centroid_only = (np.arange(samples) == 0) | (
            (pick == members[0]) & (not regions[j]["seed_whole"]))
        bary[centroid_only] = 1.0 / 3.0
        p = np.einsum("sk,skd->sd", bary, cs.vertices[cs.faces[pick]])
        combos[:, j] = wrenches(p, cs.normals[pick], c, L)
    if method == "qhull":
        return np.array([fc.hull_quality(w)[0] for w in combos])
    return fc.simplex_quality(combos)[0]
