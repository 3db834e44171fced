"""fixture_core.export: GLB, PLY and CSV built from a result dict and its contact mesh."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest
import trimesh

import fixture_core as fc
from fixture_core import export
from fixture_core.shapes import paper_box


def _stl_triangles(triangles) -> np.ndarray:
    """The triangles as a client's STL file holds them (file order)."""
    tri = np.asarray(triangles, dtype=np.float64)
    mesh = trimesh.Trimesh(tri.reshape(-1, 3), np.arange(3 * len(tri)).reshape(-1, 3),
                           process=False)
    return fc.parse_stl(mesh.export(file_type="stl"))


@pytest.fixture(scope="module")
def box_solved():
    result = fc.solve(paper_box(3422), target_candidates=2000, restarts=1, upper_bound=False)
    return result, result.to_dict(), result.contact_set.to_trimesh()


@pytest.fixture(scope="module")
def bracket_solved(bracket_mesh):
    # Refined (max_edge below the input's edges), so that regions span several input faces.
    result = fc.solve(bracket_mesh, target_candidates=6000, restarts=1, upper_bound=False,
                      alpha=0.5)
    return result, result.to_dict(), result.contact_set.to_trimesh()


def _load_glb(data: bytes) -> trimesh.Scene:
    return trimesh.load(io.BytesIO(data), file_type="glb", process=False)


def glb_face_colors(geometry: trimesh.Trimesh) -> np.ndarray:
    """Per-face RGBA of a mesh loaded from our GLB: its three vertices' colour (COLOR_0).

    With a material, trimesh loads the visual as TextureVisuals and keeps COLOR_0 as the
    vertex attribute ``color``; each face has three private vertices of one colour.
    """
    visual = geometry.visual
    if visual.kind == "texture":
        colors = np.asarray(visual.vertex_attributes["color"])
    else:
        colors = np.asarray(visual.vertex_colors)
    per_corner = colors[geometry.faces]
    assert (per_corner == per_corner[:, :1]).all(), "a face with vertices of several colours"
    return per_corner[:, 0]


def _expected_colors(result: dict, n: int) -> np.ndarray:
    colors = np.tile(np.array(export.NEUTRAL, np.uint8), (n, 1))
    palette = export.contact_colors(len(result["fixture"]["contacts"]))
    for region in result["icr"]["regions"]:
        colors[region["candidates"]] = palette[region["contact"]]
    return colors


def test_palette_is_distinct_and_never_neutral():
    colors = export.contact_colors(64)
    assert colors.shape == (64, 4) and colors.dtype == np.uint8
    assert len({tuple(c) for c in colors}) == 64
    assert not any(tuple(c) == export.NEUTRAL for c in colors)
    # The first ones are the page's hand-picked colours (service/static/app.js BASE).
    assert tuple(colors[0][:3]) == (0x4E, 0x79, 0xA7)


@pytest.mark.parametrize("which", ["box_solved", "bracket_solved"])
def test_glb_face_colours_match_the_regions(which, request):
    _, result, mesh = request.getfixturevalue(which)
    scene = _load_glb(export.to_glb(result, mesh))
    surface = scene.geometry["contact_mesh"]
    n = len(mesh.faces)
    assert len(surface.faces) == n
    # Triangle k is still candidate k: same centroids in the same order.
    np.testing.assert_allclose(surface.triangles.mean(1), mesh.triangles.mean(1), atol=1e-5)
    colors = glb_face_colors(surface)
    np.testing.assert_array_equal(colors, _expected_colors(result, n))
    palette = export.contact_colors(len(result["fixture"]["contacts"]))
    for region in result["icr"]["regions"]:
        assert (colors[region["candidates"]] == palette[region["contact"]]).all()
    in_region = np.zeros(n, bool)
    for region in result["icr"]["regions"]:
        in_region[region["candidates"]] = True
    assert (colors[~in_region] == export.NEUTRAL).all()


def test_glb_materials_show_the_vertex_colours(box_solved):
    import json
    import struct

    _, result, mesh = box_solved
    glb = export.to_glb(result, mesh)
    assert glb[:4] == b"glTF" and struct.unpack_from("<I", glb, 8)[0] == len(glb)
    n = struct.unpack_from("<I", glb, 12)[0]
    doc = json.loads(glb[20:20 + n])
    (material,) = doc["materials"]
    assert material["pbrMetallicRoughness"]["metallicFactor"] == 0.0
    assert material["pbrMetallicRoughness"]["baseColorFactor"] == [1.0, 1.0, 1.0, 1.0]
    for m in doc["meshes"]:
        for primitive in m["primitives"]:
            assert primitive["material"] == 0 and "COLOR_0" in primitive["attributes"]


def test_glb_has_a_marker_and_an_arrow_per_contact(box_solved):
    _, result, mesh = box_solved
    scene = _load_glb(export.to_glb(result, mesh))
    contacts = result["fixture"]["contacts"]
    palette = export.contact_colors(len(contacts))
    size = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    for i, contact in enumerate(contacts):
        point = np.asarray(contact["point"])
        normal = np.asarray(contact["normal"])
        sphere_tf, sphere_geom = scene.graph[f"contact_{i}"]
        np.testing.assert_allclose(sphere_tf[:3, 3], point, atol=1e-6 * size)
        sphere = scene.geometry[sphere_geom]
        assert (glb_face_colors(sphere) == palette[i]).all()
        arrow_tf, arrow_geom = scene.graph[f"contact_{i}_arrow"]
        arrow = scene.geometry[arrow_geom].copy()
        arrow.apply_transform(arrow_tf)
        # The arrow stays outside the part and its tip touches the contact point: the tip is
        # the vertex furthest along the normal (the push direction).
        along = (arrow.vertices - point) @ normal
        assert along.max() == pytest.approx(0.0, abs=1e-6 * size)
        np.testing.assert_allclose(arrow.vertices[along.argmax()], point, atol=1e-5 * size)
        assert along.min() < -0.05 * size


def test_ply_has_the_region_colours_in_candidate_order(bracket_solved):
    _, result, mesh = bracket_solved
    loaded = trimesh.load(io.BytesIO(export.to_ply(result, mesh)), file_type="ply",
                          process=False)
    assert len(loaded.faces) == len(mesh.faces)
    np.testing.assert_allclose(loaded.triangles, mesh.triangles, atol=1e-6)
    np.testing.assert_array_equal(loaded.visual.face_colors,
                                  _expected_colors(result, len(mesh.faces)))


def test_regions_csv_rows_match_the_regions(bracket_solved, bracket_mesh):
    solved, result, mesh = bracket_solved
    regions = result["icr"]["regions"]
    assert any(len(r["faces"]) > 1 for r in regions), "want regions across several faces"
    text = export.regions_csv(result, mesh, source_face=solved.contact_set.source_face)
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == ["contact", "candidate", "face", "x", "y", "z"]
    body = rows[1:]
    assert len(body) == sum(r["size"] for r in regions)
    expected = [(r["contact"], c) for r in regions for c in r["candidates"]]
    assert [(int(r[0]), int(r[1])) for r in body] == expected
    centroids = mesh.triangles.mean(1)
    for contact, cand, face, x, y, z in body:
        np.testing.assert_allclose([float(x), float(y), float(z)], centroids[int(cand)],
                                   rtol=0, atol=1e-12)
        assert int(face) == solved.contact_set.source_face[int(cand)]
        region = next(r for r in regions if r["contact"] == int(contact))
        assert int(face) in region["faces"]
    # Without the solver's objects, the faces come from the file's triangles: the same.
    file_tris = _stl_triangles(bracket_mesh.triangles)
    assert export.regions_rows(result, mesh, file_triangles=file_tris) == export.regions_rows(
        result, mesh, source_face=solved.contact_set.source_face)


def test_builders_take_plain_triangles_too(box_solved):
    _, result, mesh = box_solved
    tris = np.asarray(mesh.triangles)
    surface = _load_glb(export.to_glb(result, tris)).geometry["contact_mesh"]
    np.testing.assert_array_equal(glb_face_colors(surface), _expected_colors(result, len(tris)))


def test_a_foreign_contact_mesh_is_refused(box_solved):
    _, result, mesh = box_solved
    with pytest.raises(ValueError, match="contact mesh"):
        export.to_glb(result, mesh.triangles[:5])
    with pytest.raises(ValueError, match=r"\(N, 3, 3\)"):
        export.to_ply(result, np.zeros((4, 3)))


def test_export_imports_no_web_framework():
    import sys

    for name in ("fastapi", "starlette", "pydantic"):
        assert name not in getattr(export, "__dict__", {})
    src = open(export.__file__, encoding="utf-8").read()
    assert all(f"import {m}" not in src for m in ("fastapi", "starlette", "pydantic"))
    assert "os.environ" not in src and "getenv" not in src
    assert "fixture_core.export" in sys.modules
