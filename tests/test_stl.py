"""The STL parser: file order kept, and every kind of broken file named."""

import struct

import numpy as np
import pytest
import trimesh

from fixture_core import InvalidMeshError, parse_stl


def binary_stl(tri, header=b"fixture-service test", declared=None):
    tri = np.asarray(tri, np.float32)
    out = bytearray(header.ljust(80, b" ")[:80])
    out += struct.pack("<I", len(tri) if declared is None else declared)
    for t in tri:
        out += struct.pack("<3f", 0, 0, 0) + t.astype("<f4").tobytes() + b"\0\0"
    return bytes(out)


def ascii_stl(tri, endloop=True):
    lines = ["solid test"]
    for t in tri:
        lines += ["facet normal 0 0 0", " outer loop"]
        lines += [f"  vertex {x} {y} {z}" for x, y, z in t]
        if endloop:
            lines.append(" endloop")
        lines.append("endfacet")
    lines.append("endsolid test")
    return "\n".join(lines).encode()


@pytest.fixture
def triangles():
    return trimesh.creation.box().triangles


def test_binary_keeps_file_order(triangles):
    got = parse_stl(binary_stl(triangles))
    np.testing.assert_allclose(got, triangles.astype(np.float32))


def test_binary_whose_header_starts_with_solid(triangles):
    got = parse_stl(binary_stl(triangles, header=b"solid but binary"))
    assert got.shape == (12, 3, 3)


def test_ascii_keeps_file_order(triangles):
    got = parse_stl(ascii_stl(triangles))
    np.testing.assert_allclose(got, triangles)


@pytest.mark.parametrize(
    "data, reason",
    [
        (b"", "empty"),
        (b"   \n", "empty"),
        (b"x", "not_stl"),
        (b"\x00" * 83, "truncated"),
        (b"\x89PNG\r\n\x1a\n" + b"\x00" * 200, "not_stl"),
        (b"PK\x03\x04" + b"\x00" * 200, "not_stl"),
        (b"hello world, this is not a mesh\n" * 4, "not_stl"),
    ],
)
def test_broken_files_say_why(data, reason):
    with pytest.raises(InvalidMeshError) as exc:
        parse_stl(data)
    assert exc.value.reason == reason


def test_header_claims_more_than_file_holds(triangles):
    data = binary_stl(triangles, declared=10**9)[:200]
    with pytest.raises(InvalidMeshError) as exc:
        parse_stl(data)
    assert exc.value.reason in ("truncated", "count_mismatch")
    assert "1000000000" in exc.value.message


def test_truncated_binary(triangles):
    data = binary_stl(triangles)
    with pytest.raises(InvalidMeshError) as exc:
        parse_stl(data[:-20])
    assert exc.value.reason == "truncated"


def test_whole_records_but_wrong_count(triangles):
    data = binary_stl(triangles, declared=20)
    with pytest.raises(InvalidMeshError) as exc:
        parse_stl(data)
    assert exc.value.reason == "count_mismatch"
    assert exc.value.details["held"] == 12


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e300"])
def test_ascii_non_finite(triangles, value):
    text = ascii_stl(triangles).decode().replace("vertex 0.5", f"vertex {value}", 1)
    with pytest.raises(InvalidMeshError) as exc:
        parse_stl(text.encode())
    assert exc.value.reason == "non_finite"


def test_ascii_missing_endloop(triangles):
    with pytest.raises(InvalidMeshError) as exc:
        parse_stl(ascii_stl(triangles, endloop=False))
    assert exc.value.reason == "truncated"


def test_too_many_triangles_refused_before_parsing(triangles):
    with pytest.raises(InvalidMeshError) as exc:
        parse_stl(binary_stl(triangles), max_triangles=5)
    assert exc.value.reason == "too_many_triangles"
