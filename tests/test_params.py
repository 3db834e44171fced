"""fixture_core.params: parameter ranges, the size prediction and the part-relative checks.

The prediction is compared with the real contact mesh (``refine``, the builder's own code),
and the snap distances with an independent point-to-box distance written here.
"""

from __future__ import annotations

import math
import multiprocessing

import numpy as np
import pytest
import trimesh

import fixture_core as fc
from fixture_core import params as P
from fixture_core.contacts import build_contact_set, refine
from fixture_core.stl import iter_triangles, parse_stl

BOX = (30.0, 20.0, 10.0)


@pytest.fixture(scope="module")
def box():
    return fc.load_part(trimesh.creation.box(BOX))


def _meshes(bracket_mesh):
    return {
        "box": trimesh.creation.box(BOX),
        "icosphere": trimesh.creation.icosphere(3, radius=5.0),
        "bracket": bracket_mesh,
        "cylinder": trimesh.creation.cylinder(radius=1.0, height=3.0, sections=48),
    }


def test_max_edge_prediction_is_within_the_stated_error(bracket_mesh):
    # The module docstring states 0.46-2.5x on the shared meshes; generated parts too.
    for name, mesh in _meshes(bracket_mesh).items():
        part = fc.load_part(mesh)
        measure = fc.PartMeasure.of(part)
        for div in (10, 30, 60):
            h = part.size / div
            actual = len(refine(part.mesh.vertices, part.mesh.faces, h)[1])
            predicted = P.predict_candidates(measure, h, 20_000)
            assert 0.4 <= predicted / actual <= 2.6, (name, div, predicted, actual)


def test_target_prediction_matches_the_builder(bracket_mesh):
    for name, mesh in _meshes(bracket_mesh).items():
        part = fc.load_part(mesh)
        measure = fc.PartMeasure.of(part)
        for target in (3000, 12_000):
            actual = len(build_contact_set(part, None, target))
            predicted = P.predict_candidates(measure, None, target)
            assert 0.7 <= predicted / actual <= 1.45, (name, target, predicted, actual)
    part = fc.load_part(trimesh.creation.box(BOX))
    assert P.predict_candidates(fc.PartMeasure.of(part), math.inf, 20_000) == 12


def test_measure_from_triangles_is_the_part_measure(box):
    tri = np.asarray(trimesh.creation.box(BOX).triangles)
    a, b = fc.PartMeasure.of_triangles(tri), fc.PartMeasure.of(box)
    assert a.triangles == b.triangles == 12
    # Independent: the box's area and the sum of squared edges of its 12 right triangles.
    assert a.area == pytest.approx(2 * (30 * 20 + 30 * 10 + 20 * 10))
    legs = [(30, 20), (30, 10), (20, 10)]
    assert a.edge_sq == pytest.approx(sum(4 * 2 * (x * x + y * y) for x, y in legs))
    assert a.size == pytest.approx(b.size) == pytest.approx(math.sqrt(30**2 + 20**2 + 10**2))


def test_default_job_is_accepted_and_estimated(box):
    est = fc.check_job({}, fc.PartMeasure.of(box))
    assert est.candidates == 20_000 and est.members == 7 * 20_000
    assert 0 < est.result_bytes < 2 * 2**20 and est.memory_bytes < 2**30


@pytest.mark.parametrize("params, limit, parameter", [
    ({"max_edge": 0.01}, "max_candidates", "max_edge"),
    ({"target_candidates": 1_000_000, "contacts": 64, "alpha": 0.01}, "max_result_bytes",
     "contacts"),
])
def test_oversized_jobs_name_the_limit_and_the_prediction(box, params, limit, parameter):
    with pytest.raises(fc.LimitExceededError) as info:
        fc.check_job(params, fc.PartMeasure.of(box))
    err = info.value
    assert err.limit == limit and err.parameter == parameter
    assert err.predicted > err.limit_value == getattr(P.DEFAULT_LIMITS, limit)
    assert str(err.predicted) in err.message and limit in err.message


def test_memory_limit_refuses_a_job_the_worker_could_not_hold(box):
    params = {"target_candidates": 1_000_000, "contacts": 64, "alpha": 0.01}
    limits = fc.JobLimits(max_result_bytes=2**40, max_memory_bytes=8 * 2**30)
    with pytest.raises(fc.LimitExceededError) as info:
        fc.check_job(params, fc.PartMeasure.of(box), limits)
    assert info.value.limit == "max_memory_bytes" and info.value.predicted > 8 * 2**30
    # The reliability job of issue 11 (100k candidates, 64 contacts) stays acceptable.
    fc.check_job({"target_candidates": 100_000, "contacts": 64, "alpha": 0.01},
                 fc.PartMeasure.of(box), fc.JobLimits(max_memory_bytes=4 * 2**30))


@pytest.mark.parametrize("params, parameter", [
    ({"min_distance": 1e300}, "min_distance"),
    ({"torque_scale": 1e-300}, "torque_scale"),
    ({"torque_scale": 1e300}, "torque_scale"),
    ({"max_edge": 1e-300}, "max_edge"),
    ({"forbidden": {"cones": [{"direction": [1e-320, 0, 0], "angle_deg": 30}]}},
     "forbidden.cones[0].direction"),
    ({"upper_bound": "yes"}, "upper_bound"),
    ({"restarts": 1001}, "restarts"),
    ({"kicks": 10_001}, "kicks"),
    ({"target_candidates": 6}, "target_candidates"),
])
def test_part_relative_and_range_checks_name_the_parameter(box, params, parameter):
    with pytest.raises(fc.InvalidParameterError) as info:
        fc.check_job(params, fc.PartMeasure.of(box))
    assert info.value.parameter == parameter
    assert not isinstance(info.value, fc.LimitExceededError)


def _box_distance(p, lo, hi):
    """Distance from p to the surface of the axis-aligned box [lo, hi] (inside or out)."""
    p, lo, hi = map(np.asarray, (p, lo, hi))
    if np.all(p >= lo) and np.all(p <= hi):
        return float(np.min(np.r_[p - lo, hi - p]))
    return float(np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0)))


def test_surface_distance_in_chunks_matches_the_box_geometry(box):
    rng = np.random.default_rng(3)
    mesh = trimesh.creation.box(BOX).subdivide().subdivide()
    data = mesh.export(file_type="stl")
    lo, hi = -np.asarray(BOX) / 2, np.asarray(BOX) / 2
    points = rng.uniform(-25, 25, (20, 3))
    got = P.surface_distance(points, iter_triangles(data, chunk=17))
    want = [_box_distance(p, lo, hi) for p in points]
    assert np.allclose(got, want, atol=1e-5)
    # The chunks are the file's triangles, in order.
    assert np.array_equal(np.concatenate(list(iter_triangles(data, chunk=17))), parse_stl(data))


def test_snapping_is_checked_with_the_solver_tolerance(box):
    m = fc.PartMeasure.of(box)
    tol = fc.DEFAULT_TOLERANCES.snap(m.size)
    fixed = [{"point": [15.0, 0.0, 0.0]}, 3, {"point": [0.0, 0.0, 5.0 + 2 * tol]}]
    with pytest.raises(fc.SnapError) as info:
        fc.check_job({"fixed": fixed}, m, fixed_distances=[0.0, 2 * tol])
    assert info.value.parameter == "fixed[2].point"
    fc.check_job({"fixed": fixed}, m, fixed_distances=[0.0, 0.5 * tol])
    # And the solver refuses the same point (it is the same rule).
    with pytest.raises(fc.SnapError):
        fc.solve(box, fixed=[fixed[2]], target_candidates=500, restarts=1, upper_bound=False)


def test_worker_refuses_a_job_over_its_limits(tmp_path):
    from service.worker import run_job

    blob = tmp_path / "box.stl"
    blob.write_bytes(trimesh.creation.box(BOX).export(file_type="stl"))
    ctx = multiprocessing.get_context("spawn")
    reader, writer = ctx.Pipe(duplex=False)
    limits = {"max_candidates": 1000}
    proc = ctx.Process(target=run_job, args=(writer, "j", str(blob), {"target_candidates": 5000},
                                             str(tmp_path / "out"), 100),
                       kwargs={"limits": limits})
    proc.start()
    writer.close()
    messages = []
    try:
        while True:
            messages.append(reader.recv())
    except EOFError:
        pass
    proc.join(60)
    kind, body = messages[-1]
    assert kind == "error" and body["type"] == "/problems/limit-exceeded", messages
    assert body["limit"] == "max_candidates" and body["predicted"] == 5000
