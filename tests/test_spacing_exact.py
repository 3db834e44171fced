"""``min_distance`` measured exactly between the triangles of different regions.

The distance used here is written independently of :mod:`fixture_core.tridist`: the distance
between two triangles is a convex quadratic programme over the two simplices of barycentric
coordinates, and its minimum lies in the relative interior of some pair of faces (vertex,
edge or the triangle itself, 49 pairs) where it is the unique least-squares point of their
affine hulls. Every such candidate that is feasible is evaluated and the least kept.
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

import fixture_core as fc
from fixture_core.shapes import grid_box
from fixture_core.tridist import triangle_distance
from tests.conftest import SHARED_MESHES

FACES = [f for r in (1, 2, 3) for f in itertools.combinations(range(3), r)]  # 7 faces


def qp_triangle_distance(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Exact distance between triangles A[i] and B[i] ((m, 3, 3) each) by face enumeration."""
    A, B = np.asarray(A, float), np.asarray(B, float)
    best = np.full(len(A), np.inf)
    for fa, fb in itertools.product(FACES, FACES):
        a0, b0 = A[:, fa[0]], B[:, fb[0]]
        Ea = A[:, list(fa[1:])] - a0[:, None]  # (m, da, 3)
        Eb = B[:, list(fb[1:])] - b0[:, None]
        da, db = Ea.shape[1], Eb.shape[1]
        if da + db == 0:
            best = np.minimum(best, np.linalg.norm(a0 - b0, axis=1))
            continue
        M = np.concatenate([Ea, -Eb], axis=1).transpose(0, 2, 1)  # (m, 3, k): P - Q = r + M x
        r = a0 - b0
        sv = np.linalg.svd(M, compute_uv=False)
        unique = sv[:, -1] > 1e-10 * np.maximum(sv[:, 0], 1e-300)
        x = np.einsum("mkj,mj->mk", np.linalg.pinv(M), -r)
        xa, xb = x[:, :da], x[:, da:]
        tol = 1e-9
        feasible = unique & np.all(xa >= -tol, 1) & (xa.sum(1) <= 1 + tol) \
            & np.all(xb >= -tol, 1) & (xb.sum(1) <= 1 + tol)
        d = np.linalg.norm(r + np.einsum("mjk,mk->mj", M, x), axis=1)
        best = np.where(feasible, np.minimum(best, d), best)
    return best


def test_triangle_distance_matches_the_qp():
    rng = np.random.default_rng(0)
    m = 3000
    A = rng.normal(size=(m, 3, 3))
    B = rng.normal(size=(m, 3, 3)) + rng.normal(size=(m, 1, 3)) * 2.0
    k = m // 6
    # Slivers (29.8 x 0.17 like the seed), nearly touching pairs, coplanar pairs,
    # parallel edges, shared corners, points (degenerate triangles), crossing triangles.
    A[:k, 2] = A[:k, 0] + 0.5 * (A[:k, 1] - A[:k, 0]) + rng.normal(size=(k, 3)) * 0.006
    A[:k] *= np.array([15.0, 1.0, 1.0])
    B[k:2 * k] = A[k:2 * k] + rng.normal(size=(k, 1, 3)) * 1e-6
    B[2 * k:3 * k, :, 2] = A[2 * k:3 * k, :, 2] = 0.0
    B[3 * k:4 * k] = A[3 * k:4 * k] + np.array([0.0, 0.0, 0.3])
    B[4 * k:5 * k, 0] = A[4 * k:5 * k, 1]
    B[5 * k:5 * k + 50] = B[5 * k:5 * k + 50, :1]
    got = triangle_distance(A, B)
    want = qp_triangle_distance(A, B)
    assert np.all(np.isfinite(want))
    np.testing.assert_allclose(got, want, atol=1e-9, rtol=1e-9)
    assert (want < 1e-12).sum() > 50  # crossing and touching pairs were among them


def test_close_pairs_in_small_blocks_find_every_close_pair(monkeypatch):
    """The screened, blocked pair search of the separation against all pairs by the QP."""
    import fixture_core.spacing as spacing

    monkeypatch.setattr(spacing, "_PAIR_BLOCK", 37)
    rng = np.random.default_rng(5)
    ta = rng.uniform(0, 10, size=(120, 1, 3)) + rng.normal(size=(120, 3, 3))
    tb = rng.uniform(0, 10, size=(90, 1, 3)) + rng.normal(size=(90, 3, 3)) * [4.0, 0.1, 0.1]
    tb[:10] = tb[:10, :1]  # points
    md = 1.5
    got = set()
    for ia, ib in spacing.close_pairs(ta, tb, md):
        got |= set(zip(ia.tolist(), ib.tolist(), strict=True))
    ia, ib = np.meshgrid(np.arange(len(ta)), np.arange(len(tb)), indexing="ij")
    d = qp_triangle_distance(ta[ia.ravel()], tb[ib.ravel()])
    want = {(int(i), int(j)) for i, j, x in zip(ia.ravel(), ib.ravel(), d, strict=True) if x < md}
    assert got == want
    assert len(want) > 100


# --- Solved parts -----------------------------------------------------------------------

def region_geometry(result):
    """{contact: (k, 3, 3) triangles}: each region's triangles (the seed as its contact point
    where the seed is not whole), and each fixed contact as a point."""
    d = result.to_dict()
    cs = result.contact_set
    regions = {r["contact"]: r for r in d["icr"]["regions"]}
    out = {}
    for j, c in enumerate(d["fixture"]["contacts"]):
        point = np.repeat(np.asarray(c["point"])[None, None], 3, axis=1)
        if j not in regions:
            out[j] = point
            continue
        tri = cs.vertices[cs.faces[np.asarray(regions[j]["candidates"])]].copy()
        if not regions[j]["seed_whole"]:
            tri[0] = point[0]
        out[j] = tri
    return out


def min_gap(ta, tb, bound):
    """Least exact distance between triangles of ``ta`` and ``tb`` (inf beyond ``bound``)."""
    ca, cb = ta.mean(1), tb.mean(1)
    ra = np.linalg.norm(ta - ca[:, None], axis=2).max(1)
    rb = np.linalg.norm(tb - cb[:, None], axis=2).max(1)
    gap = np.linalg.norm(ca[:, None] - cb[None], axis=2) - ra[:, None] - rb[None]
    ia, ib = np.nonzero(gap < bound)  # farther bounding spheres: farther triangles
    if not len(ia):
        return np.inf
    return float(qp_triangle_distance(ta[ia], tb[ib]).min())


def assert_spacing(result, min_distance):
    d = result.to_dict()
    pts = np.array([c["point"] for c in d["fixture"]["contacts"]])
    gaps = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(len(pts)) * 1e9
    assert gaps.min() >= min_distance * (1 - 1e-12), "contacts too close"
    geo = region_geometry(result)
    worst = np.inf
    for a, b in itertools.combinations(sorted(geo), 2):
        worst = min(worst, min_gap(geo[a], geo[b], min_distance))
    assert worst >= min_distance * (1 - 1e-9), f"regions {worst:.6g} apart, {min_distance} asked"
    return worst


def sliver_box():
    """100 x 60 x 40 box whose top and bottom are 25 x 0.5 slivers (5,888 triangles)."""
    return fc.load_part(grid_box((100.0, 60.0, 40.0), (4, 120, 8)))


@pytest.mark.parametrize("min_distance", [12.0, 25.0])
def test_sliver_box_input_triangles(min_distance):
    part = sliver_box()
    r = fc.solve(part, min_distance=min_distance, max_edge=np.inf, restarts=2, kicks=5,
                 upper_bound=False, alpha=0.5)
    assert_spacing(r, min_distance)


def test_sliver_box_seeds_are_trimmed_not_kept():
    """With input slivers as candidates a seed triangle reaches within min_distance of other
    regions or contacts although its centroid does not; the region then keeps only its contact
    point on it (``seed_whole`` False) and a warning says so."""
    part = sliver_box()
    md = 25.0
    needed = spacing = 0
    for seed in range(4):
        r = fc.solve(part, min_distance=md, max_edge=np.inf, restarts=1, kicks=3, seed=seed,
                     upper_bound=False, alpha=0.5)
        assert_spacing(r, md)
        geo = region_geometry(r)
        cs = r.contact_set
        for reg in r.to_dict()["icr"]["regions"]:
            j = reg["contact"]
            full = cs.vertices[cs.faces[[reg["candidates"][0]]]]
            others = np.concatenate([g for k, g in geo.items() if k != j])
            if min_gap(full, others, md) < md:  # the whole seed would break the spacing
                needed += 1
                assert not reg["seed_whole"]
                # A warning names the contact: for spacing, or because the seed is larger
                # than its zone (it was then only its contact point already).
                texts = [w.message for w in r.warnings]
                named = [w for w in texts if w.startswith("regions of contacts [")
                         and j in json.loads(w[len("regions of contacts "):w.index("]") + 1])]
                assert named, r.warnings
                spacing += any("nearer than min_distance" in w for w in named)
    assert needed > 0, "no seed needed trimming: the case does not test it"
    assert spacing > 0, "no seed was trimmed for spacing: the case does not test it"


def test_refined_sliver_box_splits_seeds():
    """With the default contact mesh, seeds too close are split until they fit (or stay the
    contact point), and spacing holds either way."""
    part = sliver_box()
    r = fc.solve(part, min_distance=25.0, target_candidates=8000, restarts=2, kicks=5,
                 upper_bound=False, alpha=0.5)
    assert_spacing(r, 25.0)


def test_bracket_with_fixed_contacts(bracket_part):
    fixed = [{"point": [2.0, 1.5, 0.0]}, {"point": [0.0, 1.5, 1.5]}]
    for md in (0.5, 1.0):
        r = fc.solve(bracket_part, fixed=fixed, min_distance=md, target_candidates=3000,
                     restarts=2, kicks=5, upper_bound=False, alpha=0.5)
        assert_spacing(r, md)


def test_bracket_input_triangles(bracket_part):
    r = fc.solve(bracket_part, min_distance=0.8, max_edge=np.inf, restarts=2, kicks=5,
                 upper_bound=False, alpha=0.5)
    assert_spacing(r, 0.8)


def test_fixed_contacts_closer_than_min_distance_rejected(box_part):
    fixed = [{"point": [-1.0, -0.5, -0.5]}, {"point": [-0.9, -0.5, -0.5]}]
    with pytest.raises(fc.InvalidParameterError) as exc:
        fc.solve(box_part, fixed=fixed, min_distance=0.5, upper_bound=False)
    assert exc.value.parameter == "fixed"
    assert "0.1" in str(exc.value)


@pytest.mark.parametrize("seed", range(4))
def test_contacts_spaced_through_search_and_kicks(box_part, seed):
    """A crowding min_distance: the search, the optimiser and the kicks all keep it."""
    md = 1.3
    r = fc.solve(box_part, min_distance=md, seed=seed, restarts=2, kicks=10,
                 target_candidates=2000, upper_bound=False, alternatives=1)
    for fixture in (r.fixture, r.initial_fixture, *r.alternatives):
        pts = np.array([c.point for c in fixture.contacts])
        gaps = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(len(pts)) * 1e9
        assert gaps.min() >= md


def test_eight_contacts_spaced(bracket_part):
    r = fc.solve(bracket_part, contacts=8, min_distance=0.7, target_candidates=2000,
                 restarts=2, kicks=3, upper_bound=False, alpha=0.5)
    assert_spacing(r, 0.7)


#: The issue's nist_ftc08 is not among the shared meshes; nist_ctc03 stands in for it.
REAL = [("nist_ctc03.stl", 30.0), ("idler_riser.stl", 0.4), ("featuretype.stl", 0.6)]


@pytest.mark.parametrize(("name", "md"), REAL, ids=[n for n, _ in REAL])
@pytest.mark.parametrize("mesh", ["input", "refined"])
def test_real_parts(name, md, mesh):
    path = SHARED_MESHES / name
    if not path.is_file():
        pytest.skip(f"{path} not found (shared meshes: {SHARED_MESHES})")
    kw = dict(max_edge=np.inf) if mesh == "input" else dict(target_candidates=6000)
    r = fc.solve(path.read_bytes(), min_distance=md, restarts=2, kicks=5, upper_bound=False,
                 alpha=0.5, **kw)
    assert_spacing(r, md)
