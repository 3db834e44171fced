"""Checks of a job result against the uploaded file and the job's contact mesh."""

from __future__ import annotations

import numpy as np

from tests import independent as ind

RESULT_KEYS = {"fixture", "initial_fixture", "alternatives", "icr", "upper_bound",
               "quality_ratio", "frame", "warnings", "stats", "weakest_twist", "mesh"}


def _inside(points: np.ndarray, triangles: np.ndarray, tol: float) -> np.ndarray:
    """Whether each point lies in (on the plane and within) the matching triangle."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    n = np.cross(b - a, c - a)
    area2 = np.linalg.norm(n, axis=1)
    unit = n / area2[:, None]
    off_plane = np.abs(np.einsum("ij,ij->i", points - a, unit))
    # Barycentric coordinates via sub-triangle areas (signed along the normal).
    def sub(p, q):
        return np.einsum("ij,ij->i", np.cross(q - p, points - p), unit) / area2
    bary = np.stack([sub(b, c), sub(c, a), sub(a, b)], 1)
    return (off_plane <= tol) & (bary >= -1e-6).all(1)


def check_result(result: dict, file_tris: np.ndarray, contact_tris: np.ndarray,
                 contacts: int = 7) -> None:
    """Assert the result's shape and the consistency of every face and candidate index.

    Parameters
    ----------
    result : dict
        A succeeded job's ``result``.
    file_tris : (F, 3, 3)
        The uploaded file's triangles, in file order.
    contact_tris : (N, 3, 3)
        The job's contact mesh (``contact-mesh.stl``), triangle k = candidate k.
    contacts : int
        The job's ``contacts`` parameter.
    """
    assert RESULT_KEYS <= set(result), RESULT_KEYS - set(result)
    n_file, n_cand = len(file_tris), len(contact_tris)
    size = float(np.ptp(file_tris.reshape(-1, 3), axis=0).max())
    tol = 1e-5 * size
    assert result["frame"]["candidate_count"] == n_cand
    assert result["mesh"]["triangles"] == n_file

    fixtures = [result["fixture"], result["initial_fixture"], *result["alternatives"]]
    for fixture in fixtures:
        assert len(fixture["contacts"]) == contacts
        assert isinstance(fixture["quality"], float)
        cand = np.array([c["candidate"] for c in fixture["contacts"]])
        face = np.array([c["face"] for c in fixture["contacts"]])
        assert ((0 <= cand) & (cand < n_cand)).all(), cand
        assert ((0 <= face) & (face < n_file)).all(), face
        movable = np.array([not c["fixed"] for c in fixture["contacts"]])
        point = np.array([c["point"] for c in fixture["contacts"]])
        normal = np.array([c["normal"] for c in fixture["contacts"]])
        # A movable contact sits at its candidate's centroid, pushing along its inward
        # normal, and that candidate triangle lies within the file's face it names.
        tri = contact_tris[cand[movable]]
        np.testing.assert_allclose(point[movable], tri.mean(1), atol=tol)
        outward = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        outward /= np.linalg.norm(outward, axis=1)[:, None]
        # The STL stores float32 corners: on a small triangle far from the origin that alone
        # tilts the normal computed from them by about eps32 * |coordinate| / height.
        longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(1)
        height = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                axis=1) / longest
        slack = 1e-4 + 8 * np.finfo(np.float32).eps * np.abs(tri).max((1, 2)) / height
        assert (np.abs(normal[movable] + outward).max(1) <= slack).all(), (normal, -outward)
        assert _inside(tri.mean(1), file_tris[face[movable]], tol).all()
        # The quality is the real one: Qhull's, from the reported points and normals.
        real = ind.hull_quality(ind.fixture_wrenches({**result, "f": fixture}, "f"))
        assert abs(real - fixture["quality"]) <= 1e-9, (real, fixture["quality"])
        assert fixture["form_closure"] is (real > 0)

    icr = result["icr"]
    for region in icr["regions"]:
        assert 0 <= region["contact"] < contacts
        members = np.array(region["candidates"], dtype=np.int64)
        faces = np.array(region["faces"], dtype=np.int64)
        assert region["size"] == len(members) > 0
        assert ((0 <= members) & (members < n_cand)).all()
        assert ((0 <= faces) & (faces < n_file)).all()
        assert list(faces) == sorted(set(faces.tolist()))
        assert set(region["whole_faces"]) <= set(region["faces"])
        assert isinstance(region["seed_whole"], bool)
        if not region["seed_whole"]:
            partial = [r["contact"] for r in icr["regions"] if not r["seed_whole"]]
            assert any(w["code"] == "partial_seed_region" and w["contacts"] == partial
                       for w in result["warnings"]), result["warnings"]
        # Every member candidate lies within one of the region's faces.
        centroids = contact_tris[members].mean(1)
        hit = np.zeros(len(members), bool)
        for f in faces:
            hit |= _inside(centroids, np.repeat(file_tris[f][None], len(members), 0), tol)
        assert hit.all(), f"region {region['contact']}: {int((~hit).sum())} candidates outside"
