"""Algorithm 3: every fixture drawn from the ICRs holds the part at the promised quality.

The guarantee is checked by ``tests.independent`` (Qhull and a closed form written in the
tests, uniform random points anywhere in the region triangles with their own normals), never
by the library's quality or region code.
"""

import numpy as np
import pytest
import scipy.sparse.csgraph as csg
import trimesh

import fixture_core as fc
from fixture_core.regions import grow

from . import independent as ind
from .conftest import shared_params
from .helpers import contact_triangles, sample_guarantee

SAMPLES = 10_000


def assert_guarantee(result, file_triangles, samples=SAMPLES, label=""):
    """Sampled fixtures all reach ``icr.min_quality`` (less ``independent.QUALITY_TOL``).

    ``samples`` fixtures at uniform random points of the region triangles (the promise), and
    as many again at random corners of them (the extreme points, where a zone is tightest).
    """
    d = result.to_dict()
    floor = d["icr"]["min_quality"]
    assert floor == pytest.approx(d["icr"]["alpha"] * d["fixture"]["quality"])
    assert floor > 0
    assert np.prod([len(r["candidates"]) for r in d["icr"]["regions"]], dtype=object) == d["icr"]["fixture_count"]
    uniform = None
    for seed, at in enumerate(("uniform", "corners")):
        q, figures = sample_guarantee(result, file_triangles, samples, seed=seed, at=at)
        print(f"ICR sampling {label} ({at}): {figures['samples']} fixtures, min ratio "
              f"{figures['min_ratio']:.4f}, {figures['seconds']:.2f} s")
        assert q.min() >= floor - ind.QUALITY_TOL, (at, q.min(), floor, int((q < floor).sum()))
        uniform = q if uniform is None else uniform
    return uniform


@pytest.mark.parametrize("alpha", [0.5, 0.75, 0.9])
def test_guarantee_on_the_box(box_part, box_triangles, alpha):
    r = fc.solve(box_part, alpha=alpha, restarts=2, target_candidates=20_000, upper_bound=False)
    q = assert_guarantee(r, box_triangles, label=f"box alpha={alpha}")
    if alpha <= 0.75:
        assert r.icr.fixture_count > 1 and q.max() > q.min()


def test_guarantee_on_refined_bracket(bracket_part, bracket_mesh):
    r = fc.solve(bracket_part, restarts=2, target_candidates=20_000, upper_bound=False)
    assert_guarantee(r, bracket_mesh.triangles, label="L-bracket")
    assert r.icr.fixture_count > 1000


def test_guarantee_on_the_wedge(wedge_mesh):
    r = fc.solve(wedge_mesh, restarts=2, target_candidates=20_000, upper_bound=False)
    assert_guarantee(r, wedge_mesh.triangles, label="wedge")
    assert r.icr.fixture_count > 1000


def test_regions_hold_anywhere_on_their_triangles_not_only_at_centroids(bracket_part, bracket_mesh):
    """Member triangles are wholly in their zones: every corner of every one is checked.

    The zone of contact j is where a wrench keeps at least ``min_quality`` of support along
    every hull facet through the contact's own wrench (``shared/notes/geometry.md``); the
    facets come from Qhull here, the corners' wrenches from their own triangle's normal.
    """
    r = fc.solve(bracket_part, restarts=2, target_candidates=20_000, upper_bound=False)
    d = r.to_dict()
    c, L = ind.frame(d)
    Wf = ind.fixture_wrenches(d)
    hull = ind.ConvexHull(Wf)
    normals = hull.equations[:, :-1]
    regions = ind.region_triangles(d, np.asarray(bracket_mesh.triangles), contact_triangles(r),
                                   r.contact_set.source_face)
    floor = d["icr"]["min_quality"]
    checked = 0
    for j, reg in regions.items():
        through_j = (hull.simplices == j).any(axis=1)
        assert through_j.sum() == 6  # a simplex: every facet but the opposite one
        for key, nkey in (("candidates", "candidate_normals"), ("faces", "face_normals")):
            tri = reg[key]
            w = ind.wrenches(tri.reshape(-1, 3), np.repeat(reg[nkey], 3, axis=0), c, L)
            assert (w @ normals[through_j].T >= floor - ind.QUALITY_TOL).all(), (j, key)
            checked += len(tri)
    assert checked > 7
    cs = r.contact_set
    # Whole faces are covered by such triangles only.
    for region in d["icr"]["regions"]:
        whole = set(region["whole_faces"])
        members = region["candidates"] if region["seed_whole"] else region["candidates"][1:]
        for face in whole:
            of_face = np.flatnonzero(cs.source_face == face)
            assert set(of_face.tolist()) <= set(members)


def test_a_coarse_contact_mesh_says_when_only_the_contact_point_is_guaranteed(
        box_part, box_triangles, monkeypatch):
    import fixture_core.outcome as solver

    monkeypatch.setattr(solver, "REGION_REFINE_ROUNDS", 0)  # no local refinement
    r = fc.solve(box_part, alpha=0.9, restarts=1, target_candidates=1000, upper_bound=False)
    d = r.to_dict()
    partial = [x for x in d["icr"]["regions"] if not x["seed_whole"]]
    assert partial, "at 1,000 candidates and alpha 0.9 some contact triangle is too large"
    assert any(w["code"] == "partial_seed_region"
               and "only the contact point itself is guaranteed" in w["message"]
               for w in d["warnings"])
    for region in partial:
        seed_face = int(r.contact_set.source_face[region["candidates"][0]])
        assert seed_face not in region["whole_faces"]
    assert_guarantee(r, box_triangles, label="box, coarse")  # the contact on its own


def test_local_refinement_fits_contact_triangles_to_their_zones(monkeypatch):
    """Triangles around contacts are split until the contact's own fits its zone.

    The fixture does not move (same points, normals and quality as without refinement); the
    contact mesh gains candidates around the contacts only, stays conforming, and the
    regions hold anywhere on their triangles.
    """
    import fixture_core.outcome as solver

    # Twelve triangles, refined by the solver to about 1,000 candidates.
    twelve = trimesh.creation.box((3.0, 2.0, 1.0))
    box_part = fc.load_part(twelve)
    kw = dict(alpha=0.9, restarts=1, target_candidates=1000, upper_bound=False)
    fine = fc.solve(box_part, **kw)
    monkeypatch.setattr(solver, "REGION_REFINE_ROUNDS", 0)
    coarse = fc.solve(box_part, **kw)
    d, c = fine.to_dict(), coarse.to_dict()
    assert d["stats"]["iterations"]["region_refinement_rounds"] >= 1
    assert all(x["seed_whole"] for x in d["icr"]["regions"])
    assert not any(w["code"] == "partial_seed_region" for w in d["warnings"])
    assert d["frame"]["candidate_count"] > c["frame"]["candidate_count"]
    for name in ("fixture", "initial_fixture"):
        for a, b in zip(d[name]["contacts"], c[name]["contacts"], strict=True):
            np.testing.assert_allclose(a["point"], b["point"], atol=1e-12)
            np.testing.assert_allclose(a["normal"], b["normal"], atol=1e-12)
            assert a["face"] == b["face"]
        assert d[name]["quality"] == pytest.approx(c[name]["quality"], rel=1e-9)
    cs = fine.contact_set
    mesh = cs.to_trimesh()
    mesh.merge_vertices()
    assert mesh.is_watertight  # conforming: every edge shared by exactly two triangles
    assert mesh.area == pytest.approx(box_part.mesh.area, rel=1e-9)
    np.testing.assert_allclose(cs.points[[x["candidate"] for x in d["fixture"]["contacts"]]],
                               [x["point"] for x in d["fixture"]["contacts"]], atol=0)
    assert fine.icr.fixture_count > coarse.icr.fixture_count
    assert_guarantee(fine, twelve.triangles, label="12-triangle box")


def test_smaller_alpha_gives_larger_regions(bracket_part):
    a = fc.solve(bracket_part, alpha=0.75, target_candidates=4000, upper_bound=False)
    b = fc.solve(bracket_part, alpha=0.5, target_candidates=4000, upper_bound=False)
    # The same fixture; candidate numbers may differ, since the contact mesh is refined
    # around the contacts as far as each alpha's zones need.
    assert [(c.face, c.point, c.normal) for c in a.fixture.contacts] == \
        [(c.face, c.point, c.normal) for c in b.fixture.contacts]
    # On one contact mesh the zones of the smaller alpha contain the larger one's, so every
    # region grows. (Across the two solves the meshes differ, refined as far as each alpha
    # needed, so their fixture counts are not comparable.)
    lower = fc.regions_for(a, 0.5)
    assert lower.fixture_count > a.icr.fixture_count
    for r75, r50 in zip(a.icr.regions, lower.regions, strict=True):
        assert set(r75.candidates.tolist()) <= set(r50.candidates.tolist())


@pytest.mark.parametrize("path", shared_params())
def test_guarantee_on_shared_meshes(path):
    r = fc.solve(path, restarts=2, target_candidates=8000, upper_bound=False)
    raw = trimesh.load(path, process=False, force="mesh")  # file order, not the library's parser
    assert_guarantee(r, raw.triangles, label=path.name)


def test_more_than_seven_contacts(bracket_part, bracket_mesh):
    r = fc.solve(bracket_part, contacts=9, restarts=1, target_candidates=3000, upper_bound=False)
    d = r.to_dict()
    assert len(d["fixture"]["contacts"]) == 9 and d["fixture"]["form_closure"]
    seven = fc.solve(bracket_part, contacts=7, restarts=1, target_candidates=3000, upper_bound=False)
    assert r.quality >= seven.quality  # the 9-contact fixture grows from the 7-contact one
    assert_guarantee(r, bracket_mesh.triangles, samples=3000, label="L-bracket, 9 contacts")


def test_fixed_contacts_never_move_and_get_no_region(box_part, box_triangles):
    fixed = [5, {"point": [1.0, 0.5, -0.5]}]
    r = fc.solve(box_part, fixed=fixed, restarts=2, target_candidates=1000, upper_bound=False)
    d = r.to_dict()
    fixed_contacts = [c for c in d["fixture"]["contacts"] if c["fixed"]]
    assert len(fixed_contacts) == 2
    assert fixed_contacts[0]["face"] == 5
    np.testing.assert_allclose(fixed_contacts[1]["point"], [1.0, 0.5, -0.5], atol=1e-9)
    fixed_index = {i for i, c in enumerate(d["fixture"]["contacts"]) if c["fixed"]}
    assert fixed_index.isdisjoint(reg["contact"] for reg in d["icr"]["regions"])
    assert len(d["icr"]["regions"]) == 5
    # The initial fixture has them too, at the same places.
    init_fixed = [c for c in d["initial_fixture"]["contacts"] if c["fixed"]]
    assert [c["point"] for c in init_fixed] == [c["point"] for c in fixed_contacts]
    assert_guarantee(r, box_triangles, label="box, 2 fixed")


def test_paper_zones_with_fixed_contacts_sampled(box_part, box_triangles):
    """Section 3.4's enlarged zones (the default): sampled, and larger than the proven ones
    (tests/test_zones_paper.py checks them in wrench space and on more parts)."""
    fixed = [{"point": [-1.0, -0.5, -0.5]}, {"point": [1.0, 0.5, -0.5]}]
    kw = dict(fixed=fixed, restarts=2, target_candidates=1000, upper_bound=False, alpha=0.5)
    proven = fc.solve(box_part, zones="proven", **kw)
    paper = fc.solve(box_part, zones="paper", **kw)
    assert paper.icr.fixture_count >= proven.icr.fixture_count
    assert_guarantee(paper, box_triangles, label="box, paper zones")


def test_forbidden_faces_never_used(bracket_part):
    rng = np.random.default_rng(1)
    banned = sorted(rng.choice(bracket_part.file_triangles, bracket_part.file_triangles // 3, replace=False).tolist())
    r = fc.solve(bracket_part, forbidden={"faces": banned}, target_candidates=3000, upper_bound=False)
    d = r.to_dict()
    used = {c["face"] for c in d["fixture"]["contacts"]}
    for reg in d["icr"]["regions"]:
        used |= set(reg["faces"])
    assert used.isdisjoint(banned)


def test_min_distance_holds_across_regions(bracket_part, bracket_mesh):
    dmin = 0.8
    r = fc.solve(bracket_part, min_distance=dmin, target_candidates=3000, upper_bound=False, alpha=0.5)
    d = r.to_dict()
    pts = np.array([c["point"] for c in d["fixture"]["contacts"]])
    gaps = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(len(pts)) * 1e9
    assert gaps.min() >= dmin
    cs = r.contact_set
    regs = [cs.points[reg["candidates"]] for reg in d["icr"]["regions"]]
    for i in range(len(regs)):
        for j in range(i + 1, len(regs)):
            gap = np.linalg.norm(regs[i][:, None] - regs[j][None], axis=2).min()
            assert gap >= dmin - 1e-12
    assert_guarantee(r, bracket_mesh.triangles, samples=3000, label="L-bracket, min_distance")


@pytest.mark.parametrize("alpha", [0, 1, -0.5, 1.5, float("nan")])
def test_alpha_outside_open_interval_rejected(box_part, alpha):
    with pytest.raises(fc.InvalidParameterError) as exc:
        fc.solve(box_part, alpha=alpha)
    assert exc.value.parameter == "alpha"


def test_grow_is_the_connected_component(bracket_part):
    cs = fc.build_contact_set(bracket_part, target_candidates=3000)
    rng = np.random.default_rng(0)
    mask = rng.random(len(cs)) < 0.6
    seed = int(np.flatnonzero(mask)[0])
    got = grow(cs.adjacency, mask, seed)
    assert got[0] == seed
    sub = cs.adjacency[mask][:, mask]
    _, labels = csg.connected_components(sub, directed=False)
    idx = np.flatnonzero(mask)
    expected = idx[labels == labels[np.searchsorted(idx, seed)]]
    np.testing.assert_array_equal(np.sort(got), expected)
