"""fixture_core.formats and fixture_core.brep: STEP (with B-rep faces), OBJ, PLY, 3MF, GLB.

The STEP parts are written by the tests (:mod:`tests.step_files`), so every B-rep face is a
known polygon: the mapping triangle -> B-rep face is checked against that polygon (plane,
inside, area) with code of its own, never with the library's face table. The other formats
are exported by trimesh and must come back triangle for triangle, in order.
"""

from __future__ import annotations

import io

import numpy as np
import pytest
import trimesh

import fixture_core as fc
from fixture_core.formats import detect_format, read_mesh
from fixture_core.step import step_length_unit

from .step_files import LBLOCK_FACES, lblock, lblock_step

FAST = {"target_candidates": 1500, "restarts": 1, "kicks": 2, "upper_bound": False}


@pytest.fixture(scope="module")
def lblock_part():
    """The millimetre L-block, tessellated once (a STEP conversion takes a second or two)."""
    return fc.load_part(lblock_step("mm"))


def _polygon_checks(triangles, brep_face, vertices, faces, tol):
    """Every triangle lies in its B-rep face's polygon (plane and 2-D inside test), and each
    face's triangles add up to the polygon's area."""
    for k, poly in enumerate(faces):
        pts = vertices[poly]
        normal = np.sum([np.cross(pts[i], pts[(i + 1) % len(pts)]) for i in range(len(pts))],
                        axis=0)
        area = 0.5 * np.linalg.norm(normal)
        normal /= np.linalg.norm(normal)
        mine = triangles[brep_face == k]
        assert len(mine), f"B-rep face {k} has no triangles"
        dist = np.abs((mine.reshape(-1, 3) - pts[0]) @ normal)
        assert dist.max() < tol, (k, dist.max())
        got = 0.5 * np.linalg.norm(np.cross(mine[:, 1] - mine[:, 0], mine[:, 2] - mine[:, 0]),
                                   axis=1).sum()
        assert got == pytest.approx(area, rel=1e-6), k
        # 2-D even-odd test of each centroid against the polygon, in the plane's own axes.
        u = pts[1] - pts[0]
        u /= np.linalg.norm(u)
        v = np.cross(normal, u)
        poly2 = np.column_stack([(pts - pts[0]) @ u, (pts - pts[0]) @ v])
        for c in mine.mean(axis=1):
            x, y = (c - pts[0]) @ u, (c - pts[0]) @ v
            inside = False
            for (x1, y1), (x2, y2) in zip(poly2, np.roll(poly2, -1, axis=0), strict=True):
                if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
                    inside = not inside
            assert inside, (k, c)


@pytest.mark.parametrize(("units", "size"), [("mm", 1.0), ("in", 0.1), ("m", 0.001)])
def test_step_triangles_keep_their_brep_face_and_the_files_unit(units, size):
    part = fc.load_part(lblock_step(units, size))
    assert part.format == "step" and part.units == units
    vertices, faces = lblock(size)
    tri = np.asarray(part.mesh.vertices)[part.mesh.faces]
    # Coordinates in the file's unit (cascadio writes metres: they are scaled back).
    np.testing.assert_allclose(part.bounds, [vertices.min(0), vertices.max(0)],
                               atol=1e-6 * size * 100)
    assert len(part.brep_faces) == len(LBLOCK_FACES) == len(faces)
    assert (part.brep_face >= 0).all() and len(part.brep_face) == part.file_triangles
    _polygon_checks(tri, part.brep_face[part.face_map], vertices, faces, 1e-6 * size * 100)
    for entry in part.brep_faces:
        assert entry["type"] == "plane"
        assert entry["triangles"] == int((part.brep_face == entry["index"]).sum())
    summary = part.summary()
    assert summary["units"] == units and len(summary["brep_faces"]) == 8
    assert summary["tessellation"]["linear_deflection"] > 0


def test_step_unit_is_the_global_context_one():
    assert step_length_unit(lblock_step("in"))[:2] == ("in", 0.0254)
    assert step_length_unit(lblock_step("mm"))[:2] == ("mm", 0.001)
    assert step_length_unit(b"ISO-10303-21;\nDATA;\nENDSEC;") == (None, None, None)


def _on_polygon_plane(point, k, vertices, faces):
    pts = vertices[faces[k]]
    n = np.cross(pts[1] - pts[0], pts[2] - pts[0])
    return abs(np.dot(point - pts[0], n / np.linalg.norm(n)))


def test_solve_step_reports_brep_faces_and_units(lblock_part):
    vertices, faces = lblock()
    r = fc.solve(lblock_part, **FAST).to_dict()
    assert r["frame"]["units"] == "mm" and r["mesh"]["format"] == "step"
    assert r["mesh"]["brep_face_count"] == 8 and "brep_faces" not in r["mesh"]
    for c in r["fixture"]["contacts"]:
        k = c["brep_face"]
        assert isinstance(k, int) and 0 <= k < 8
        # (GLB stores float32: about 1e-7 of the part size.)
        assert _on_polygon_plane(np.array(c["point"]), k, vertices, faces) < 1e-5
    for region in r["icr"]["regions"]:
        assert region["brep_faces"] and region["brep_faces"] == sorted(set(region["brep_faces"]))
        assert r["fixture"]["contacts"][region["contact"]]["brep_face"] in region["brep_faces"]


def test_fixed_and_forbidden_brep_faces(lblock_part):
    part = lblock_part
    r = fc.solve(part, fixed=[{"brep_face": 7}], forbidden={"brep_faces": [3, 6]},
                 **FAST).to_dict()
    contacts = r["fixture"]["contacts"]
    fixed = [c for c in contacts if c["fixed"]]
    assert len(fixed) == 1 and fixed[0]["brep_face"] == 7
    # The documented pick: the triangle of face 7 whose centroid is nearest to the face's
    # area-weighted centroid, by brute force over the file's triangles.
    tri = np.asarray(part.mesh.vertices)[part.mesh.faces]
    on7 = np.flatnonzero(part.brep_face[part.face_map] == 7)
    centers = tri[on7].mean(1)
    areas = 0.5 * np.linalg.norm(np.cross(tri[on7, 1] - tri[on7, 0], tri[on7, 2] - tri[on7, 0]),
                                 axis=1)
    middle = (centers * areas[:, None]).sum(0) / areas.sum()
    best = on7[np.argmin(np.linalg.norm(centers - middle, axis=1))]
    assert fixed[0]["face"] == int(part.face_map[best])
    np.testing.assert_allclose(fixed[0]["point"], tri[best].mean(0), atol=1e-9)
    for c in contacts:
        assert c["brep_face"] not in (3, 6)
    for region in r["icr"]["regions"]:
        assert not {3, 6} & set(region["brep_faces"])
    # {"brep_faces": [...]} is one fixed contact per face.
    r2 = fc.solve(part, fixed=[{"brep_faces": [7, 3]}], **FAST).to_dict()
    assert sorted(c["brep_face"] for c in r2["fixture"]["contacts"] if c["fixed"]) == [3, 7]


@pytest.mark.parametrize(("kwargs", "parameter"), [
    ({"fixed": [{"brep_face": 8}]}, "fixed[0].brep_face"),
    ({"forbidden": {"brep_faces": [1, 99]}}, "forbidden.brep_faces[1]"),
    ({"fixed": [{"brep_face": 7}], "forbidden": {"brep_face": 7}}, "fixed"),
])
def test_unknown_or_clashing_brep_face_is_named(lblock_part, kwargs, parameter):
    with pytest.raises(fc.InvalidParameterError) as info:
        fc.solve(lblock_part, **FAST, **kwargs)
    assert info.value.parameter == parameter, info.value.message


def test_brep_face_on_an_stl_is_refused():
    mesh = trimesh.creation.box((1, 2, 3))
    with pytest.raises(fc.InvalidParameterError, match="no B-rep faces"):
        fc.solve(mesh.export(file_type="stl"), fixed=[{"brep_face": 0}], **FAST)


def test_step_assembly_follows_the_body_rules():
    data = lblock_step("mm", bodies=2)
    part = fc.load_part(data)
    assert part.bodies == 2 and len(part.brep_faces) == 16
    with pytest.raises(fc.MultipleBodiesError):
        fc.solve(part, **FAST)
    r = fc.solve(part, body=1, **FAST).to_dict()
    # Body 1 (equal volumes: the one with the later faces) has B-rep faces 8..15.
    assert all(c["brep_face"] >= 8 for c in r["fixture"]["contacts"]), r["fixture"]


def test_step_tolerance_is_checked_against_the_part_size():
    with pytest.raises(fc.InvalidParameterError) as info:
        fc.load_part(lblock_step("mm"), linear_deflection=50.0)  # the part is 85 mm across
    assert info.value.parameter == "tolerance"
    with pytest.raises(fc.InvalidParameterError, match="STEP files only"):
        fc.load_part(trimesh.creation.box((1, 1, 1)).export(file_type="stl"),
                     linear_deflection=0.01)
    part = fc.load_part(lblock_step("mm"), linear_deflection=0.5)
    assert part.source_info["tessellation"]["linear_deflection"] == 0.5


def _two_bodies():
    a = trimesh.creation.box((10, 20, 30))
    b = trimesh.creation.icosphere(1, 5)
    b.apply_translation((40, 0, 0))
    return trimesh.util.concatenate([a, b])


@pytest.mark.parametrize(("fmt", "units"), [("obj", None), ("ply", None), ("3mf", "mm"),
                                            ("glb", None), ("stl", None)])
def test_mesh_formats_round_trip_in_order(fmt, units):
    mesh = _two_bodies()
    data = mesh.export(file_type=fmt)
    data = data.encode() if isinstance(data, str) else data
    read = read_mesh(data, filename=f"part.{fmt}")
    assert read.format == fmt and read.units == units and read.brep_face is None
    # Same triangles, same order (GLB and STL store float32).
    np.testing.assert_allclose(read.triangles, mesh.triangles, atol=1e-5)
    part = fc.load_part(data, filename=f"part.{fmt}")
    assert part.file_triangles == len(mesh.faces) and part.bodies == 2
    assert part.summary()["brep_faces"] is None


@pytest.mark.parametrize(("unit", "expected"), [(None, "mm"), ("inch", "in"),
                                              ("micron", "um"), ("meter", "m")])
def test_3mf_unit_attribute(unit, expected):
    import re
    import zipfile

    src = zipfile.ZipFile(io.BytesIO(trimesh.creation.box((1, 2, 3)).export(file_type="3mf")))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        for name in src.namelist():
            data = src.read(name)
            if name.endswith(".model"):
                data = re.sub(rb' unit="[a-z]+"', b"", data)
                if unit:
                    data = data.replace(b"<model ", b'<model unit="%s" ' % unit.encode(), 1)
            z.writestr(name, data)
    part = fc.load_part(out.getvalue())
    assert part.format == "3mf" and part.units == expected
    assert part.bounds[1].max() == pytest.approx(1.5)  # coordinates as written, not scaled


def test_format_detection_and_refusals():
    stl = trimesh.creation.box((1, 1, 1)).export(file_type="stl")
    step = lblock_step("mm")
    assert detect_format(step, "part.stl") == "step"  # the signature wins over the name
    assert detect_format(stl, None, "model/stl") == "stl"
    assert detect_format(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n") == "obj"
    # A binary STL whose header happens to hold OBJ-like lines is still an STL.
    odd = b"\nv 0 0 0\nf 1 2 3\n".ljust(80, b" ") + stl[80:]
    assert detect_format(odd) == "stl" and fc.load_part(odd).file_triangles == 12
    cases = [
        (stl, "part.step", "wrong_format"),
        (stl, "part.glb", "wrong_format"),
        (b"ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n#1=FOO(;\nENDSEC;\n", None, "unreadable"),
        (b"glTF\x02\x00\x00\x00" + b"\x00" * 40, None, "unreadable"),
        (b"ply\nformat ascii 1.0\nelement vertex 99\nend_header\n1 2", None, "unreadable"),
        (stl, "part.igs", "unsupported_format"),
    ]
    for data, name, reason in cases:
        with pytest.raises(fc.InvalidMeshError) as info:
            fc.load_part(data, filename=name)
        assert info.value.reason == reason, (name, info.value.message)
    with pytest.raises(fc.InvalidMeshError):  # a face naming a vertex that is not there
        fc.load_part(b"v 0 0 0\nv 1 0 0\nf 1 2 3\n", filename="part.obj")


def test_a_step_file_that_crashes_open_cascade_is_an_error_not_a_crash():
    # Unknown entity names where directions are referenced make Open CASCADE 7.8 (cascadio
    # 0.1.1) die of SIGSEGV; the conversion runs in a child process, so this process lives.
    broken = lblock_step("mm").replace(b"=DIRECTION(", b"=D\x01RECTION(")
    with pytest.raises(fc.InvalidMeshError) as info:
        fc.load_part(broken)
    assert info.value.reason == "unreadable" and "Incorrect Syntax" in info.value.message


def test_tessellation_file_round_trip(tmp_path):
    from fixture_core.formats import read_tessellation, save_tessellation

    read = read_mesh(lblock_step("in", 0.1))
    save_tessellation(read, tmp_path / "m.tess.npz")
    back = read_tessellation(tmp_path / "m.tess.npz")
    np.testing.assert_array_equal(back.triangles, read.triangles)
    np.testing.assert_array_equal(back.brep_face, read.brep_face)
    assert back.brep_faces == read.brep_faces and back.units == "in"
    part = fc.load_part(tmp_path / "m.tess.npz")
    assert part.format == "step" and len(part.brep_faces) == 8


def test_glb_of_a_step_keeps_no_brep_but_reads():
    # A GLB a user sends is a mesh: its triangles in node order, no unit.
    glb = trimesh.creation.box((1, 2, 3)).export(file_type="glb")
    part = fc.load_part(io.BytesIO(glb).getvalue())
    assert part.format == "glb" and part.units is None and part.brep_face is None


def test_cli_solves_a_step_file_by_brep_face(tmp_path, capsys):
    from fixture_core.cli import main

    part = tmp_path / "lblock.step"
    part.write_bytes(lblock_step("mm"))
    out = tmp_path / "result.json"
    code = main(["solve", str(part), "--target-candidates", "1500", "--restarts", "1",
                 "--kicks", "2", "--no-upper-bound", "--tolerance", "0.1",
                 "--fixed-brep", "7", "--forbid-brep", "3,6", "--json", str(out)])
    assert code == 0, capsys.readouterr().err
    import json

    result = json.loads(out.read_text())
    contacts = result["fixture"]["contacts"]
    assert [c["brep_face"] for c in contacts if c["fixed"]] == [7]
    assert not {3, 6} & {c["brep_face"] for c in contacts}
    assert result["mesh"]["tessellation"]["linear_deflection"] == 0.1
    assert main(["solve", str(part), "--fixed-brep", "9"]) == 2
    assert "unknown B-rep face 9" in capsys.readouterr().err
