"""solve(): the result contract, determinism, parameters, warnings, progress and cancel."""

import json

import numpy as np
import pytest

import fixture_core as fc

from . import independent as ind
from .conftest import shared_params

FIXTURE_KEYS = {"contacts", "quality", "form_closure"}
CONTACT_KEYS = {"candidate", "face", "brep_face", "point", "normal", "fixed"}


@pytest.fixture(scope="module")
def bracket_result(bracket_part):
    return fc.solve(bracket_part, restarts=3, alternatives=2, target_candidates=4000)


def test_result_shape_is_the_contract(bracket_result):
    d = bracket_result.to_dict()
    assert json.loads(json.dumps(d)) == d  # plain JSON types only
    assert {"fixture", "initial_fixture", "alternatives", "icr", "upper_bound", "frame",
            "warnings", "stats"} <= set(d)
    for fx in [d["fixture"], d["initial_fixture"], *d["alternatives"]]:
        assert set(fx) == FIXTURE_KEYS
        assert all(set(c) == CONTACT_KEYS for c in fx["contacts"])
    assert {"alpha", "min_quality", "regions", "fixture_count"} <= set(d["icr"])
    assert all({"contact", "candidates", "faces"} <= set(r) for r in d["icr"]["regions"])
    assert {"center_of_mass", "torque_scale", "candidate_count", "max_edge"} <= set(d["frame"])
    assert {"iterations", "seconds"} <= set(d["stats"])
    assert isinstance(d["icr"]["fixture_count"], int)


def test_indices_are_consistent_with_file_and_contact_mesh(bracket_result, bracket_part):
    d = bracket_result.to_dict()
    cs = bracket_result.contact_set
    mesh = cs.to_trimesh()
    assert d["frame"]["candidate_count"] == len(mesh.faces)
    for c in d["fixture"]["contacts"]:
        assert 0 <= c["face"] < bracket_part.file_triangles
        assert 0 <= c["candidate"] < len(cs)
        assert cs.source_face[c["candidate"]] == c["face"]
        np.testing.assert_allclose(c["point"], mesh.triangles_center[c["candidate"]], atol=1e-12)
        np.testing.assert_allclose(c["normal"], -mesh.face_normals[c["candidate"]], atol=1e-9)
    for r in d["icr"]["regions"]:
        cands = np.array(r["candidates"])
        assert cands[0] == d["fixture"]["contacts"][r["contact"]]["candidate"]
        assert sorted(set(cs.source_face[cands].tolist())) == r["faces"]
        assert set(r["whole_faces"]) <= set(r["faces"])


def test_quality_reported_is_the_real_one(bracket_result):
    """Every fixture's quality is Qhull's, from its reported points and normals."""
    d = bracket_result.to_dict()
    fixtures = [d["fixture"], d["initial_fixture"], *d["alternatives"]]
    assert len(fixtures) >= 3
    for fx in fixtures:
        c, L = ind.frame(d)
        W = ind.wrenches([x["point"] for x in fx["contacts"]],
                         [x["normal"] for x in fx["contacts"]], c, L)
        assert ind.hull_quality(W) == pytest.approx(fx["quality"], abs=1e-9)
        assert fx["form_closure"] is (ind.hull_quality(W) > 0)
    assert d["fixture"]["form_closure"]


def test_upper_bound_and_ratio(bracket_result):
    d = bracket_result.to_dict()
    assert d["upper_bound"] >= d["fixture"]["quality"] > d["initial_fixture"]["quality"]
    assert 0 < d["quality_ratio"] <= 1
    assert "SLSQP" in d["stats"]["upper_bound"]["method"]


def test_alternatives_distinct_and_ordered(bracket_result):
    d = bracket_result.to_dict()
    sets = [tuple(sorted(c["candidate"] for c in f["contacts"])) for f in [d["fixture"], *d["alternatives"]]]
    assert len(set(sets)) == len(sets) and len(d["alternatives"]) <= 2
    qs = [f["quality"] for f in [d["fixture"], *d["alternatives"]]]
    assert qs == sorted(qs, reverse=True)


def test_deterministic_for_a_seed(bracket_part, bracket_result):
    # The same call as the module's result (seed 0), solved again from scratch: one solve
    # with the upper limit instead of two.
    a = bracket_result.to_dict()
    b = fc.solve(bracket_part, restarts=3, alternatives=2, target_candidates=4000).to_dict()
    for d in (a, b):
        d["stats"].pop("seconds")
    assert a == b


def test_sphere_stl_is_flagged_nearly_symmetric(sphere_mesh):
    r = fc.solve(sphere_mesh, restarts=2, target_candidates=4000)
    assert [w.code for w in r.warnings if w.code == "nearly_symmetric"]
    assert any("nearly symmetric" in w.message for w in r.warnings)
    assert r.weakest_twist["kind"] == "rotation"
    assert r.quality < 0.05


def test_cylinder_stl_is_flagged_nearly_symmetric(cylinder_mesh):
    r = fc.solve(cylinder_mesh, restarts=2, target_candidates=4000, upper_bound=False)
    assert any(w.code == "nearly_symmetric" for w in r.warnings)
    axis = np.abs(r.weakest_twist["axis"])
    assert axis[2] > 0.99  # the free-ish rotation is about the cylinder's axis


@pytest.mark.parametrize("path", shared_params())
def test_shared_meshes_all_solve(path):
    r = fc.solve(path, restarts=2)
    d = r.to_dict()
    assert d["fixture"]["form_closure"]
    nearly = any(w["code"] == "nearly_symmetric" for w in d["warnings"])
    assert nearly == (path.name == "sphere.stl"), (d["fixture"]["quality"], d["warnings"])


@pytest.mark.parametrize(
    "kwargs, parameter",
    [
        ({"contacts": 6}, "contacts"),
        ({"restarts": 0}, "restarts"),
        ({"method": "magic"}, "method"),
        ({"min_distance": -1}, "min_distance"),
        ({"torque_scale": 0}, "torque_scale"),
        ({"fixed": [1, 2, 3, 4, 5, 6, 7]}, "fixed"),
        ({"fixed": [10**6]}, "fixed[0]"),
        ({"fixed": [3, 3]}, "fixed"),
        ({"fixed": [3], "forbidden": {"faces": [3]}}, "fixed"),
        ({"forbidden": {"faces": [-1]}}, "forbidden.faces"),
        ({"forbidden": {"holes": []}}, "forbidden"),
        ({"forbidden": {"spheres": [{"center": [0, 0, 0], "radius": -1}]}}, "forbidden.spheres[0].radius"),
        ({"alpha": True}, "alpha"),
    ],
)
def test_bad_parameters_name_themselves(box_part, kwargs, parameter):
    with pytest.raises(fc.InvalidParameterError) as exc:
        fc.solve(box_part, target_candidates=1000, **kwargs)
    assert exc.value.parameter == parameter
    assert exc.value.message


def test_point_snapping(box_part):
    r = fc.solve(box_part, fixed=[{"point": [0.3, 0.2, 0.5 + 1e-3]}], target_candidates=1000,
                 upper_bound=False)
    c = [c for c in r.to_dict()["fixture"]["contacts"] if c["fixed"]][0]
    np.testing.assert_allclose(c["point"], [0.3, 0.2, 0.5], atol=1e-9)
    np.testing.assert_allclose(c["normal"], [0, 0, -1], atol=1e-9)
    assert r.stats["fixed_snap_distance"][0] == pytest.approx(1e-3)
    with pytest.raises(fc.SnapError) as exc:
        fc.solve(box_part, fixed=[{"point": [0.3, 0.2, 3.0]}], target_candidates=1000)
    assert exc.value.details["distance"] == pytest.approx(2.5)


def test_forbidden_box_sphere_and_cones(bracket_part):
    box = {"min": [-1, -1, -1], "max": [2.0, 4, 4]}
    sphere = {"center": [3.5, 1.5, 0.6], "radius": 0.6}
    cones = [{"direction": d, "angle_deg": 5} for d in ([0, 0, -1], [0, 0, 1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0])]
    r = fc.solve(bracket_part, forbidden={"boxes": [box], "spheres": [sphere], "cones": cones},
                 target_candidates=4000, upper_bound=False)
    d = r.to_dict()
    cs = r.contact_set
    cands = [c["candidate"] for c in d["fixture"]["contacts"]]
    for reg in d["icr"]["regions"]:
        cands += reg["candidates"]
    corners = cs.vertices[cs.faces[cands]]
    assert not np.any(np.all((corners >= box["min"]) & (corners <= box["max"]), axis=2))
    assert np.all(np.linalg.norm(corners - sphere["center"], axis=2) > sphere["radius"])
    n = cs.normals[cands]
    assert np.all(np.abs(n).max(axis=1) >= np.cos(np.radians(5)) - 1e-12)


def test_progress_reports_and_can_stop(box_part):
    seen = []

    def progress(phase, iteration, best):
        seen.append((phase, iteration, best))

    fc.solve(box_part, target_candidates=1000, restarts=2, progress=progress)
    phases = [p for p, _, _ in seen]
    for phase in ("contact_set", "optimize", "regions", "upper_bound"):
        assert phase in phases
    bests = [b for _, _, b in seen if b is not None]
    assert bests == sorted(bests)

    def stop(phase, iteration, best):
        return phase == "optimize" and iteration >= 3

    with pytest.raises(fc.SolveCancelled):
        fc.solve(box_part, target_candidates=1000, progress=stop)


def test_paper_method_runs_and_is_monotone(bracket_part):
    r = fc.solve(bracket_part, method="paper", restarts=2, target_candidates=3000, upper_bound=False)
    h = r.stats["quality_history"]
    assert np.all(np.diff(h) > 0) and r.to_dict()["fixture"]["form_closure"]


def test_kicks_never_lower_the_quality(bracket_part):
    plain = fc.solve(bracket_part, kicks=0, restarts=2, target_candidates=3000, upper_bound=False)
    kicked = fc.solve(bracket_part, kicks=10, restarts=2, target_candidates=3000, upper_bound=False)
    assert kicked.quality >= plain.quality
    # The same start; candidate indices may differ, since the local refinement around the
    # (different) best contacts renumbers the contact mesh.
    def where(f):
        return [(c.face, c.point, c.normal) for c in f.contacts], f.quality

    assert where(kicked.initial_fixture) == where(plain.initial_fixture)
    assert np.all(np.diff(kicked.stats["quality_history"]) > 0)
    assert kicked.stats["iterations"]["kicks"] == 10
