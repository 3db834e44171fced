"""Files to triangles: STL, STEP, OBJ, PLY, 3MF and GLB, the one place a file becomes geometry.

Every reader returns a :class:`Tessellation`: the triangles in the file's order, the length
unit the file states, and for STEP the B-rep face each triangle came from with that face's
analytic type and parameters. :func:`fixture_core.load_part` builds the part from it.

*File order* (the face indices of results, ``fixed`` and ``forbidden``):

- STL: the facets of the file (:mod:`fixture_core.stl`).
- OBJ, PLY: the faces of the file, polygons split into triangles by trimesh (fan order).
- GLB, 3MF: each mesh in the scene's node order (trimesh's traversal), its triangles in
  their stored order, with the node's transform applied.
- STEP: the tessellation's triangle order: Open CASCADE (through ``cascadio``) meshes the
  B-rep faces and writes one GLB primitive per part, which is then read as a GLB. The order
  is deterministic for one file, tolerance and cascadio version; uploads store the
  tessellation so that a stored mesh keeps its face indices whatever changes later.

Units: STEP's length unit (``SI_UNIT`` with its prefix, or a conversion-based inch or foot)
and 3MF's ``unit`` attribute are reported; STL, OBJ, PLY and GLB state none (``None``).
cascadio writes GLB in metres (the glTF convention) whatever the STEP file's unit is; the
coordinates and the B-rep parameters are scaled back to the file's unit (:mod:`fixture_core.step`),
so a STEP part keeps the coordinates its CAD system shows.
"""

from __future__ import annotations

import io
import json
import os
import re
import zipfile
from dataclasses import dataclass, field

import numpy as np

from .errors import InvalidMeshError, InvalidParameterError
from .stl import MAX_COORDINATE, parse_stl

__all__ = ["FORMATS", "MEDIA_TYPES", "EXTENSIONS", "Tessellation", "detect_file_format",
           "detect_format", "read_mesh", "read_tessellation", "save_tessellation"]

#: Formats read, by the names results and the service use.
FORMATS = ("stl", "step", "obj", "ply", "3mf", "glb")
EXTENSIONS = {".stl": "stl", ".stp": "step", ".step": "step", ".p21": "step", ".obj": "obj",
              ".ply": "ply", ".3mf": "3mf", ".glb": "glb"}
#: Media types of raw uploads, and the format each names.
MEDIA_TYPES = {
    "model/stl": "stl", "model/x.stl-binary": "stl", "model/x.stl-ascii": "stl",
    "application/sla": "stl", "application/vnd.ms-pki.stl": "stl",
    "model/step": "step", "application/step": "step", "application/p21": "step",
    "model/obj": "obj", "model/ply": "ply", "application/ply": "ply", "model/3mf": "3mf",
    "application/vnd.ms-package.3dmanufacturing-3dmodel+xml": "3mf",
    "model/gltf-binary": "glb",
}
#: Extensions of formats that are recognised but not read, for a clear refusal.
_UNSUPPORTED = {".igs": "IGES", ".iges": "IGES", ".gltf": "glTF JSON (send .glb)",
                ".dae": "COLLADA", ".fbx": "FBX", ".x_t": "Parasolid", ".sldprt": "SolidWorks",
                ".dwg": "DWG", ".dxf": "DXF", ".3ds": "3DS", ".off": "OFF", ".amf": "AMF",
                ".stpz": "compressed STEP", ".jt": "JT"}
#: Suffix of a stored tessellation (:func:`save_tessellation`).
TESSELLATION_SUFFIX = ".tess.npz"

_NAMES = {"stl": "STL", "step": "STEP", "obj": "OBJ", "ply": "PLY", "3mf": "3MF", "glb": "GLB"}
_METRES = {"um": 1e-6, "mm": 1e-3, "cm": 1e-2, "m": 1.0, "in": 0.0254, "ft": 0.3048}
#: 3MF's unit attribute values, and trimesh's plural spelling of its default.
_3MF_UNITS = {"micron": "um", "millimeter": "mm", "centimeter": "cm", "meter": "m",
              "inch": "in", "foot": "ft", "microns": "um", "millimeters": "mm",
              "centimeters": "cm", "meters": "m", "inches": "in", "feet": "ft"}
@dataclass(frozen=True)
class Tessellation:
    """A file's triangles and what the file says about them.

    Attributes
    ----------
    triangles : (F, 3, 3) float64
        In file order, in the file's unit.
    format : str
        One of :data:`FORMATS`.
    units : str or None
        ``um``, ``mm``, ``cm``, ``m``, ``in`` or ``ft`` as the file states it; None when the
        format has no unit (STL, OBJ, PLY, GLB) or the unit is not one of these.
    brep_face : (F,) int64 or None
        STEP: the B-rep face of each triangle (``-1`` for triangles of a mesh without B-rep
        data); None for the other formats.
    brep_faces : tuple of dict
        STEP: per B-rep face ``index``, ``type`` (plane, cylinder, cone, sphere, torus or
        other), ``parameters`` (cascadio's, lengths in the file's unit), ``area`` and
        ``triangles`` (count).
    linear_deflection, angular_deflection : float or None
        STEP: the tessellation's tolerances (file unit, radians).
    notes : tuple of str
        What the reader had to assume (an unknown unit, ...).
    """

    triangles: np.ndarray
    format: str
    units: str | None = None
    brep_face: np.ndarray | None = None
    brep_faces: tuple = ()
    linear_deflection: float | None = None
    angular_deflection: float | None = None
    notes: tuple = field(default_factory=tuple)

    def info(self) -> dict:
        """The plain-JSON description a part summary carries (without the face table)."""
        out = {"format": self.format, "units": self.units}
        if self.format == "step":
            out["tessellation"] = {"linear_deflection": self.linear_deflection,
                                   "angular_deflection": self.angular_deflection}
        return out


def detect_format(data: bytes, filename: str | None = None, media_type: str | None = None
                  ) -> str:
    """The format of a file, from its bytes first, then its name, then its media type.

    Bytes that carry a signature (STEP's ``ISO-10303-21``, GLB's ``glTF``, PLY's ``ply``, a
    ZIP holding ``3D/3dmodel.model``) decide; otherwise the name's extension, then the media
    type; otherwise STL (whose parser names what is wrong with anything else).

    Raises
    ------
    InvalidMeshError
        ``unsupported_format`` for a known but unread format, ``wrong_format`` when the
        name or media type promises a signed format that the bytes do not carry.
    """
    sniffed = _sniff(data)
    declared, source = None, None
    ext = _extension(filename)
    if ext in _UNSUPPORTED:
        raise InvalidMeshError(
            f"{filename!r} is {_UNSUPPORTED[ext]}, which is not supported; send STL, STEP "
            f"(.stp, .step), OBJ, PLY, 3MF or GLB", reason="unsupported_format",
            filename=filename)
    if ext in EXTENSIONS:
        declared, source = EXTENSIONS[ext], f"the file name {filename!r}"
    elif media_type and MEDIA_TYPES.get(media_type.lower()):
        declared, source = MEDIA_TYPES[media_type.lower()], f"the media type {media_type!r}"
    if sniffed is not None:
        return sniffed
    if declared in ("step", "glb", "ply", "3mf"):
        raise InvalidMeshError(
            f"{source} says {_NAMES[declared]}, but the bytes are not {_NAMES[declared]}: "
            f"{_SIGNATURES[declared]}", reason="wrong_format", expected=declared)
    if declared is not None:
        return declared
    if _looks_like_obj(data):
        return "obj"
    return "stl"


def detect_file_format(path, filename: str | None = None, media_type: str | None = None
                       ) -> str:
    """:func:`detect_format` of a file, reading only its head unless the head is a ZIP or
    could start an OBJ (so a large STL is not read twice)."""
    with open(path, "rb") as fh:
        head = fh.read(65536)
        if head[:4] == b"PK\x03\x04" or re.search(rb"(?m)^v\s+\S", head):
            head += fh.read()
    return detect_format(head, filename or os.path.basename(os.fspath(path)), media_type)


_SIGNATURES = {"step": "a STEP file starts with 'ISO-10303-21;'",
               "glb": "a GLB file starts with 'glTF'",
               "ply": "a PLY file starts with 'ply'",
               "3mf": "a 3MF file is a ZIP archive holding 3D/3dmodel.model"}


def _extension(filename: str | None) -> str | None:
    if not filename:
        return None
    return os.path.splitext(filename.lower())[1] or None


def _sniff(data: bytes) -> str | None:
    head = data[:64].lstrip()
    if head.upper().startswith(b"ISO-10303-21"):
        return "step"
    if data[:4] == b"glTF":
        return "glb"
    if data[:4] in (b"ply\n", b"ply\r"):
        return "ply"
    if data[:4] == b"PK\x03\x04":
        try:
            names = zipfile.ZipFile(io.BytesIO(data)).namelist()
        except zipfile.BadZipFile:
            return None
        if any(n.lower().lstrip("/") == "3d/3dmodel.model" for n in names):
            return "3mf"
    return None


def _looks_like_obj(data: bytes) -> bool:
    """Text with ``v`` and ``f`` lines; never a binary STL (its size matches its count) or
    text that starts with ``solid``, which the STL parser reads."""
    head = data[:65536]
    if head.lstrip()[:5].lower() == b"solid":
        return False
    if len(data) >= 84 and 84 + 50 * int.from_bytes(data[80:84], "little") == len(data):
        return False
    sample = head[:4096]
    if sum(32 <= b < 127 or b in (9, 10, 13) for b in sample) < 0.97 * len(sample):
        return False
    return (re.search(rb"(?m)^v\s+\S", head) is not None
            and re.search(rb"(?m)^f\s+\S", data) is not None)


def read_mesh(source, *, filename: str | None = None, media_type: str | None = None,
              format: str | None = None, linear_deflection: float | None = None,
              max_triangles: int | None = None) -> Tessellation:
    """Read STL, STEP, OBJ, PLY, 3MF or GLB bytes (or a file) into a :class:`Tessellation`.

    Parameters
    ----------
    source : bytes or str or os.PathLike
    filename, media_type : str, optional
        Hints for :func:`detect_format` (a path's own name is used when not given).
    format : str, optional
        One of :data:`FORMATS`, to skip detection.
    linear_deflection : float, optional
        STEP only: the largest distance between the tessellation and the surface, in the
        file's unit. Default :data:`fixture_core.step.DEFAULT_DEFLECTION_REL` times the part size;
        accepted within :data:`fixture_core.step.DEFLECTION_REL_RANGE` times it.
    max_triangles : int, optional

    Raises
    ------
    InvalidMeshError
        The file is unreadable, of an unsupported format, or holds no triangles.
    InvalidParameterError
        ``linear_deflection`` out of range (``parameter="tolerance"``).
    """
    if isinstance(source, (str, os.PathLike)):
        filename = filename or os.path.basename(os.fspath(source))
        if os.fspath(source).endswith(TESSELLATION_SUFFIX):
            return read_tessellation(source)
        with open(source, "rb") as fh:
            data = fh.read()
    else:
        data = bytes(source)
    fmt = format or detect_format(data, filename, media_type)
    if linear_deflection is not None and fmt != "step":
        raise InvalidParameterError(
            f"tolerance (linear deflection) applies to STEP files only; this file is "
            f"{_NAMES.get(fmt, fmt)}", parameter="tolerance")
    if fmt == "stl":
        return Tessellation(parse_stl(data, max_triangles), "stl")
    if fmt == "step":
        from .step import read_step

        return read_step(data, linear_deflection, max_triangles)
    if fmt not in FORMATS:
        raise InvalidMeshError(f"unknown format {fmt!r}; use one of {', '.join(FORMATS)}",
                               reason="unsupported_format")
    scene = _load_scene(data, fmt)
    triangles, _, _ = _scene_triangles(scene, fmt)
    units = None
    if fmt == "3mf":
        # The 3MF core specification's default unit is the millimetre.
        units = _3MF_UNITS.get(str(scene.units).lower()) if scene.units else "mm"
    return Tessellation(_checked(triangles, fmt, max_triangles), fmt, units)


def _load_scene(data: bytes, fmt: str):
    import trimesh

    try:
        scene = trimesh.load(io.BytesIO(data), file_type=fmt, process=False, force="scene")
    except Exception as exc:  # trimesh's loaders raise anything on a broken file
        raise InvalidMeshError(f"the {_NAMES[fmt]} file could not be read: {exc}",
                               reason="unreadable", format=fmt) from None
    return scene


def _scene_triangles(scene, fmt: str):
    """Triangles of every mesh in node order (transforms applied) and, per mesh, its range
    and its cascadio metadata."""
    import trimesh

    pieces, meshes = [], []
    start = 0
    for node in scene.graph.nodes_geometry:
        transform, name = scene.graph[node]
        geom = scene.geometry.get(name)
        if not isinstance(geom, trimesh.Trimesh) or not len(geom.faces):
            continue  # a Path (STEP's PMI curves) or a point cloud: no surface
        vertices = trimesh.transform_points(np.asarray(geom.vertices, np.float64), transform)
        pieces.append(vertices[np.asarray(geom.faces)])
        meshes.append((start, start + len(geom.faces), geom))
        start += len(geom.faces)
    if not pieces:
        raise InvalidMeshError(f"the {_NAMES[fmt]} file holds no triangles", reason="empty",
                               format=fmt)
    return np.concatenate(pieces), meshes, start


def _checked(triangles: np.ndarray, fmt: str, max_triangles: int | None) -> np.ndarray:
    if max_triangles is not None and len(triangles) > max_triangles:
        hint = (": pass a larger tolerance (linear deflection) for a coarser tessellation"
                if fmt == "step" else "")
        raise InvalidMeshError(
            f"the {_NAMES[fmt]} file has {len(triangles)} triangles, more than the limit of "
            f"{max_triangles}{hint}", reason="too_many_triangles", triangles=len(triangles),
            limit=max_triangles)
    if not np.isfinite(triangles).all():
        raise InvalidMeshError(f"the {_NAMES[fmt]} file has NaN or infinite coordinates",
                               reason="non_finite")
    big = float(np.abs(triangles).max())
    if big > MAX_COORDINATE:
        raise InvalidMeshError(
            f"coordinates up to {big:.3g} exceed the supported magnitude {MAX_COORDINATE:.0e}",
            reason="non_finite", max_abs=big)
    return triangles


def save_tessellation(t: Tessellation, path) -> None:
    """Write ``t`` as an ``.npz`` (no pickles) that :func:`read_tessellation` reads back."""
    meta = {"format": t.format, "units": t.units, "brep_faces": list(t.brep_faces),
            "linear_deflection": t.linear_deflection,
            "angular_deflection": t.angular_deflection, "notes": list(t.notes)}
    arrays = {"triangles": np.asarray(t.triangles, np.float64),
              "meta": np.frombuffer(json.dumps(meta).encode(), np.uint8)}
    if t.brep_face is not None:
        arrays["brep_face"] = np.asarray(t.brep_face, np.int64)
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def read_tessellation(path) -> Tessellation:
    """A :class:`Tessellation` written by :func:`save_tessellation`."""
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(bytes(z["meta"]).decode())
        brep = z["brep_face"] if "brep_face" in z.files else None
        return Tessellation(z["triangles"], meta["format"], meta["units"], brep,
                            tuple(meta["brep_faces"]), meta["linear_deflection"],
                            meta["angular_deflection"], tuple(meta["notes"]))
