"""STL bytes to triangles: the one place where a file becomes geometry.

trimesh's loader returns an empty mesh for many broken files instead of raising, and cannot
say *why* a file is bad. This parser says which of the failure kinds a file has (``empty``,
``truncated``, ``not_stl``, ``count_mismatch``, ``non_finite``, ``too_many_triangles``) and
keeps the triangles in the file's order, so that face index ``k`` always means the ``k``-th
facet of the uploaded file.
"""

from __future__ import annotations

import re

import numpy as np

from .errors import InvalidMeshError

__all__ = ["iter_triangles", "parse_stl", "MAX_COORDINATE"]

#: Coordinates beyond this magnitude overflow areas and cross products in float64.
MAX_COORDINATE = 1e12

_BINARY_HEADER = 84
_BINARY_RECORD = 50
_RECORD_DTYPE = np.dtype(
    [("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")]
)
_MAGIC = {
    b"\x89PNG": "a PNG image",
    b"PK\x03\x04": "a ZIP archive",
    b"%PDF": "a PDF document",
    b"GIF8": "a GIF image",
    b"\xff\xd8\xff": "a JPEG image",
    b"\x1f\x8b": "a gzip archive",
    b"ply": "a PLY file",
    b"<?xml": "an XML document",
    b"{": "a JSON document",
}
_NUMBER = rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?(?:nan|inf|infinity)"
_VERTEX_RE = re.compile(
    rb"vertex\s+(" + _NUMBER + rb")\s+(" + _NUMBER + rb")\s+(" + _NUMBER + rb")",
    re.IGNORECASE,
)


def parse_stl(data: bytes, max_triangles: int | None = None) -> np.ndarray:
    """Parse binary or ASCII STL bytes.

    Parameters
    ----------
    data : bytes
        The whole file.
    max_triangles : int, optional
        Refuse files with more facets, before allocating them.

    Returns
    -------
    triangles : (F, 3, 3) float64
        Vertex coordinates of each facet, in file order.

    Raises
    ------
    InvalidMeshError
        With ``reason`` naming what is wrong with the file.
    """
    size = len(data)
    if size == 0 or not data.strip():
        raise InvalidMeshError("the STL file is empty (0 bytes of geometry)", reason="empty")
    # A binary STL may start with "solid" (idler_riser.stl does): trust the size arithmetic
    # first, and only fall back to ASCII when the sizes do not match.
    if size >= _BINARY_HEADER:
        count = int(np.frombuffer(data, "<u4", 1, 80)[0])
        if _BINARY_HEADER + _BINARY_RECORD * count == size and count > 0:
            return _finish(_parse_binary(data, count, max_triangles))
    head = data[:512].lstrip().lower()
    if head.startswith(b"solid") and _looks_textual(data[:4096]):
        return _finish(_parse_ascii(data, max_triangles))
    for magic, what in _MAGIC.items():
        if data.lstrip()[: len(magic)].lower() == magic.lower():
            raise InvalidMeshError(
                f"the file is not an STL: it looks like {what}", reason="not_stl"
            )
    if _looks_textual(data[:4096]):
        raise InvalidMeshError(
            "the file is not an STL: it is text that does not start with 'solid'",
            reason="not_stl",
        )
    if size < _BINARY_HEADER:
        raise InvalidMeshError(
            f"the file is truncated: {size} bytes, shorter than the 84-byte binary STL header",
            reason="truncated",
        )
    count = int(np.frombuffer(data, "<u4", 1, 80)[0])
    body = size - _BINARY_HEADER
    held, partial = divmod(body, _BINARY_RECORD)
    if count == 0:
        raise InvalidMeshError(
            "the binary STL header declares 0 triangles", reason="empty", declared=0
        )
    if partial and held < count:
        raise InvalidMeshError(
            f"the binary STL is truncated: the header declares {count} triangles "
            f"({_BINARY_HEADER + _BINARY_RECORD * count} bytes) but the file has {size} bytes, "
            f"ending inside triangle {held}",
            reason="truncated",
            declared=count,
            bytes=size,
        )
    raise InvalidMeshError(
        f"the binary STL header declares {count} triangles but the file holds "
        f"{held} whole triangle records ({size} bytes)",
        reason="count_mismatch",
        declared=count,
        held=held,
        bytes=size,
    )


def iter_triangles(data, chunk: int = 65_536, max_triangles: int | None = None):
    """The triangles of an STL that :func:`parse_stl` accepted, in file order, in chunks.

    A binary file is read ``chunk`` records at a time, so a memory-mapped file costs one
    chunk of memory (about 5 MB at the default) however large it is; an ASCII file is parsed
    whole.

    Parameters
    ----------
    data : bytes-like
        The whole file (``bytes`` or an ``mmap``).
    chunk : int

    Yields
    ------
    (m, 3, 3) float64
    """
    size = len(data)
    if size >= _BINARY_HEADER:
        count = int(np.frombuffer(data, "<u4", 1, 80)[0])
        if _BINARY_HEADER + _BINARY_RECORD * count == size and count > 0:
            _check_count(count, max_triangles)
            records = np.frombuffer(data, _RECORD_DTYPE, count, _BINARY_HEADER)
            for start in range(0, count, chunk):
                yield records["vertices"][start:start + chunk].astype(np.float64)
            return
    yield parse_stl(bytes(data), max_triangles)


def _looks_textual(chunk: bytes) -> bool:
    if not chunk:
        return False
    printable = sum(1 for b in chunk if 32 <= b < 127 or b in (9, 10, 13))
    return printable / len(chunk) > 0.97


def _check_count(count: int, max_triangles: int | None) -> None:
    if max_triangles is not None and count > max_triangles:
        raise InvalidMeshError(
            f"the STL has {count} triangles, more than the limit of {max_triangles}",
            reason="too_many_triangles",
            triangles=count,
            limit=max_triangles,
        )


def _parse_binary(data: bytes, count: int, max_triangles: int | None) -> np.ndarray:
    _check_count(count, max_triangles)
    records = np.frombuffer(data, _RECORD_DTYPE, count, _BINARY_HEADER)
    return records["vertices"].astype(np.float64)


def _parse_ascii(data: bytes, max_triangles: int | None) -> np.ndarray:
    lowered = data.lower()
    facets = lowered.count(b"endfacet")
    _check_count(max(facets, lowered.count(b"facet normal")), max_triangles)
    numbers = _VERTEX_RE.findall(data)
    if not numbers:
        raise InvalidMeshError(
            "the ASCII STL contains no 'vertex' lines", reason="empty"
        )
    if len(numbers) % 3:
        raise InvalidMeshError(
            f"the ASCII STL is truncated: {len(numbers)} vertex lines is not a multiple of 3",
            reason="truncated",
            vertices=len(numbers),
        )
    triangles = len(numbers) // 3
    loops, endloops = lowered.count(b"outer loop"), lowered.count(b"endloop")
    if not (loops == endloops == facets == triangles):
        raise InvalidMeshError(
            f"the ASCII STL is malformed or truncated: {triangles} triangles of vertices, "
            f"{loops} 'outer loop', {endloops} 'endloop' and {facets} 'endfacet' lines",
            reason="truncated",
            triangles=triangles,
            loops=loops,
            endloops=endloops,
            endfacets=facets,
        )
    values = np.array(numbers, dtype=np.float64)
    return values.reshape(triangles, 3, 3)


def _finish(triangles: np.ndarray) -> np.ndarray:
    if not np.isfinite(triangles).all():
        bad = int((~np.isfinite(triangles)).any(axis=(1, 2)).sum())
        first = int(np.flatnonzero((~np.isfinite(triangles)).any(axis=(1, 2)))[0])
        raise InvalidMeshError(
            f"{bad} triangles have NaN or infinite coordinates (first: triangle {first})",
            reason="non_finite",
            triangles=bad,
            first=first,
        )
    big = np.abs(triangles).max()
    if big > MAX_COORDINATE:
        raise InvalidMeshError(
            f"coordinates up to {big:.3g} exceed the supported magnitude {MAX_COORDINATE:.0e}",
            reason="non_finite",
            max_abs=float(big),
        )
    return triangles
