"""Independent checks of a result's geometric promises, for the tests.

Nothing here imports fixture_core: the wrenches, the quality (Qhull facet distances and a
closed form of our own), the triangle normals and the random points are recomputed from the
raw mesh (the file's triangles, in file order) and the result's JSON (``result.to_dict()`` or
a job's HTTP ``result``), so that a test built on them cannot share the library's blind spot.

Conventions are the specification's (``shared/notes/geometry.md``), not the library's code: a
wrench is ``w = (n, (p - c) x n / L)`` with ``n`` the unit normal pointing into the part,
``c`` the reported ``frame.center_of_mass`` and ``L`` the reported ``frame.torque_scale``;
form closure is the origin strictly inside the convex hull of the wrenches, and the quality
is the distance from the origin to the nearest facet of that hull.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

#: Slack of "sampled quality >= promised minimum", in wrench units (wrenches are O(1): unit
#: force, torque divided by the torque scale). The library merges vertices closer than
#: 1e-9 x the part size, which moves a contact's torque by up to about 2e-9; Qhull and the
#: closed form round at about 1e-14. 1e-8 covers both and is still 10^5 times smaller than
#: any quality floor the tests meet (0.005 and up), so a real violation cannot hide in it.
QUALITY_TOL = 1e-8

#: The same slack for a contact mesh read back from an STL download, whose corners are
#: float32: rounding moves a point by up to 6e-8 x its coordinates, so a torque by about
#: 1e-7 for a part centred near the origin (the candidates' normals are then taken from the
#: file faces they lie in, which the solver read from the same float32 values).
QUALITY_TOL_FLOAT32 = 1e-6


# -- wrenches and quality -----------------------------------------------------------------

def frame(result: dict) -> tuple[np.ndarray, float]:
    """(centre (3,), torque scale L) of a result's JSON."""
    f = result["frame"]
    return np.asarray(f["center_of_mass"], np.float64), float(f["torque_scale"])


def wrenches(points, normals, center, torque_scale) -> np.ndarray:
    """``(n, (p - c) x n / L)`` for points and normals of shape (..., 3): (..., 6)."""
    p = np.asarray(points, np.float64)
    n = np.asarray(normals, np.float64)
    return np.concatenate([n, np.cross(p - center, n) / torque_scale], axis=-1)


def fixture_wrenches(result: dict, which: str = "fixture") -> np.ndarray:
    """Wrenches (n, 6) of a fixture's reported contact points and normals."""
    c, L = frame(result)
    contacts = result[which]["contacts"]
    return wrenches([x["point"] for x in contacts], [x["normal"] for x in contacts], c, L)


def hull_facets(W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Qhull's facets of the hull of ``W`` ((k, 6)): unit outward normals (f, 6), offsets (f,).

    A point ``x`` is inside when ``normals @ x + offsets <= 0`` for every facet.
    """
    hull = ConvexHull(np.asarray(W, np.float64))
    return hull.equations[:, :-1], hull.equations[:, -1]


def hull_quality(W: np.ndarray) -> float:
    """Ferrari-Canny quality of the wrenches ``W`` ((k, 6)) by Qhull; 0.0 without form closure.

    Qhull refuses a flat set (affinely dependent wrenches: not form closure); otherwise the
    origin's distance to facet ``f`` is ``-offset_f``, and the origin is strictly inside when
    every one is positive.
    """
    try:
        _, offsets = hull_facets(W)
    except QhullError:
        return 0.0
    d = -offsets
    return float(d.min()) if (d > 0).all() else 0.0


def simplex_qualities(W: np.ndarray) -> np.ndarray:
    """Quality of many 7-wrench fixtures at once ((S, 7, 6) -> (S,)), 0.0 without closure.

    Written from the definition, not from the library's barycentric form: the facet
    opposite vertex ``i`` is the hyperplane ``y . x = 1`` through the other six wrenches
    (``P y = 1``), so the origin lies at distance ``1 / |y|`` on its ``< 1`` side. The
    origin is strictly inside the simplex when, for every facet, the opposite vertex is on
    that same side (``y . w_i < 1``); a facet through the origin (singular ``P``) means it
    is not. Samples whose systems are singular to working precision are handed to Qhull.
    """
    W = np.asarray(W, np.float64)
    S = len(W)
    keep = ~np.eye(7, dtype=bool)
    P = np.stack([W[:, keep[i]] for i in range(7)], axis=1)  # (S, 7, 6, 6)
    out = np.zeros(S)
    cond = np.linalg.cond(P.reshape(-1, 6, 6)).reshape(S, 7)
    ok = (cond < 1e12).all(axis=1)
    if ok.any():
        y = np.linalg.solve(P[ok], np.ones((ok.sum(), 7, 6, 1)))[..., 0]  # (s, 7, 6)
        opposite = np.einsum("sid,sid->si", y, W[ok])
        inside = (opposite < 1 - 1e-12).all(axis=1)
        dist = 1.0 / np.linalg.norm(y, axis=2)
        out[ok] = np.where(inside, dist.min(axis=1), 0.0)
    for s in np.flatnonzero(~ok):
        out[s] = hull_quality(W[s])
    return out


def qualities(W: np.ndarray) -> np.ndarray:
    """Quality of each fixture in ``W`` ((S, n, 6)): closed form for n = 7, else Qhull."""
    if W.shape[1] == 7:
        return simplex_qualities(W)
    return np.array([hull_quality(w) for w in W])


# -- triangles ----------------------------------------------------------------------------

def stl_triangles(data: bytes) -> np.ndarray:
    """(F, 3, 3) float64: an STL file's triangles in file order, read by trimesh."""
    import io

    import trimesh

    mesh = trimesh.load(io.BytesIO(data), file_type="stl", process=False)
    return np.asarray(mesh.triangles, np.float64)


def signed_volume(triangles: np.ndarray) -> float:
    """Volume enclosed by triangles (F, 3, 3); positive when they are wound outward."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def outward_unit_normals(triangles: np.ndarray) -> np.ndarray:
    """Unit normals (F, 3) by the right-hand rule of each triangle's own corners.

    Zero-area triangles (files have them) get NaN, so that using one fails loudly.
    """
    t = np.asarray(triangles, np.float64)
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    with np.errstate(invalid="ignore", divide="ignore"):
        return n / np.linalg.norm(n, axis=1, keepdims=True)


def inward_unit_normals(triangles: np.ndarray) -> np.ndarray:
    """Unit normals (F, 3) pointing into a closed part whose triangles are wound consistently.

    The winding's sense is read from the signed volume, so an inverted file still gets
    normals into the solid.
    """
    sense = -1.0 if signed_volume(triangles) > 0 else 1.0
    return sense * outward_unit_normals(triangles)


def uniform_points(triangles: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One uniform random point in each triangle (k, 3, 3): (k, 3).

    The square-root trick: with ``r1, r2`` uniform on [0, 1), the point
    ``(1 - sqrt r1) a + sqrt r1 (1 - r2) b + sqrt r1 r2 c`` is uniform over the triangle.
    """
    r1 = np.sqrt(rng.random(len(triangles)))[:, None]
    r2 = rng.random(len(triangles))[:, None]
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    return (1 - r1) * a + r1 * (1 - r2) * b + r1 * r2 * c


def point_in_triangle(points: np.ndarray, triangles: np.ndarray, tol: float) -> np.ndarray:
    """Whether each point (k, 3) lies on its triangle (k, 3, 3), within ``tol`` (a length)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    n = np.cross(b - a, c - a)
    area2 = np.linalg.norm(n, axis=1)
    unit = n / area2[:, None]
    off_plane = np.abs(np.einsum("ij,ij->i", points - a, unit))

    def edge(p, q):  # signed distance to edge pq, positive inside
        return np.einsum("ij,ij->i", np.cross(q - p, points - p), unit) / np.linalg.norm(q - p, axis=1)

    inside = np.minimum(np.minimum(edge(a, b), edge(b, c)), edge(c, a))
    return (off_plane <= tol) & (inside >= -tol)


# -- sampling fixtures from the regions ------------------------------------------------------

def region_triangles(result: dict, file_triangles: np.ndarray, contact_triangles: np.ndarray,
                     contact_faces: np.ndarray | None = None, normals: str = "own") -> dict:
    """Per region: the triangles anywhere on which the result promises the guarantee.

    Parameters
    ----------
    result : dict
        The result's JSON.
    file_triangles : (F, 3, 3)
        The uploaded file, in file order (a closed, consistently wound part).
    contact_triangles : (N, 3, 3)
        The contact mesh, triangle ``k`` is candidate ``k``.
    contact_faces : (N,) int, optional
        The file face each candidate lies in, if known (it is checked, not trusted); else
        it is searched among the region's ``faces``.
    normals : {"own", "face"}
        A candidate's normal from its own corners (checked to be parallel to its file
        face's), or its file face's (for a contact mesh with rounded corners).

    Returns
    -------
    dict
        ``contact -> {"candidates": (k, 3, 3), "candidate_normals": (k, 3), "faces":
        (m, 3, 3), "face_normals": (m, 3), "point": (3,) or None}``. ``point`` is the
        contact point when its own triangle is not wholly guaranteed (``seed_whole`` false):
        that triangle is then left out and only the point counts. Normals are inward, the
        candidates' taken from their own corners and checked against their file face's.
    """
    size = float(np.ptp(file_triangles.reshape(-1, 3), axis=0).max())
    file_normals = inward_unit_normals(file_triangles)
    out = {}
    for region in result["icr"]["regions"]:
        j = region["contact"]
        members = np.asarray(region["candidates"], np.int64)
        tri = np.asarray(contact_triangles[members], np.float64)
        faces = np.asarray(region["faces"], np.int64)
        if contact_faces is not None:
            of = np.asarray(contact_faces, np.int64)[members]
        else:
            of = np.full(len(members), -1)
            for f in faces:
                hit = point_in_triangle(tri.mean(1), np.repeat(file_triangles[f][None], len(tri), 0),
                                        1e-7 * size)
                of[(of < 0) & hit] = f
        assert (of >= 0).all(), f"region {j}: candidates in none of its faces"
        assert np.isin(of, faces).all(), f"region {j}: candidates outside its faces"
        # Each candidate lies in its file face: all three corners, not only the centroid.
        corners = tri.reshape(-1, 3)
        assert point_in_triangle(corners, np.repeat(file_triangles[of], 3, 0), 1e-7 * size).all(), \
            f"region {j}: a candidate triangle sticks out of its file face"
        own = outward_unit_normals(tri)
        sense = np.sign(np.einsum("ij,ij->i", own, file_normals[of]))
        own = own * sense[:, None]
        # Coplanar with the face it lies in (rounding slack grows as a triangle thins).
        assert (np.einsum("ij,ij->i", own, file_normals[of]) > 1 - 1e-6).all(), j
        tri_normals = own if normals == "own" else file_normals[of]
        point = point_normal = None
        if not region["seed_whole"]:
            point = np.asarray(result["fixture"]["contacts"][j]["point"], np.float64)
            point_normal = tri_normals[0]
            tri, tri_normals = tri[1:], tri_normals[1:]
        whole = np.asarray(region["whole_faces"], np.int64)
        out[j] = {"candidates": tri, "candidate_normals": tri_normals,
                  "faces": np.asarray(file_triangles[whole], np.float64),
                  "face_normals": file_normals[whole], "point": point,
                  "point_normal": point_normal}
    return out


def random_corners(triangles: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One corner, chosen uniformly, of each triangle (k, 3, 3): (k, 3)."""
    return triangles[np.arange(len(triangles)), rng.integers(0, 3, len(triangles))]


def sample_fixtures(result: dict, regions: dict, samples: int, rng: np.random.Generator,
                    source: str = "mixed", at: str = "uniform") -> np.ndarray:
    """Wrenches (samples, n, 6) of random fixtures drawn from the regions.

    Each fixture takes, for every region, a uniform random point inside a uniformly chosen
    member triangle with that triangle's own normal; fixed contacts (no region) stay as
    reported. ``source`` picks the members: ``"candidates"`` (contact-mesh triangles),
    ``"faces"`` (the file faces listed as ``whole_faces``; a region without any uses its
    candidates) or ``"mixed"`` (every other fixture from each). A region whose own triangle
    is guaranteed only at the contact point offers that point as one more member. With
    ``at="corners"`` the point is a random corner of the triangle instead: the extreme
    points of a region, where its zone is tightest.
    """
    place = {"uniform": uniform_points, "corners": random_corners}[at]
    c, L = frame(result)
    W = np.broadcast_to(fixture_wrenches(result), (samples, len(result["fixture"]["contacts"]),
                                                   6)).copy()
    use_faces = {"candidates": np.zeros(samples, bool), "faces": np.ones(samples, bool),
                 "mixed": np.arange(samples) % 2 == 1}[source]
    for j, reg in regions.items():
        points = np.empty((samples, 3))
        normals = np.empty((samples, 3))
        for from_faces in (False, True):
            rows = np.flatnonzero(use_faces == from_faces)
            if not len(rows):
                continue
            key = "faces" if from_faces and len(reg["faces"]) else "candidates"
            tris, nrm = reg[key], reg["face_normals" if key == "faces" else "candidate_normals"]
            count = len(tris) + (reg["point"] is not None)
            pick = rng.integers(0, count, len(rows))
            on_tri = pick < len(tris)
            points[rows[on_tri]] = place(tris[pick[on_tri]], rng)
            normals[rows[on_tri]] = nrm[pick[on_tri]]
            if (~on_tri).any():
                points[rows[~on_tri]] = reg["point"]
                normals[rows[~on_tri]] = reg["point_normal"]
        W[:, j] = wrenches(points, normals, c, L)
    return W


# -- distances between triangles -------------------------------------------------------------

def _closest_on_segments(p1, q1, p2, q2):
    """Closest points of segments p1q1 and p2q2, pairwise over (k, 3): two (k, 3) arrays.

    The minimiser of |p1 + s d1 - p2 - t d2| over [0, 1]^2 (Ericson, "Real-Time Collision
    Detection", 5.1.9), with the parallel and point-like cases clamped explicitly.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    denom = a * e - b * b
    tiny = 1e-300
    s = np.where(denom > 1e-14 * np.maximum(a * e, tiny),
                 np.clip((b * f - c * e) / np.where(denom > 0, denom, 1.0), 0, 1), 0.0)
    t = (b * s + f) / np.maximum(e, tiny)
    s = np.where(t < 0, np.clip(-c / np.maximum(a, tiny), 0, 1), s)
    s = np.where(t > 1, np.clip((b - c) / np.maximum(a, tiny), 0, 1), s)
    t = np.clip(t, 0, 1)
    # The second segment a point (e = 0): the general branch above keeps s = 0, the first
    # segment's start; the closest point is the point's projection onto the first segment.
    point2 = e <= tiny
    s = np.where(point2, np.clip(-c / np.maximum(a, tiny), 0, 1), s)
    t = np.where(point2, 0.0, t)
    return p1 + s[:, None] * d1, p2 + t[:, None] * d2


def closest_on_triangles(p, tri):
    """Closest point of each triangle (k, 3, 3) to each point (k, 3): (k, 3).

    The interior projection when it falls inside, else the closest point of the three edges.
    """
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    n2 = np.einsum("ij,ij->i", n, n)
    proj = p - (np.einsum("ij,ij->i", p - a, n) / np.maximum(n2, 1e-300))[:, None] * n
    inside = n2 > 0
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(v - u, proj - u), n) >= 0
    best = proj.copy()
    best_d = np.where(inside, np.linalg.norm(p - proj, axis=1), np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        q, _ = _closest_on_segments(u, v, p, p)
        d = np.linalg.norm(p - q, axis=1)
        better = ~inside & (d < best_d)
        best[better], best_d[better] = q[better], d[better]
    return best


def _segment_crosses_triangle(p, q, tri):
    """Whether each segment pq (k, 3) meets its triangle (k, 3, 3) (Moller-Trumbore)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    d = q - p
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-14 * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1) * \
        np.maximum(np.linalg.norm(d, axis=1), 1e-300)
    inv = 1.0 / np.where(ok, det, 1.0)
    s = p - a
    u = inv * np.einsum("ij,ij->i", s, h)
    qv = np.cross(s, e1)
    v = inv * np.einsum("ij,ij->i", d, qv)
    t = inv * np.einsum("ij,ij->i", e2, qv)
    return ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)


def triangle_distances(A, B) -> np.ndarray:
    """Exact distance between triangles ``A[k]`` and ``B[k]`` ((k, 3, 3) each): (k,).

    Two disjoint triangles are closest at a corner of one against the other, or edge
    against edge; they meet when an edge of one crosses the other (coplanar overlaps show up
    as a corner inside the other, at distance 0).
    """
    A = np.asarray(A, np.float64)
    B = np.asarray(B, np.float64)
    best = np.full(len(A), np.inf)
    for X, Y in ((A, B), (B, A)):
        for i in range(3):
            q = closest_on_triangles(X[:, i], Y)
            best = np.minimum(best, np.linalg.norm(X[:, i] - q, axis=1))
            p, r = X[:, i], X[:, (i + 1) % 3]
            best[_segment_crosses_triangle(p, r, Y)] = 0.0
    for i in range(3):
        for j in range(3):
            u, v = _closest_on_segments(A[:, i], A[:, (i + 1) % 3], B[:, j], B[:, (j + 1) % 3])
            best = np.minimum(best, np.linalg.norm(u - v, axis=1))
    return best


def min_distance_between(A, B, chunk: int = 200_000) -> float:
    """Smallest exact distance between any triangle of ``A`` (m, 3, 3) and of ``B`` (k, 3, 3)."""
    ia, ib = np.meshgrid(np.arange(len(A)), np.arange(len(B)), indexing="ij")
    ia, ib = ia.ravel(), ib.ravel()
    best = np.inf
    for s in range(0, len(ia), chunk):
        best = min(best, float(triangle_distances(A[ia[s:s + chunk]], B[ib[s:s + chunk]]).min()))
    return best
