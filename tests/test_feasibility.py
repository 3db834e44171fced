"""Infeasibility: certificates for parts no frictionless fixture can hold."""

import numpy as np
import pytest

import fixture_core as fc
from fixture_core.feasibility import infeasibility_certificate, weakest_twist
from fixture_core.wrench import wrenches


def sphere_wrenches(n=5000, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return wrenches(p, -p, np.zeros(3), 1.0)


def cylinder_wrenches(n=5000, seed=0):
    rng = np.random.default_rng(seed)
    th = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(-1.5, 1.5, n)
    side_p = np.c_[np.cos(th), np.sin(th), z]
    side_n = -np.c_[np.cos(th), np.sin(th), np.zeros(n)]
    r = np.sqrt(rng.uniform(0, 1, n))
    cap_p = np.c_[r * np.cos(th), r * np.sin(th), np.where(z > 0, 1.5, -1.5)]
    cap_n = np.c_[np.zeros((n, 2)), -np.sign(cap_p[:, 2])]
    return wrenches(np.r_[side_p, cap_p], np.r_[side_n, cap_n], np.zeros(3), 1.5)


def test_analytic_sphere_has_free_twists():
    cert = infeasibility_certificate(sphere_wrenches())
    assert cert is not None and cert.kind == "free_twist"
    assert np.allclose(cert.vector[:3], 0, atol=1e-9)  # a pure rotation, about any axis


def test_analytic_cylinder_is_free_about_its_axis():
    W = cylinder_wrenches()
    cert = infeasibility_certificate(W)
    assert cert is not None and cert.kind == "free_twist"
    np.testing.assert_allclose(np.abs(cert.vector), [0, 0, 0, 0, 0, 1], atol=1e-9)
    assert np.abs(W @ cert.vector).max() < 1e-9


def test_half_space_gives_a_separating_hyperplane(box_part):
    cs = fc.build_contact_set(box_part, max_edge=np.inf)
    W = wrenches(cs.points, cs.normals, box_part.center_of_mass, 2.0)
    up = W[:, 2] > 0.5  # only contacts pushing up: nothing holds the part down
    cert = infeasibility_certificate(W[up])
    assert cert is not None
    assert (W[up] @ cert.vector).min() >= -1e-6


def test_box_is_feasible(box_part):
    cs = fc.build_contact_set(box_part, max_edge=np.inf)
    W = wrenches(cs.points, cs.normals, box_part.center_of_mass, 2.0)
    assert infeasibility_certificate(W) is None


def test_weakest_twist_of_faceted_sphere_is_a_rotation(sphere_mesh):
    part = fc.load_part(sphere_mesh)
    cs = fc.build_contact_set(part, max_edge=np.inf)
    W = wrenches(cs.points, cs.normals, part.center_of_mass, 1.0)
    t, strength, relative = weakest_twist(W)
    assert np.linalg.norm(t[3:]) > 0.99 and relative < 0.05


def test_solve_reports_no_fixture_when_allowed_faces_cannot_close(box_part):
    top = np.flatnonzero(box_part.mesh.face_normals[:, 2] > 0.9)
    forbidden = sorted(set(range(box_part.file_triangles)) - set(box_part.face_map[top].tolist()))
    with pytest.raises(fc.NoFormClosureError) as exc:
        fc.solve(box_part, forbidden={"faces": forbidden}, target_candidates=1000)
    assert "no form-closure fixture exists" in exc.value.message
    assert exc.value.certificate is not None and len(exc.value.certificate) == 6


def test_every_face_forbidden(box_part):
    with pytest.raises(fc.NoFormClosureError) as exc:
        fc.solve(box_part, forbidden={"faces": list(range(3422))}, target_candidates=1000)
    assert exc.value.kind == "too_few_candidates"
