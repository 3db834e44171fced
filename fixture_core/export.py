"""Exports of a solved fixture for CAD and PLM viewers: GLB, coloured PLY and a regions CSV.

Every builder takes the result's JSON (``FixtureResult.to_dict()``, which is also a job's
``result`` in the HTTP API) and the contact mesh whose triangle ``k`` is candidate ``k``
(``result.contact_set.to_trimesh()`` or the job's ``contact-mesh.stl``), so the same code
serves the library, the command line and the service. Pure numpy and trimesh.

Colours: contact ``i`` has :func:`contact_colors`\\ ``(n)[i]`` (the web page uses the same
palette); triangles in no region are :data:`NEUTRAL`.
"""

from __future__ import annotations

import colorsys
import json
import struct
from collections.abc import Iterator

import numpy as np
import trimesh

__all__ = [
    "NEUTRAL", "candidate_faces", "contact_colors", "fixture_scene", "region_face_colors",
    "regions_csv", "regions_csv_chunks", "regions_rows", "to_glb", "to_ply",
]

#: RGBA of contact-mesh triangles that belong to no region.
NEUTRAL = (170, 170, 170, 255)

# Tableau 10 without its grey and brown (too close to NEUTRAL); more contacts continue on the
# golden-ratio hue sequence.
_BASE = ["#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1",
         "#ff9da7"]

CSV_COLUMNS = ("contact", "candidate", "face", "x", "y", "z")


def contact_colors(n: int) -> np.ndarray:
    """``(n, 4)`` uint8 RGBA, a distinct colour per contact index (same as the web page)."""
    out = []
    for i in range(n):
        if i < len(_BASE):
            h = _BASE[i]
            out.append([int(h[1:3], 16), int(h[3:5], 16), int(h[5:7], 16), 255])
        else:
            hue = (0.11 + (i - len(_BASE)) * 0.618033988749895) % 1.0
            r, g, b = colorsys.hsv_to_rgb(hue, 0.65, 0.9)
            out.append([round(r * 255), round(g * 255), round(b * 255), 255])
    return np.array(out, dtype=np.uint8).reshape(n, 4)


def _triangles(contact_mesh) -> np.ndarray:
    """``(N, 3, 3)`` float64 from a ``trimesh.Trimesh`` or an array of triangles."""
    if isinstance(contact_mesh, trimesh.Trimesh):
        return np.asarray(contact_mesh.triangles, dtype=np.float64)
    tri = np.asarray(contact_mesh, dtype=np.float64)
    if tri.ndim != 3 or tri.shape[1:] != (3, 3):
        raise ValueError(f"expected (N, 3, 3) triangles, got shape {tri.shape}")
    return tri


def _contacts(result: dict) -> list[dict]:
    return result["fixture"]["contacts"]


def _regions(result: dict, n_candidates: int) -> list[dict]:
    regions = result["icr"]["regions"]
    for region in regions:
        members = np.asarray(region["candidates"], dtype=np.int64)
        if members.size and (members.min() < 0 or members.max() >= n_candidates):
            raise ValueError(
                f"region of contact {region['contact']} names candidates outside the contact "
                f"mesh's {n_candidates} triangles: is this the job's own contact mesh?")
    return regions


def region_face_colors(result: dict, n_candidates: int) -> np.ndarray:
    """``(n_candidates, 4)`` uint8: each region's candidates in its contact's colour."""
    colors = np.tile(np.array(NEUTRAL, dtype=np.uint8), (n_candidates, 1))
    palette = contact_colors(len(_contacts(result)))
    for region in _regions(result, n_candidates):
        colors[np.asarray(region["candidates"], dtype=np.int64)] = palette[region["contact"]]
    return colors


def _inside(points: np.ndarray, tri: np.ndarray, tol: float) -> np.ndarray:
    """Whether each point lies on the plane of triangle ``tri`` (3, 3) and within it."""
    a, b, c = tri
    n = np.cross(b - a, c - a)
    area2 = float(np.linalg.norm(n))
    if area2 == 0.0:
        return np.zeros(len(points), bool)
    unit = n / area2
    d = points - a
    off = np.abs(d @ unit)
    bary = np.stack([np.cross(c - b, points - b) @ unit, np.cross(a - c, points - c) @ unit,
                     np.cross(b - a, d) @ unit], 1) / area2
    return (off <= tol) & (bary >= -1e-6).all(1)


def candidate_faces(result: dict, contact_mesh, *, source_face=None,
                    file_triangles=None) -> dict[int, int]:
    """The input-file face of every region candidate, ``{candidate: face}``.

    Parameters
    ----------
    result : dict
        ``FixtureResult.to_dict()``.
    contact_mesh : trimesh.Trimesh or (N, 3, 3) array
    source_face : (N,) array, optional
        ``ContactSet.source_face`` when the solver's objects are at hand (exact).
    file_triangles : (F, 3, 3) array, optional
        The uploaded file's triangles in file order (``parse_stl``); each candidate's face is
        then the one of its region's ``faces`` whose triangle holds the candidate's centroid.
        A region on a single face needs neither.
    """
    tris = _triangles(contact_mesh)
    out: dict[int, int] = {}
    if source_face is not None:
        source_face = np.asarray(source_face, dtype=np.int64)
    for region in _regions(result, len(tris)):
        members = np.asarray(region["candidates"], dtype=np.int64)
        faces = list(region["faces"])
        if source_face is not None:
            out.update(zip(members.tolist(), source_face[members].tolist(), strict=True))
            continue
        if len(faces) == 1:
            out.update(dict.fromkeys(members.tolist(), int(faces[0])))
            continue
        if file_triangles is None:
            raise ValueError("a region spans several faces: pass source_face or file_triangles")
        ftris = np.asarray(file_triangles, dtype=np.float64)
        centroids = tris[members].mean(1)
        size = float(np.ptp(ftris.reshape(-1, 3), axis=0).max()) or 1.0
        assigned = np.full(len(members), -1, dtype=np.int64)
        for f in faces:
            todo = np.flatnonzero(assigned < 0)
            if not todo.size:
                break
            hit = _inside(centroids[todo], ftris[f], 1e-5 * size)
            assigned[todo[hit]] = f
        missing = np.flatnonzero(assigned < 0)
        if missing.size:  # round-off at a shared edge: the nearest face of the region
            ct = ftris[faces].mean(1)
            near = np.linalg.norm(centroids[missing, None] - ct[None], axis=2).argmin(1)
            assigned[missing] = np.asarray(faces)[near]
        out.update(zip(members.tolist(), assigned.tolist(), strict=True))
    return out


def regions_rows(result: dict, contact_mesh, **faces_from) -> list[tuple]:
    """``(contact, candidate, face, x, y, z)`` per region candidate; ``x, y, z`` its centroid.

    Rows follow the regions' order and each region's candidate order. ``faces_from`` is
    ``source_face=`` or ``file_triangles=`` as in :func:`candidate_faces`.
    """
    tris = _triangles(contact_mesh)
    face_of = candidate_faces(result, tris, **faces_from)
    rows = []
    for region in _regions(result, len(tris)):
        members = np.asarray(region["candidates"], dtype=np.int64)
        centroids = tris[members].mean(1)
        for cand, (x, y, z) in zip(members.tolist(), centroids.tolist(), strict=True):
            rows.append((int(region["contact"]), cand, face_of[cand], x, y, z))
    return rows


def regions_csv(result: dict, contact_mesh, **faces_from) -> str:
    """CSV text with header ``contact,candidate,face,x,y,z`` (see :func:`regions_rows`)."""
    return "".join(regions_csv_chunks(result, contact_mesh, **faces_from))


def regions_csv_chunks(result: dict, contact_mesh, **faces_from) -> Iterator[str]:
    """:func:`regions_csv` as pieces: the header, then one piece per region.

    For writing a large CSV to a file without holding it (a 100,000-candidate, 64-contact
    job has some 170 MB of rows) or a Python tuple per row in memory. Numbers are written as
    ``repr`` (shortest round-trip), exactly like :func:`regions_csv` always has.
    """
    tris = _triangles(contact_mesh)
    yield ",".join(CSV_COLUMNS) + "\n"
    regions = _regions(result, len(tris))
    source_face = faces_from.get("source_face")
    face_of = None
    if source_face is None:
        face_of = candidate_faces(result, tris, **faces_from)
    else:
        source_face = np.asarray(source_face, dtype=np.int64)
    for region in regions:
        members = np.asarray(region["candidates"], dtype=np.int64)
        if not members.size:
            continue
        contact = int(region["contact"])
        faces = (source_face[members].tolist() if face_of is None
                 else [face_of[c] for c in members.tolist()])
        centroids = tris[members].mean(1).tolist()
        yield "".join(f"{contact},{cand},{face},{x!r},{y!r},{z!r}\n" for cand, face, (x, y, z)
                      in zip(members.tolist(), faces, centroids, strict=True))


def _colored_mesh(tris: np.ndarray, colors: np.ndarray) -> trimesh.Trimesh:
    """Unmerged triangles in order (face k = candidate k), each vertex in its face's colour.

    glTF has vertex colours only: three private vertices per face keep them exact.
    """
    mesh = trimesh.Trimesh(tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3),
                           process=False)
    mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=np.repeat(colors, 3, axis=0))
    return mesh


def _marker_size(tris: np.ndarray) -> float:
    pts = tris.reshape(-1, 3)
    return float(np.linalg.norm(np.ptp(pts, axis=0))) or 1.0


def _arrow(length: float, radius: float) -> trimesh.Trimesh:
    """An arrow along +z whose tip is at the origin: shaft from -length, head at the end."""
    head = 0.35 * length
    shaft = trimesh.creation.cylinder(radius=radius * 0.35, height=length - head, sections=16)
    shaft.apply_translation([0, 0, -length + (length - head) / 2])
    cone = trimesh.creation.cone(radius=radius, height=head, sections=16)
    cone.apply_translation([0, 0, -head])
    return trimesh.util.concatenate([shaft, cone])


def fixture_scene(result: dict, contact_mesh) -> trimesh.Scene:
    """The contact mesh coloured by region, and a marker and an arrow per contact.

    Nodes: ``contact_mesh`` (triangle k = candidate k, face colours as
    :func:`region_face_colors`), ``contact_<i>`` (a sphere at the contact point) and
    ``contact_<i>_arrow`` (an arrow outside the part whose tip touches the point, pointing
    along the contact's normal: the direction the locator pushes), both in contact ``i``'s
    colour.
    """
    tris = _triangles(contact_mesh)
    scene = trimesh.Scene()
    scene.add_geometry(_colored_mesh(tris, region_face_colors(result, len(tris))),
                       node_name="contact_mesh", geom_name="contact_mesh")
    size = _marker_size(tris)
    palette = contact_colors(len(_contacts(result)))
    for i, contact in enumerate(_contacts(result)):
        point = np.asarray(contact["point"], dtype=np.float64)
        normal = np.asarray(contact["normal"], dtype=np.float64)
        normal = normal / (np.linalg.norm(normal) or 1.0)
        sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.012 * size)
        sphere.visual.face_colors = palette[i]
        scene.add_geometry(sphere, node_name=f"contact_{i}", geom_name=f"contact_{i}",
                           transform=trimesh.transformations.translation_matrix(point))
        arrow = _arrow(0.09 * size, 0.012 * size)
        arrow.visual.face_colors = palette[i]
        transform = trimesh.geometry.align_vectors([0, 0, 1], normal)
        transform[:3, 3] = point
        scene.add_geometry(arrow, node_name=f"contact_{i}_arrow", geom_name=f"contact_{i}_arrow",
                           transform=transform)
    return scene


#: Every primitive's material: white, so that the vertex colours show as they are. glTF's
#: default material is fully metallic, which most viewers draw almost black without an
#: environment map.
_MATERIAL = {"name": "vertex_colours", "doubleSided": True,
             "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                                      "metallicFactor": 0.0, "roughnessFactor": 0.8}}


def _with_material(glb: bytes) -> bytes:
    """The GLB with :data:`_MATERIAL` on every primitive that has no material."""
    magic, version, _ = struct.unpack_from("<4sII", glb, 0)
    if magic != b"glTF" or version != 2:
        raise ValueError("not a glTF 2.0 binary")
    json_len, json_type = struct.unpack_from("<II", glb, 12)
    if json_type != 0x4E4F534A:
        raise ValueError("the first GLB chunk is not JSON")
    doc = json.loads(glb[20:20 + json_len])
    rest = glb[20 + json_len:]
    materials = doc.setdefault("materials", [])
    index = len(materials)
    materials.append(_MATERIAL)
    for mesh in doc.get("meshes", []):
        for primitive in mesh.get("primitives", []):
            primitive.setdefault("material", index)
    text = json.dumps(doc, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    out = struct.pack("<II", len(text), 0x4E4F534A) + text + rest
    return struct.pack("<4sII", b"glTF", 2, 12 + len(out)) + out


def to_glb(result: dict, contact_mesh) -> bytes:
    """Binary glTF of :func:`fixture_scene` (vertex colours on a white, matte material)."""
    return _with_material(fixture_scene(result, contact_mesh).export(file_type="glb"))


def to_ply(result: dict, contact_mesh) -> bytes:
    """Binary PLY of the contact mesh with per-face RGBA (triangle k = candidate k)."""
    tris = _triangles(contact_mesh)
    if isinstance(contact_mesh, trimesh.Trimesh):
        mesh = trimesh.Trimesh(contact_mesh.vertices, contact_mesh.faces, process=False)
    else:
        mesh = trimesh.Trimesh(tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3),
                               process=False)
    mesh.visual = trimesh.visual.ColorVisuals(mesh,
                                              face_colors=region_face_colors(result, len(tris)))
    return mesh.export(file_type="ply")
