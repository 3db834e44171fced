"""fixture_core.evaluate and fixture_core.regions_for: a given fixture, and a new alpha.

Every figure is checked with independent code (``tests.independent``: Qhull, exact triangle
geometry written in the tests, uniform random points anywhere in the regions), never with the
library's quality, region or distance code.
"""

import numpy as np
import pytest
import trimesh

import fixture_core as fc

from . import independent as ind
from .helpers import contact_triangles, sample_guarantee

#: A 40 x 30 x 20 box centred on the origin: its faces, inward normals and centre are known.
HALF = np.array([20.0, 15.0, 10.0])

#: Seven points on the box's faces, off its edges, with their inward normals (a good fixture,
#: close to what a solve finds).
POINTS = np.array([[-19.0, 15.0, -9.0], [16.0, -15.0, -9.0], [4.0, 12.0, 10.0],
                   [-20.0, 7.0, 5.0], [18.0, -12.0, -10.0], [20.0, -8.0, -5.0],
                   [19.0, 15.0, 9.0]])
NORMALS = np.array([[0, -1, 0], [0, 1, 0], [0, 0, -1], [1, 0, 0], [0, 0, 1], [-1, 0, 0],
                    [0, -1, 0]], np.float64)


@pytest.fixture(scope="module")
def box():
    return trimesh.creation.box(2 * HALF)


@pytest.fixture(scope="module")
def evaluation(box):
    return fc.evaluate(box, [{"point": p.tolist()} for p in POINTS], alpha=0.5,
                       upper_bound=False)


def test_quality_of_a_known_fixture_matches_qhull(evaluation):
    """The quality of seven given points equals Qhull's, from the points and normals alone."""
    L = float(np.linalg.norm(HALF))  # farthest surface point from the centre: a corner
    W = ind.wrenches(POINTS, NORMALS, np.zeros(3), L)
    expected = ind.hull_quality(W)
    assert expected > 0.01
    assert evaluation.form_closure
    assert evaluation.frame.torque_scale == pytest.approx(L, rel=1e-12)
    assert abs(evaluation.quality - expected) <= 1e-9
    d = evaluation.to_dict()
    assert d["quality"] == evaluation.quality and d["certificate"] is None
    got = np.array([c["point"] for c in d["fixture"]["contacts"]])
    np.testing.assert_allclose(got, POINTS, atol=1e-12, rtol=0)  # snapped onto the surface
    assert max(d["snap_distance"]) <= 1e-12


def test_regions_around_given_contacts_hold_their_promise(evaluation, box):
    d = evaluation.to_dict()
    assert d["icr"]["min_quality"] == pytest.approx(0.5 * d["quality"])
    for seed, at in enumerate(("uniform", "corners")):
        q, _ = sample_guarantee(evaluation, box.triangles, 4000, seed=seed, at=at)
        assert q.min() >= d["icr"]["min_quality"] - ind.QUALITY_TOL
    # Each region grows from the triangle under its own contact.
    tri = contact_triangles(evaluation)
    for region, p in zip(d["icr"]["regions"], POINTS, strict=True):
        seed_tri = tri[region["candidates"][0]][None]
        assert ind.point_in_triangle(p[None], seed_tri, 1e-9)[0]


def test_area_is_the_exact_sum_of_guaranteed_triangles(evaluation):
    tri = contact_triangles(evaluation)
    for region in evaluation.to_dict()["icr"]["regions"]:
        members = np.asarray(region["candidates"])
        if not region["seed_whole"]:
            members = members[1:]
        t = tri[members]
        area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum()
        assert region["area"] == pytest.approx(area, rel=1e-12, abs=1e-12)


def _nearest_outside(point, tri, members):
    outside = np.ones(len(tri), bool)
    outside[members] = False
    t = tri[outside]
    q = ind.closest_on_triangles(np.broadcast_to(point, (len(t), 3)).copy(), t)
    return float(np.linalg.norm(q - point, axis=1).min())


def test_max_move_every_surface_point_that_close_is_in_the_region(evaluation, box):
    """Random points of the whole surface within ``max_move`` all lie on member triangles,
    and ``max_move`` is the exact distance to the nearest non-member triangle (brute force)."""
    d = evaluation.to_dict()
    tri = contact_triangles(evaluation)
    rng = np.random.default_rng(3)
    surface = np.asarray(box.triangles, np.float64)
    moved = 0
    for region in d["icr"]["regions"]:
        j = region["contact"]
        p = np.asarray(d["fixture"]["contacts"][j]["point"])
        members = np.asarray(region["candidates"])
        r = region["max_move"]
        if not region["seed_whole"]:
            assert r == 0.0
            continue
        moved += r > 0
        exact = _nearest_outside(p, tri, members)
        assert exact - 1e-9 <= r <= exact
        # Points of the surface near the contact: uniform in the file triangles, many of them,
        # kept when within r (a ball's worth of the surface around the contact).
        pts = np.concatenate([ind.uniform_points(np.repeat(surface, 4000, axis=0), rng)])
        near = pts[np.linalg.norm(pts - p, axis=1) < r]
        # plus points on the sphere of radius r's trace: the contact pushed out by r in
        # random tangential directions
        n = np.asarray(d["fixture"]["contacts"][j]["normal"])
        u = rng.normal(size=(2000, 3))
        u -= (u @ n)[:, None] * n
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        rim = p + (r * (1 - 1e-9)) * rng.random((2000, 1)) ** 0.5 * u
        on_box = np.all(np.abs(rim) <= HALF + 1e-9, axis=1)
        near = np.vstack([near, rim[on_box]])
        t = tri[members]
        inside = np.zeros(len(near), bool)
        for k in range(len(t)):
            inside |= ind.point_in_triangle(near, np.repeat(t[k][None], len(near), 0), 1e-9)
        assert inside.all(), (j, r, int((~inside).sum()))
    assert moved >= 3


class _WithIcr:
    """A solve's result with other regions, for :func:`sample_guarantee`."""

    def __init__(self, result, icr):
        self.contact_set, self._doc = result.contact_set, {**result.to_dict(), "icr": icr.to_dict()}

    def to_dict(self):
        return self._doc


def test_regions_for_reproduces_a_solve_and_holds_at_other_alphas(box):
    r = fc.solve(box, restarts=1, kicks=2, upper_bound=False, alpha=0.75)
    same = fc.regions_for(r, 0.75)
    assert same.to_dict() == r.to_dict()["icr"]
    for alpha in (0.3, 0.9):
        icr = fc.regions_for(r, alpha)
        assert icr.min_quality == pytest.approx(alpha * r.quality)

        shim = _WithIcr(r, icr)
        for seed, at in enumerate(("uniform", "corners")):
            q, _ = sample_guarantee(shim, box.triangles, 3000, seed=seed, at=at)
            assert q.min() >= icr.min_quality - ind.QUALITY_TOL
    low, high = fc.regions_for(r, 0.3), fc.regions_for(r, 0.9)
    assert low.fixture_count >= high.fixture_count
    # A stored basis gives the same regions as the result it came from.
    import io
    buf = io.BytesIO(r.basis.to_bytes())
    assert fc.regions_for(fc.RegionBasis.load(buf), 0.3).to_dict() == low.to_dict()


def test_solve_regions_report_area_and_max_move(box):
    r = fc.solve(box, restarts=1, kicks=0, upper_bound=False)
    tri = contact_triangles(r)
    for region in r.to_dict()["icr"]["regions"]:
        assert region["area"] > 0
        members = np.asarray(region["candidates"])
        j = region["contact"]
        p = np.asarray(r.to_dict()["fixture"]["contacts"][j]["point"])
        if region["seed_whole"]:
            exact = _nearest_outside(p, tri, members)
            assert exact - 1e-9 <= region["max_move"] <= exact
        else:
            assert region["max_move"] == 0.0


def test_no_form_closure_gives_a_certificate(box):
    """All seven on the bottom and top faces: nothing resists a sideways push."""
    pts = [[-8, -5, -10], [9, 6, -10], [0, 0, -10], [6, 2, 10], [-6, -2, 10], [0, 5, 10],
           [3, -3, -10]]
    e = fc.evaluate(box, [{"point": p} for p in pts], upper_bound=False, optimise=True)
    assert not e.form_closure and e.quality == 0.0 and e.icr is None and e.optimised is None
    cert = e.certificate
    assert cert is not None
    n = np.array([[0, 0, 1]] * 3 + [[0, 0, -1]] * 3 + [[0, 0, 1]], np.float64)
    W = ind.wrenches(np.asarray(pts, np.float64), n, np.zeros(3), e.frame.torque_scale)
    v = np.asarray(cert["vector"])
    assert np.linalg.norm(v) == pytest.approx(1.0)
    assert (W @ v >= -1e-9).all()
    assert e.to_dict()["icr"] is None


def test_faces_and_optimise(box):
    """Contacts as face indices; Algorithm 2 from them raises the quality (Qhull-checked)."""
    r = fc.solve(box, restarts=1, kicks=0, upper_bound=False)
    start = [{"point": list(c.point)} for c in r.initial_fixture.contacts]
    e = fc.evaluate(box, start, optimise=True, upper_bound=False)
    assert e.form_closure
    opt = e.optimised
    assert opt.fixture.quality > e.quality
    d = opt.to_dict()
    c, L = ind.frame(e.to_dict())
    W = ind.wrenches([x["point"] for x in d["fixture"]["contacts"]],
                     [x["normal"] for x in d["fixture"]["contacts"]], c, L)
    assert abs(ind.hull_quality(W) - opt.fixture.quality) <= 1e-9
    assert any(d["moved"]) and d["icr"]["min_quality"] == pytest.approx(0.75 * opt.fixture.quality)
    # Faces as plain indices or {"face": f}: the contact is the file face's centroid.
    faces = [0, 2, {"face": 4}, 6, 8, {"face": 10}, 11]
    f = fc.evaluate(box, faces, upper_bound=False).to_dict()
    tri = np.asarray(box.triangles)
    for c, want in zip(f["fixture"]["contacts"], [0, 2, 4, 6, 8, 10, 11], strict=True):
        assert c["face"] == want
        np.testing.assert_allclose(c["point"], tri[want].mean(axis=0), atol=1e-12)


def test_errors_name_the_contacts(box):
    with pytest.raises(fc.InvalidParameterError, match="7 to") as err:
        fc.evaluate(box, [0, 1, 2])
    assert err.value.parameter == "contacts"
    with pytest.raises(fc.InvalidParameterError, match="same contact"):
        fc.evaluate(box, [0, 0, 2, 4, 6, 8, 10])
    with pytest.raises(fc.SnapError) as err:
        fc.evaluate(box, [{"point": [100, 0, 0]}, 1, 2, 3, 4, 5, 6])
    assert err.value.parameter == "contacts[0].point"
    with pytest.raises(fc.InvalidParameterError) as err:
        fc.evaluate(box, [{"point": p.tolist()} for p in POINTS], alpha=1.0)
    assert err.value.parameter == "alpha"
    r = fc.solve(box, restarts=1, kicks=0, upper_bound=False)
    for bad in (0.0, 1.0, -1, float("nan"), True):
        with pytest.raises(fc.InvalidParameterError):
            fc.regions_for(r, bad)


def test_the_contact_mesh_is_refined_under_contacts_whose_triangle_exceeds_the_zone():
    """On a coarse contact mesh a contact's own triangle can be larger than its zone: the
    triangles under it are split (as a solve does) until every region holds its seed."""
    box = trimesh.creation.box((30, 20, 10))
    pts = [[-10, 10, -3], [8, -10, -3], [2, 6, 5], [-15, 4, 2], [12, -7, -5], [15, -5, -2],
           [10, 10, 3]]
    coarse = fc.evaluate(box, [{"point": p} for p in pts], upper_bound=False, max_edge=float("inf"))
    e = fc.evaluate(box, [{"point": p} for p in pts], upper_bound=False)
    assert not all(r.seed_whole for r in coarse.icr.regions)  # the 12 input triangles
    assert e.stats["region_refinement_rounds"] >= 1
    assert all(r.seed_whole and r.max_move > 0 for r in e.icr.regions)
    q, _ = sample_guarantee(e, box.triangles, 3000, seed=1)
    assert q.min() >= e.icr.min_quality - ind.QUALITY_TOL
