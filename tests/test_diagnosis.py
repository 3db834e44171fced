"""Warnings name the cause of a weak fixture; contacts="auto" finds the count that holds.

Qualities are checked with Qhull on wrenches computed here from the returned contacts and
frame, never with the library's quality helpers.
"""

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

import fixture_core as fc
from fixture_core.notices import CODES

FAST = {"target_candidates": 4000, "upper_bound": False, "restarts": 3}


def qhull_quality(result) -> float:
    """Ferrari-Canny quality of the result's fixture, from its points and normals."""
    d = result.to_dict()
    c = np.asarray(d["frame"]["center_of_mass"])
    L = d["frame"]["torque_scale"]
    p = np.array([x["point"] for x in d["fixture"]["contacts"]])
    n = np.array([x["normal"] for x in d["fixture"]["contacts"]])
    W = np.hstack([n, np.cross(p - c, n) / L])
    hull = ConvexHull(W)
    offsets = hull.equations[:, -1]  # unit normal . x + offset = 0, outward normals
    assert np.all(offsets < 0), "the origin is not strictly inside the hull"
    return float(np.min(-offsets))


def codes(result):
    return [w["code"] for w in result.to_dict()["warnings"]]


@pytest.fixture(scope="module")
def plate():
    return fc.load_part(trimesh.creation.box((100.0, 100.0, 0.5)))


@pytest.fixture(scope="module")
def octagon():
    return fc.load_part(trimesh.creation.cylinder(radius=30, height=20, sections=8))


def test_thin_plate_has_too_few_contacts_and_names_eight(plate):
    r = fc.solve(plate, **FAST)
    q = qhull_quality(r)
    assert q < 0.05
    assert "nearly_symmetric" not in codes(r)
    w = next(w for w in r.to_dict()["warnings"] if w["code"] == "too_few_contacts")
    assert w["contacts"] == 8, w
    assert w["quality"] >= 0.05 and "8 contacts give Q = " in w["message"]
    assert w["tried"][0] == {"contacts": 8, "quality": w["quality"]}


def test_thin_plate_auto_picks_eight_or_more_contacts(plate):
    r = fc.solve(plate, contacts="auto", **FAST)
    d = r.to_dict()
    n = len(d["fixture"]["contacts"])
    assert n >= 8
    q = qhull_quality(r)
    assert q > 0.1
    assert q == pytest.approx(d["fixture"]["quality"], rel=1e-6)
    tried = d["contacts_tried"]
    assert [t["contacts"] for t in tried] == list(range(7, n + 1))
    assert tried[0]["quality"] < 0.05 <= tried[-1]["quality"]
    assert all(t["quality"] < 0.05 for t in tried[:-1])  # the smallest count that holds
    assert "too_few_contacts" not in codes(r)
    assert d["upper_bound"] is None


def test_octagon_with_badly_placed_fixed_contacts_is_constrained(octagon):
    a = np.radians(22.5)
    d = np.array([np.cos(a), np.sin(a), 0.0])
    t = np.array([-d[1], d[0], 0.0])
    R = 30 * np.cos(a)
    # Three locators crowded on one side face: the free contacts cannot make up for them.
    fixed = [{"point": list(R * d - 3 * t)}, {"point": list(R * d + 3 * t)},
             {"point": list(R * d + [0, 0, 5])}]
    r = fc.solve(octagon, fixed=fixed, **FAST)
    q = qhull_quality(r)
    assert q < 0.05
    w = next(w for w in r.to_dict()["warnings"] if w["code"] == "constrained")
    assert w["constraints"] == ["fixed"]
    assert "3 fixed contacts" in w["message"]
    assert w["quality"] >= max(2 * q, 0.05)
    assert "nearly_symmetric" not in codes(r)
    # Independently: the same part without the fixed contacts does hold far better.
    free = fc.solve(octagon, **FAST)
    assert qhull_quality(free) >= max(2 * q, 0.05)


def test_sphere_is_only_nearly_symmetric():
    r = fc.solve(trimesh.creation.icosphere(subdivisions=3), **FAST)
    assert codes(r) == ["nearly_symmetric"] or codes(r)[0] == "nearly_symmetric"
    assert not {"too_few_contacts", "constrained", "low_quality"} & set(codes(r))


def test_every_warning_is_an_object_with_a_known_code(octagon):
    open_box = trimesh.creation.box().triangles[:-1]
    r = fc.solve(open_box, fixed=[{"point": [0.1, 0.1, 0.5 + 1e-3]}], **FAST)
    ws = r.to_dict()["warnings"]
    assert {"open_mesh", "fixed_snapped"} <= {w["code"] for w in ws}
    for w in ws:
        assert set(w) >= {"code", "message"} and w["code"] in CODES
    snapped = next(w for w in ws if w["code"] == "fixed_snapped")
    assert snapped["fixed"] == 0 and snapped["distance"] == pytest.approx(1e-3)


def test_contacts_auto_is_validated():
    with pytest.raises(fc.InvalidParameterError) as exc:
        fc.solve(trimesh.creation.box(), contacts="many")
    assert exc.value.parameter == "contacts" and "auto" in exc.value.message


def test_auto_on_a_good_part_stays_at_seven():
    r = fc.solve(trimesh.creation.box((3, 2, 1)), contacts="auto", **FAST)
    d = r.to_dict()
    assert len(d["fixture"]["contacts"]) == 7
    assert d["contacts_tried"] == [{"contacts": 7, "quality": pytest.approx(qhull_quality(r))}]
