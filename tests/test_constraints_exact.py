"""Forbidden boxes and spheres hold for every point of every triangle a result uses.

Every check here uses geometry written in this file, not :mod:`fixture_core.trigeom`:
Sutherland-Hodgman clipping of the triangle against the box's six slabs, Ericson's
Voronoi-region closest point for spheres, and dense sampling of points in each triangle
(a barycentric grid plus random points).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import fixture_core as fc
from fixture_core.constraints import allowed_candidates, refine_for_forbidden
from fixture_core.contacts import build_contact_set
from fixture_core.trigeom import closest_points, triangles_meet_box, triangles_meet_sphere

from .conftest import SHARED_MESHES, needs_shared

# ---------------------------------------------------------------- independent geometry


def clip_to_box(tri, lo, hi):
    """The part of a triangle inside a closed box, as a polygon (Sutherland-Hodgman)."""
    poly = [np.asarray(p, float) for p in tri]
    for axis in range(3):
        for bound, sign in ((lo[axis], -1.0), (hi[axis], 1.0)):
            # Keep sign * (x[axis] - bound) <= 0.
            out = []
            for i, p in enumerate(poly):
                q = poly[(i + 1) % len(poly)]
                fp, fq = sign * (p[axis] - bound), sign * (q[axis] - bound)
                if fp <= 0:
                    out.append(p)
                if (fp < 0 < fq) or (fq < 0 < fp):
                    out.append(p + (fp / (fp - fq)) * (q - p))
            poly = out
            if not poly:
                return []
    return poly


def polygon_area(poly):
    if len(poly) < 3:
        return 0.0
    p = np.asarray(poly)
    return 0.5 * np.linalg.norm(np.sum(np.cross(p - p[0], np.roll(p, -1, 0) - p[0]), axis=0))


def meets_box(tri, lo, hi):
    return len(clip_to_box(tri, np.asarray(lo, float), np.asarray(hi, float))) > 0


def ericson_closest(p, a, b, c):
    """Closest point of triangle abc to p (Ericson, Real-Time Collision Detection, 5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = ab @ ap, ac @ ap
    if d1 <= 0 and d2 <= 0:
        return a
    bp = p - b
    d3, d4 = ab @ bp, ac @ bp
    if d3 >= 0 and d4 <= d3:
        return b
    vc = d1 * d4 - d3 * d2
    if vc <= 0 and d1 >= 0 and d3 <= 0:
        return a + d1 / (d1 - d3) * ab
    cp = p - c
    d5, d6 = ab @ cp, ac @ cp
    if d6 >= 0 and d5 <= d6:
        return c
    vb = d5 * d2 - d1 * d6
    if vb <= 0 and d2 >= 0 and d6 <= 0:
        return a + d2 / (d2 - d6) * ac
    va = d3 * d6 - d5 * d4
    if va <= 0 and d4 - d3 >= 0 and d5 - d6 >= 0:
        return b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b)
    denom = 1.0 / (va + vb + vc)
    return a + ab * (vb * denom) + ac * (vc * denom)


def sphere_distance(tri, center):
    a, b, c = (np.asarray(x, float) for x in tri)
    return float(np.linalg.norm(ericson_closest(np.asarray(center, float), a, b, c) - center))


def samples_in(tri, rng, grid=24, extra=200):
    """Points of a triangle: a barycentric grid (corners and edges included) and random ones."""
    i, j = np.mgrid[0 : grid + 1, 0 : grid + 1]
    keep = i + j <= grid
    u, v = i[keep] / grid, j[keep] / grid
    r1, r2 = rng.random(extra), rng.random(extra)
    flip = r1 + r2 > 1
    r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
    u, v = np.r_[u, r1], np.r_[v, r2]
    a, b, c = tri
    return a + u[:, None] * (b - a) + v[:, None] * (c - a)


def near(tri, lo, hi):
    """Bounding boxes overlap: a necessary condition for any point in common."""
    return bool(np.all(tri.min(0) <= hi) and np.all(tri.max(0) >= lo))


def violations(triangles, boxes, spheres, rng):
    """Descriptions of every (triangle, shape) pair that meets, by clipping and sampling."""
    bad = []
    for t, tri in enumerate(triangles):
        for b in boxes:
            lo, hi = np.asarray(b["min"], float), np.asarray(b["max"], float)
            if not near(tri, lo, hi):
                continue
            pts = samples_in(tri, rng)
            if meets_box(tri, lo, hi) or np.any(np.all((pts >= lo) & (pts <= hi), axis=1)):
                bad.append((t, "box", b))
        for s in spheres:
            c, r = np.asarray(s["center"], float), float(s["radius"])
            if not near(tri, c - r, c + r):
                continue
            pts = samples_in(tri, rng)
            sampled = np.sqrt(np.sum((pts - c) ** 2, axis=1)).min()
            if sphere_distance(tri, c) <= r or sampled <= r:
                bad.append((t, "sphere", s))
    return bad


def used_triangles(result):
    """Every triangle the result offers a locator: contacts, region members, whole faces."""
    d = result.to_dict()
    cs, part = result.contact_set, result.part
    cands = [c["candidate"] for c in d["fixture"]["contacts"] if not c["fixed"]]
    for reg in d["icr"]["regions"]:
        cands += reg["candidates"]
    tris = list(cs.vertices[cs.faces[np.unique(cands)]])
    file_to_mesh = {int(f): k for k, f in enumerate(part.face_map)}
    whole = {f for reg in d["icr"]["regions"] for f in reg["whole_faces"]}
    tris += [part.mesh.triangles[file_to_mesh[f]] for f in sorted(whole)]
    points = np.array([c["point"] for c in d["fixture"]["contacts"]])
    return np.asarray(tris), points


def assert_clear(result, forbidden, rng):
    tris, points = used_triangles(result)
    boxes, spheres = forbidden.get("boxes", []), forbidden.get("spheres", [])
    bad = violations(tris, boxes, spheres, rng)
    assert not bad, f"{len(bad)} used triangles meet forbidden shapes, e.g. {bad[:3]}"
    for b in boxes:
        assert not np.any(np.all((points >= b["min"]) & (points <= b["max"]), axis=1))
    for s in spheres:
        assert np.all(np.linalg.norm(points - s["center"], axis=1) > s["radius"])


def interior_point(tri, rng):
    w = rng.uniform(0.25, 1.0, 3)
    return (w / w.sum()) @ tri


def inradius(tri):
    a, b, c = tri
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a))
    per = np.linalg.norm(b - a) + np.linalg.norm(c - b) + np.linalg.norm(a - c)
    return 2 * area / per


# ------------------------------------------------------------- the geometry module itself


def test_box_test_agrees_with_clipping_on_random_triangles():
    rng = np.random.default_rng(0)
    tri = rng.normal(size=(3000, 3, 3)) * rng.uniform(0.05, 1.5, (3000, 1, 1))
    tri += rng.uniform(-1.5, 1.5, (3000, 1, 3))
    lo, hi = np.array([-0.4, -0.7, -0.2]), np.array([0.5, 0.3, 0.9])
    got = triangles_meet_box(tri, lo, hi)
    eps = 1e-7
    checked, aabb_only = 0, 0
    for t in range(len(tri)):
        grown = meets_box(tri[t], lo - eps, hi + eps)
        shrunk = meets_box(tri[t], lo + eps, hi - eps)
        if grown != shrunk:
            continue  # within eps of touching: either answer is right
        checked += 1
        assert got[t] == grown, f"triangle {t}: {tri[t].tolist()}"
        aabb_only += bool(near(tri[t], lo, hi) and not grown)
    assert checked > 2900
    # The normal and edge axes were needed: these overlap the box's bounding box only.
    assert aabb_only > 50


def test_sphere_test_agrees_with_voronoi_regions_on_random_triangles():
    rng = np.random.default_rng(1)
    tri = rng.normal(size=(3000, 3, 3)) * rng.uniform(0.05, 1.5, (3000, 1, 1))
    tri += rng.uniform(-1.5, 1.5, (3000, 1, 3))
    c, r = np.array([0.1, -0.2, 0.3]), 0.6
    got = triangles_meet_sphere(tri, c, r)
    near_pts = closest_points(tri, c)
    for t in range(len(tri)):
        d = sphere_distance(tri[t], c)
        assert np.linalg.norm(near_pts[t] - c) == pytest.approx(d, abs=1e-12)
        if abs(d - r) > 1e-9:
            assert got[t] == (d <= r)
    # Every Voronoi region of the triangle occurs: a vertex, an edge, the inside.
    assert 0 < got.sum() < len(tri)


def test_tiny_shapes_inside_a_triangle_meet_it_and_touching_counts():
    tri = np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]])
    p = np.array([0.3, 0.3, 0.0])
    assert triangles_meet_sphere(tri, p, 1e-6)[0]
    assert triangles_meet_box(tri, p - 1e-6, p + 1e-6)[0]
    # Off the plane by more than the radius: separated; by exactly the radius: touching.
    assert not triangles_meet_sphere(tri, p + [0, 0, 2e-6], 1e-6)[0]
    assert triangles_meet_sphere(tri, p + [0, 0, 0.5], 0.5)[0]
    assert triangles_meet_box(tri, [0.5, 0.5, -1], [1, 1, 1])[0]  # touches the hypotenuse
    assert not triangles_meet_box(tri, [0.5 + 1e-9, 0.5 + 1e-9, -1], [1, 1, 1])[0]
    # A flat box under the triangle's plane, touching it from below.
    assert triangles_meet_box(tri, [0.1, 0.1, -1], [0.2, 0.2, 0.0])[0]
    assert not triangles_meet_box(tri, [0.1, 0.1, -1], [0.2, 0.2, -1e-12])[0]


# ------------------------------------------------------------------- solved parts


@pytest.fixture(scope="module")
def bracket_plain(bracket_part):
    return fc.solve(bracket_part, target_candidates=3000, upper_bound=False, restarts=3,
                    kicks=5)


def _used_candidate_triangles(result):
    d = result.to_dict()
    cands = [c["candidate"] for c in d["fixture"]["contacts"] if not c["fixed"]]
    for reg in d["icr"]["regions"]:
        cands += reg["candidates"]
    cs = result.contact_set
    return cs.vertices[cs.faces[np.unique(cands)]]


def test_tiny_spheres_and_boxes_inside_used_triangles(bracket_part, bracket_plain):
    rng = np.random.default_rng(2)
    used = _used_candidate_triangles(bracket_plain)
    # Contacts' own triangles first, then random region triangles.
    cs = bracket_plain.contact_set
    own = cs.vertices[cs.faces[[c.candidate for c in bracket_plain.fixture.contacts]]]
    picks = list(own) + [used[i] for i in rng.choice(len(used), 26, replace=False)]
    shapes = []
    for k, tri in enumerate(picks):
        p = interior_point(tri, rng)
        size = 0.02 * inradius(tri)
        if k % 2:
            shapes.append({"center": p.tolist(), "radius": size})
        else:
            shapes.append({"min": (p - size).tolist(), "max": (p + size).tolist()})
    # Each shape lies strictly inside one triangle: corners and centroids all miss it.
    for tri, shape in zip(picks, shapes, strict=True):
        probe = np.vstack([tri, tri.mean(0)])
        if "radius" in shape:
            assert np.all(np.linalg.norm(probe - shape["center"], axis=1) > shape["radius"])
        else:
            assert not np.any(np.all((probe >= shape["min"]) & (probe <= shape["max"]), axis=1))
    spheres = [s for s in shapes if "radius" in s]
    boxes = [s for s in shapes if "radius" not in s]
    forbidden = {"boxes": boxes, "spheres": spheres}
    r = fc.solve(bracket_part, forbidden=forbidden, target_candidates=3000, upper_bound=False,
                 restarts=3, kicks=5)
    assert r.fixture.form_closure
    assert_clear(r, forbidden, rng)
    assert r.frame.candidate_count > bracket_plain.frame.candidate_count  # straddlers split


def _realistic_boxes(part, result, rng, count):
    """Boxes of 2-10 % of the part's extents, centred on triangles the result uses."""
    extents = np.ptp(part.bounds, axis=0)
    used = _used_candidate_triangles(result)
    boxes = []
    for i in rng.choice(len(used), count, replace=False):
        half = 0.5 * rng.uniform(0.02, 0.10, 3) * extents
        c = interior_point(used[i], rng)
        boxes.append({"min": (c - half).tolist(), "max": (c + half).tolist()})
    return boxes


def _missed_by_probes(triangles, boxes):
    """Pairs (triangle, box) that meet although no corner nor the centroid is in the box."""
    out = 0
    for t in triangles:
        probe = np.vstack([t, t.mean(0)])
        for b in boxes:
            lo, hi = np.asarray(b["min"]), np.asarray(b["max"])
            if near(t, lo, hi) and meets_box(t, lo, hi):
                out += not np.any(np.all((probe >= lo) & (probe <= hi), axis=1))
    return out


def _check_realistic_boxes(part, seeds, target_candidates=3000):
    opts = dict(target_candidates=target_candidates, upper_bound=False, restarts=2, kicks=5,
                alpha=0.5)
    plain = fc.solve(part, **opts)
    plain_tris, _ = used_triangles(plain)
    missed = 0
    for seed in range(seeds):
        rng = np.random.default_rng([3, seed])
        forbidden = {"boxes": _realistic_boxes(part, plain, rng, 6)}
        # How many triangles the old centroid-and-corner test would have let through.
        missed += _missed_by_probes(plain_tris, forbidden["boxes"])
        r = fc.solve(part, forbidden=forbidden, **opts)
        assert_clear(r, forbidden, rng)
        # The whole candidate set, both ways: allowed ones miss every box, and every
        # offerable candidate refused meets one.
        cs = r.contact_set
        allowed = allowed_candidates(cs, part, forbidden)
        tris = cs.vertices[cs.faces]
        assert not violations(tris[allowed], forbidden["boxes"], [], rng)
        for t in tris[cs.offerable & ~allowed]:
            assert any(meets_box(t, np.asarray(b["min"]), np.asarray(b["max"]))
                       for b in forbidden["boxes"])
    assert missed > 0, "no box needed the exact test: the cases do not test it"


@pytest.mark.parametrize("which", ["bracket_part", "box_part"])
def test_random_realistic_boxes(request, which):
    _check_realistic_boxes(request.getfixturevalue(which), seeds=4)


@needs_shared
@pytest.mark.parametrize("name", ["featuretype.stl", "idler_riser.stl", "nist_ctc03.stl"])
def test_random_realistic_boxes_on_shared_meshes(name):
    path = SHARED_MESHES / name
    if not path.is_file():
        pytest.skip(f"{path} not found")
    _check_realistic_boxes(fc.load_part(path.read_bytes()), seeds=2, target_candidates=5000)


def test_random_realistic_spheres_on_the_paper_box(box_part):
    opts = dict(target_candidates=3000, upper_bound=False, restarts=2, kicks=5, alpha=0.5)
    plain = fc.solve(box_part, **opts)
    rng = np.random.default_rng(4)
    extents = np.ptp(box_part.bounds, axis=0)
    used = _used_candidate_triangles(plain)
    spheres = [{"center": interior_point(t, rng).tolist(),
                "radius": float(rng.uniform(0.02, 0.05) * extents.max())}
               for t in used[rng.choice(len(used), 4, replace=False)]]
    forbidden = {"spheres": spheres}
    r = fc.solve(box_part, forbidden=forbidden, **opts)
    assert_clear(r, forbidden, rng)
    cs = r.contact_set
    allowed = allowed_candidates(cs, box_part, forbidden)
    tris = cs.vertices[cs.faces]
    assert not violations(tris[allowed], [], spheres, rng)
    for t in tris[cs.offerable & ~allowed]:
        assert any(sphere_distance(t, np.asarray(s["center"])) <= s["radius"] for s in spheres)


def test_split_children_keep_the_boundary_usable(box_part):
    """A box across the top face: the allowed triangles reach close to it and cover the rest."""
    cs0 = build_contact_set(box_part, target_candidates=3000)
    lo, hi = box_part.bounds
    mid = 0.5 * (lo + hi)
    ext = hi - lo
    box = {"min": (mid - [0.13 * ext[0], 0.21 * ext[1], 0.1 * ext[2]]).tolist(),
           "max": (mid + [0.17 * ext[0], 0.11 * ext[1], 0.6 * ext[2]]).tolist()}
    forbidden = {"boxes": [box]}
    cs = refine_for_forbidden(cs0, box_part, forbidden)
    assert len(cs) > len(cs0)
    np.testing.assert_array_equal(np.unique(cs.source_face), np.unique(cs0.source_face))
    allowed = allowed_candidates(cs, box_part, forbidden)
    tris = cs.vertices[cs.faces]
    top = np.flatnonzero(np.isclose(tris[:, :, 2], hi[2]).all(axis=1))
    # Independently: no allowed triangle meets the box ...
    assert not violations(tris[top[allowed[top]]], [box], [], np.random.default_rng(5))
    # ... the straddling ones are forbidden ...
    for t in top[~allowed[top]]:
        assert meets_box(tris[t], np.asarray(box["min"]), np.asarray(box["max"]))

    def area_outside(triangles):
        return sum(polygon_area(t) - polygon_area(clip_to_box(t, box["min"], box["max"]))
                   for t in triangles)

    # ... and the allowed ones cover almost all of the top face outside the box, much more
    # than the unsplit mesh's allowed triangles do.
    exact = area_outside(tris[top])
    allowed_area = sum(polygon_area(t) for t in tris[top[allowed[top]]])
    tri0 = cs0.vertices[cs0.faces]
    top0 = np.flatnonzero(np.isclose(tri0[:, :, 2], hi[2]).all(axis=1))
    allowed0 = allowed_candidates(cs0, box_part, forbidden)
    unsplit_area = sum(polygon_area(t) for t in tri0[top0[allowed0[top0]]])
    assert allowed_area >= 0.97 * exact
    assert allowed_area - unsplit_area > 0.5 * (exact - unsplit_area)
    # Allowed triangles come within an eighth of the mesh size of the box.
    gap = []
    for t in tris[top[allowed[top]]]:
        pts = samples_in(t, np.random.default_rng(0), grid=4, extra=0)
        gap.append(np.linalg.norm(pts - np.clip(pts, box["min"], box["max"]), axis=1).min())
    h = np.sqrt(np.max(np.sum((tri0[top0][:, [1, 2, 0]] - tri0[top0]) ** 2, axis=2)))
    assert min(gap) < h / 8


def test_approach_cones_hold_on_every_used_triangle(bracket_part):
    dirs = ([0, 0, -1], [0, 0, 1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0])
    cones = [{"direction": d, "angle_deg": 10} for d in dirs]
    r = fc.solve(bracket_part, forbidden={"cones": cones}, target_candidates=3000,
                 upper_bound=False, restarts=2, kicks=5)
    tris, _ = used_triangles(r)
    # The inward normal from the corners (outward winding), not the contact set's normals.
    n = -np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    cos = n @ np.asarray(dirs, float).T
    assert np.all(cos.max(axis=1) >= np.cos(np.radians(10)) - 1e-9)
    for c in r.to_dict()["fixture"]["contacts"]:
        assert max(np.dot(c["normal"], d) for d in dirs) >= np.cos(np.radians(10)) - 1e-9


def test_splitting_is_bounded(box_part):
    """Many shapes of about the mesh size: at most 1.5x the candidates, file order kept."""
    cs0 = build_contact_set(box_part, target_candidates=3000)
    rng = np.random.default_rng(6)
    centers = cs0.points[rng.choice(len(cs0), 40, replace=False)]
    forbidden = {"spheres": [{"center": c.tolist(), "radius": 0.08} for c in centers]}
    cs = refine_for_forbidden(cs0, box_part, forbidden)
    assert len(cs0) < len(cs) <= 1.5 * len(cs0)
    # Children lie in their source face: every corner on the file triangle's plane.
    file_to_mesh = {int(f): k for k, f in enumerate(box_part.face_map)}
    src = box_part.mesh.triangles[[file_to_mesh[int(f)] for f in cs.source_face]]
    n = np.cross(src[:, 1] - src[:, 0], src[:, 2] - src[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    off = np.einsum("nvj,nj->nv", cs.vertices[cs.faces] - src[:, :1], n)
    assert np.abs(off).max() < 1e-12
    assert np.abs(cs.areas.sum() - cs0.areas.sum()) < 1e-9 * cs0.areas.sum()


def test_input_triangles_kept_with_max_edge_inf(box_part):
    """``max_edge=inf`` keeps the input triangles: straddlers are forbidden whole, not split."""
    rng = np.random.default_rng(7)
    tri = box_part.mesh.triangles[rng.choice(len(box_part.mesh.faces), 5, replace=False)]
    spheres = [{"center": interior_point(t, rng).tolist(), "radius": 0.05 * inradius(t)}
               for t in tri]
    r = fc.solve(box_part, forbidden={"spheres": spheres}, max_edge=float("inf"), restarts=1,
                 kicks=0, upper_bound=False)
    assert r.frame.candidate_count == len(box_part.mesh.faces)
    assert_clear(r, {"spheres": spheres}, rng)


def test_a_fixed_contact_inside_a_forbidden_shape_is_refused():
    """A fixed contact inside a forbidden sphere or box contradicts the constraints given
    with it: refused naming the contact, checked with the point computed here."""
    box = trimesh.creation.box((30.0, 20.0, 10.0))
    face = int(np.argmax(box.triangles_center[:, 2]))  # a top face
    point = box.triangles_center[face]
    for shape in ({"spheres": [{"center": point.tolist(), "radius": 1.0}]},
                  {"boxes": [{"min": (point - 1).tolist(), "max": (point + 1).tolist()}]}):
        with pytest.raises(fc.InvalidParameterError) as err:
            fc.solve(box, fixed=[{"face": face}], forbidden=shape, target_candidates=500,
                     restarts=1, kicks=0, upper_bound=False)
        assert err.value.parameter == "fixed" and "forbidden box or sphere" in str(err.value)
    far = {"spheres": [{"center": (point + [0, 0, 5.0]).tolist(), "radius": 1.0}]}
    assert fc.solve(box, fixed=[{"face": face}], forbidden=far, target_candidates=500,
                    restarts=1, kicks=0, upper_bound=False).fixture.form_closure
