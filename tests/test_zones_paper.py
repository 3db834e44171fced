"""Section 3.4's zones (contacts fixed beforehand), checked with Qhull written here.

In wrench space: random form-closure simplices, 1-5 vertices fixed, a random alpha; points
drawn anywhere in each free zone (up to its boundary); the hull of the fixed wrenches and one
point per free zone must contain the ball of radius ``alpha Q``. On parts: uniform random
points of the region triangles with the triangles' own normals, wrenches computed here.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

import fixture_core as fc
from fixture_core.regions import PAPER_ZONES_FALLBACK, paper_fixed_normals, zones_hold


def qhull_ball_radius(points: np.ndarray) -> float:
    """Distance from the origin to the nearest facet of the hull (negative when outside)."""
    hull = ConvexHull(points)
    # Qhull's equations: unit outward normal n and offset b with n . x + b <= 0 inside.
    return float(np.min(-hull.equations[:, -1]))


def random_simplex(rng):
    """7 wrenches whose hull holds the origin strictly, with their unit outward normals and Q."""
    while True:
        W = rng.normal(size=(7, 6))
        hull_r = None
        try:
            hull = ConvexHull(W)
        except Exception:  # degenerate draw
            continue
        if len(hull.vertices) < 7:
            continue
        hull_r = float(np.min(-hull.equations[:, -1]))
        if hull_r <= 0.05:
            continue
        # Facet l of the simplex is the one that misses vertex l.
        normals = np.empty((7, 6))
        for eq, verts in zip(hull.equations, hull.simplices, strict=True):
            (missing,) = set(range(7)) - set(verts.tolist())
            normals[missing] = eq[:6]
        return W, normals, hull_r


def zone_points(w, G, q_r, rng, count, reach):
    """``count`` points of the zone ``{x : G x >= q_r}`` (``w`` inside it), boundary included.

    Along random directions from ``w`` to the zone's boundary (or ``reach`` where it is
    unbounded), at a random fraction of that length; one in two points is on the boundary.
    """
    d = rng.normal(size=(count, 6))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    slack = G @ w - q_r  # (6,) >= 0
    rate = d @ G.T  # (count, 6)
    with np.errstate(divide="ignore"):
        limits = np.where(rate < 0, slack / -rate, np.inf)
    t = np.minimum(limits.min(axis=1), reach)
    frac = rng.uniform(0, 1, count)
    frac[::2] = 1.0
    return w + (t * frac)[:, None] * d


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
def test_wrench_space_zones_keep_the_ball(k):
    rng = np.random.default_rng(100 + k)
    simplices, draws = 30, 60
    worst = np.inf
    moved = 0
    for _ in range(simplices):
        W, E, Q = random_simplex(rng)
        fixed = np.zeros(7, bool)
        fixed[rng.choice(7, k, replace=False)] = True
        alpha = rng.uniform(0.05, 0.95)
        q_r = alpha * Q
        G = paper_fixed_normals(W, fixed, q_r, E)
        moved += int(not np.allclose(G, E))
        inc = ~np.eye(7, dtype=bool)
        assert zones_hold(W, ~fixed, q_r, G, inc)
        free = np.flatnonzero(~fixed)
        pts = {}
        for j in free:
            Gj = G[inc[j]]
            assert np.all(Gj @ W[j] >= q_r - 1e-12), "a contact outside its own zone"
            pts[j] = zone_points(W[j], Gj, q_r, rng, draws, reach=3.0)
        for s in range(draws):
            combo = W.copy()
            for j in free:
                combo[j] = pts[j][s]
            worst = min(worst, qhull_ball_radius(combo) / q_r)
    assert moved > simplices // 2, "section 3.4 should move planes on most simplices"
    assert worst >= 1 - 1e-9, f"a combination fell to {worst:.4f} of alpha Q"


def test_paper_zones_contain_the_proven_ones():
    """Every point of a proven zone is in the paper zone of the same contact."""
    rng = np.random.default_rng(7)
    for _ in range(40):
        W, E, Q = random_simplex(rng)
        fixed = np.zeros(7, bool)
        fixed[rng.choice(7, rng.integers(1, 6), replace=False)] = True
        q_r = rng.uniform(0.05, 0.95) * Q
        G = paper_fixed_normals(W, fixed, q_r, E)
        for j in np.flatnonzero(~fixed):
            facets = [f for f in range(7) if f != j]
            p = zone_points(W[j], E[facets], q_r, rng, 200, reach=3.0)
            assert np.all(p @ G[facets].T >= q_r - 1e-9)


def test_nearer_normal_root_was_unsafe():
    """The old rule (root nearer e_l) differs from the paper's on some simplices, where the
    contact's own wrench falls outside its own zone: what the run-time check catches."""
    rng = np.random.default_rng(3)
    differs = 0
    for _ in range(400):
        W, E, Q = random_simplex(rng)
        fixed = np.zeros(7, bool)
        fixed[rng.choice(7, 4, replace=False)] = True
        q_r = 0.5 * Q
        G = paper_fixed_normals(W, fixed, q_r, E)
        old = E.copy()
        for facet in range(7):
            fx = [i for i in range(7) if i != facet and fixed[i]]
            mv = [i for i in range(7) if i != facet and not fixed[i]]
            A = np.array([W[i] for i in fx] + [W[i] - W[mv[0]] for i in mv[1:]])
            rhs = np.array([q_r] * len(fx) + [0.0] * (len(mv) - 1))
            _, sv, vt = np.linalg.svd(A)
            kdir = vt[-1]
            g0 = np.linalg.lstsq(A, rhs, rcond=None)[0]
            g0 -= (g0 @ kdir) * kdir
            if g0 @ g0 > 1:
                continue
            r = np.sqrt(1 - g0 @ g0)
            g1, g2 = g0 + r * kdir, g0 - r * kdir
            old[facet] = g1 if g1 @ E[facet] >= g2 @ E[facet] else g2
        if not np.allclose(old, G):
            differs += 1
            assert not zones_hold(W, ~fixed, q_r, old, ~np.eye(7, dtype=bool))
    assert differs > 0


# --- On parts ---------------------------------------------------------------------------

def _frame(result):
    d = result.to_dict()
    return np.asarray(d["frame"]["center_of_mass"]), float(d["frame"]["torque_scale"])


def _wrench(p, n, c, L):
    return np.hstack([n, np.cross(p - c, n) / L])


def _sample_regions(result, samples, rng):
    """(samples, n, 6) wrenches: fixed contacts as they are, a uniform random point of a random
    member triangle of each region (a corner every third sample), the triangle's own normal."""
    d = result.to_dict()
    c, L = _frame(result)
    cs = result.contact_set
    contacts = d["fixture"]["contacts"]
    regions = {r["contact"]: r for r in d["icr"]["regions"]}
    out = np.empty((samples, len(contacts), 6))
    for j, con in enumerate(contacts):
        if j not in regions:
            out[:, j] = _wrench(np.asarray(con["point"]), np.asarray(con["normal"]), c, L)
            continue
        members = np.asarray(regions[j]["candidates"])
        pick = rng.choice(members, samples)
        tri = cs.vertices[cs.faces[pick]]  # (s, 3, 3)
        bary = rng.dirichlet(np.ones(3), samples)
        bary[::3] = np.eye(3)[rng.integers(0, 3, len(bary[::3]))]
        if not regions[j]["seed_whole"]:
            bary[pick == members[0]] = 1.0 / 3.0  # only the contact point on that triangle
        p = np.einsum("sk,skd->sd", bary, tri)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        # The mesh is wound outwards; contact normals point into the part.
        n = -n
        out[:, j] = _wrench(p, n, c, L)
    return out


def _region_area(result):
    cs = result.contact_set
    out = {}
    for r in result.to_dict()["icr"]["regions"]:
        tri = cs.vertices[cs.faces[np.asarray(r["candidates"])]]
        out[r["contact"]] = 0.5 * np.linalg.norm(
            np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    return out


CASES = {
    "box-2": ("box_part", [{"point": [-1.0, -0.5, -0.5]}, {"point": [1.0, 0.5, -0.5]}]),
    "box-3": ("box_part", [{"point": [-1.0, -0.5, -0.5]}, {"point": [1.0, 0.5, -0.5]},
                           {"point": [0.0, -1.0, 0.0]}]),
    "bracket-1": ("bracket_part", [{"point": [2.0, 1.5, 0.0]}]),
    "bracket-4": ("bracket_part", [{"point": [2.0, 1.5, 0.0]}, {"point": [0.0, 1.5, 1.5]},
                                   {"point": [3.5, 0.5, 0.6]}, {"point": [2.0, 0.0, 0.3]}]),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_paper_zones_on_parts(case, request):
    """Default (refined) contact mesh: no sampled combination below the promise."""
    name, fixed = CASES[case]
    part = request.getfixturevalue(name)
    kw = dict(fixed=fixed, restarts=2, kicks=5, target_candidates=3000, upper_bound=False,
              alpha=0.5)
    default = fc.solve(part, **kw)
    paper = fc.solve(part, zones="paper", **kw)
    assert default.to_dict()["icr"] == paper.to_dict()["icr"], "paper zones are the default"
    assert paper.icr.zones == "paper"
    assert PAPER_ZONES_FALLBACK not in [w.message for w in paper.warnings]
    rng = np.random.default_rng(0)
    combos = _sample_regions(paper, 4000, rng)
    floor = paper.icr.min_quality
    worst = min(qhull_ball_radius(w) for w in combos)
    assert worst >= floor * (1 - 1e-9), f"{worst:.5g} below the promised {floor:.5g}"


@pytest.mark.parametrize("case", sorted(CASES))
def test_paper_regions_contain_proven_ones(case, request):
    """On one contact mesh (the input triangles, ``max_edge=inf``, so that neither solve
    refines it its own way) every proven region is inside the paper region of its contact."""
    name, fixed = CASES[case]
    part = request.getfixturevalue(name)
    kw = dict(fixed=fixed, restarts=2, kicks=5, max_edge=np.inf, upper_bound=False, alpha=0.5)
    paper = fc.solve(part, zones="paper", **kw)
    proven = fc.solve(part, zones="proven", **kw)
    assert (paper.icr.zones, proven.icr.zones) == ("paper", "proven")
    assert [c.candidate for c in paper.fixture.contacts] == \
        [c.candidate for c in proven.fixture.contacts]
    grown = 0
    for rp, rq in zip(paper.icr.regions, proven.icr.regions, strict=True):
        assert rp.contact == rq.contact
        assert set(rq.candidates.tolist()) <= set(rp.candidates.tolist())
        grown += len(rp.candidates) > len(rq.candidates)
    if name == "box_part":  # finely meshed: the enlargement shows
        assert grown > 0
    a_paper, a_proven = _region_area(paper), _region_area(proven)
    assert sum(a_paper.values()) >= sum(a_proven.values())
    combos = _sample_regions(paper, 2000, np.random.default_rng(1))
    worst = min(qhull_ball_radius(w) for w in combos)
    assert worst >= paper.icr.min_quality * (1 - 1e-9)


def test_no_fixed_contacts_report_proven(box_part):
    r = fc.solve(box_part, restarts=1, kicks=0, target_candidates=1000, upper_bound=False)
    assert r.icr.zones == "proven"


def test_failed_check_falls_back_to_proven_zones(box_part, monkeypatch):
    """If section 3.4's planes ever fail the run-time check, the proven zones are used and a
    warning says so (forced here with a plane that leaves a contact outside its own zone)."""
    import fixture_core.regions as regions

    real = regions.paper_fixed_normals

    def broken(Wf, fixed, q_r, normals):
        out = real(Wf, fixed, q_r, normals)
        out[int(np.flatnonzero(~fixed)[0])] *= -1.0
        return out

    fixed = [{"point": [-1.0, -0.5, -0.5]}, {"point": [1.0, 0.5, -0.5]}]
    kw = dict(fixed=fixed, restarts=1, kicks=0, target_candidates=1000, upper_bound=False,
              alpha=0.5)
    proven = fc.solve(box_part, zones="proven", **kw)
    monkeypatch.setattr(regions, "paper_fixed_normals", broken)
    r = fc.solve(box_part, **kw)
    assert r.icr.zones == "proven"
    assert any(w.code == "paper_zones_fallback" and w.message == PAPER_ZONES_FALLBACK
               for w in r.warnings)
    assert r.to_dict()["icr"] == proven.to_dict()["icr"]
