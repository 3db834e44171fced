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


def _heptagonal_prism():
    """``trimesh.creation.cylinder(sections=7)``: file triangles and the side-face mask.

    The side faces are told apart from the caps by the test's own normals from the corners.
    """
    import trimesh

    tri = trimesh.creation.cylinder(radius=1.0, height=2.0, sections=7).triangles
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return tri, np.abs(n[:, 2]) < 0.5


@pytest.mark.parametrize("target", [2000, 3000, 20_000])
def test_heptagonal_prism_without_caps_gets_the_free_twist_certificate(target):
    """Issue 10, item 4: the rank test must see the free translation along the axis.

    With the caps forbidden every allowed normal is horizontal, so the translation along z
    is resisted by no contact: ``W t = 0``. The Gram matrix put ``s_min / s_max`` at 1.2e-8
    (its noise floor), above the old tolerance, and the user got ``search_exhausted`` (at
    2,000 candidates; at 3,000 the noise happened to fall below it).
    """
    tri, side = _heptagonal_prism()
    part = fc.load_part(tri)
    assert part.watertight and side.sum() == 14
    caps = np.flatnonzero(~side).tolist()
    with pytest.raises(fc.NoFormClosureError) as info:
        fc.solve(part, forbidden={"faces": caps}, restarts=1, target_candidates=target)
    err = info.value
    assert err.kind == "free_twist", err.message
    t = np.asarray(err.certificate)
    assert np.linalg.norm(t) == pytest.approx(1.0)

    # Independent check: wrenches of random points on the side faces, normals from the
    # triangles' own corners, about the prism's centre (by symmetry the origin).
    rng = np.random.default_rng(3)
    sides = tri[side]
    pick = rng.integers(0, len(sides), 20_000)
    bary = rng.dirichlet(np.ones(3), len(pick))
    p = np.einsum("sk,skd->sd", bary, sides[pick])
    n = np.cross(sides[pick, 1] - sides[pick, 0], sides[pick, 2] - sides[pick, 0])
    n = -n / np.linalg.norm(n, axis=1, keepdims=True)  # inward: the direction a locator pushes
    for L in (1.0, 2.0):  # the torque scale the solver used is not in the error
        W = np.hstack([n, np.cross(p, n) / L])
        assert np.abs(W @ t).max() < 1e-9
    # And it is the translation along the axis, the only twist these contacts leave free.
    np.testing.assert_allclose(np.abs(t), [0, 0, 1, 0, 0, 0], atol=1e-9)


def test_rank_ratio_by_svd_is_at_rounding_level_for_the_prism():
    tri, side = _heptagonal_prism()
    part = fc.load_part(tri)
    cs = fc.build_contact_set(part, target_candidates=3000)
    allowed = side[cs.source_face]
    W = wrenches(cs.points[allowed], cs.normals[allowed], part.center_of_mass, 1.0)
    _, _, relative = weakest_twist(W)
    # Independent reference: numpy's full SVD of W itself.
    s = np.linalg.svd(W, compute_uv=False)
    assert relative < 1e-12 and s[-1] / s[0] < 1e-12
    assert relative == pytest.approx(s[-1] / s[0], abs=1e-13)
