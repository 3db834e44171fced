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
coordinates and the B-rep parameters are scaled back to the file's unit here, so a STEP part
keeps the coordinates its CAD system shows. Its tolerance argument is in millimetres (Open
CASCADE's working unit): :func:`read_step` converts the caller's linear deflection, which is
in the file's unit, to it.
"""

from __future__ import annotations

import io
import json
import os
import re
import tempfile
import zipfile
from dataclasses import dataclass, field

import numpy as np

from .errors import InvalidMeshError, InvalidParameterError
from .stl import MAX_COORDINATE, parse_stl

__all__ = ["DEFAULT_DEFLECTION_REL", "FORMATS", "MEDIA_TYPES", "EXTENSIONS", "Tessellation",
           "detect_file_format", "detect_format", "read_mesh", "read_tessellation", "save_tessellation",
           "step_length_unit"]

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
#: Default linear deflection of a STEP tessellation, times the part's bounding-box diagonal.
DEFAULT_DEFLECTION_REL = 1e-3
#: Accepted linear deflections, times the part size: finer explodes the triangle count,
#: coarser loses the shape.
DEFLECTION_REL_RANGE = (1e-5, 0.05)
#: Angular deflection of the STEP tessellation (radians): curved faces get a segment at
#: least every 0.25 rad (about 14 degrees), so a contact's normal is within 0.125 rad of
#: the surface's.
ANGULAR_DEFLECTION = 0.25
#: Suffix of a stored tessellation (:func:`save_tessellation`).
TESSELLATION_SUFFIX = ".tess.npz"

_NAMES = {"stl": "STL", "step": "STEP", "obj": "OBJ", "ply": "PLY", "3mf": "3MF", "glb": "GLB"}
_METRES = {"um": 1e-6, "mm": 1e-3, "cm": 1e-2, "m": 1.0, "in": 0.0254, "ft": 0.3048}
_SI_PREFIX = {"$": "m", ".MILLI.": "mm", ".CENTI.": "cm", ".MICRO.": "um"}
_CONVERSION = {"INCH": "in", "IN": "in", "FOOT": "ft", "FT": "ft", "MILLIMETRE": "mm",
               "MILLIMETER": "mm", "METRE": "m", "METER": "m", "CENTIMETRE": "cm"}
#: 3MF's unit attribute values, and trimesh's plural spelling of its default.
_3MF_UNITS = {"micron": "um", "millimeter": "mm", "centimeter": "cm", "meter": "m",
              "inch": "in", "foot": "ft", "microns": "um", "millimeters": "mm",
              "centimeters": "cm", "meters": "m", "inches": "in", "feet": "ft"}
#: B-rep parameters that are lengths or points (scaled with the unit); others are angles or
#: unit vectors.
_LENGTH_KEYS = {"origin", "extent_x", "extent_y", "extent_height", "radius", "apex",
                "extent_distance", "ref_radius", "center", "major_radius", "minor_radius"}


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
    head = data[:65536]
    if head.lstrip()[:5].lower() == b"solid":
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
        file's unit. Default :data:`DEFAULT_DEFLECTION_REL` times the part size; accepted
        within :data:`DEFLECTION_REL_RANGE` times it.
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


def step_length_unit(data: bytes) -> tuple[str | None, float | None, str | None]:
    """The length unit a STEP file declares: ``(units, metres per unit, name as written)``.

    The ``LENGTH_UNIT`` that a ``GLOBAL_UNIT_ASSIGNED_CONTEXT`` names (the first such
    context), else the first ``LENGTH_UNIT`` entity: ``SI_UNIT(prefix, .METRE.)`` or
    ``CONVERSION_BASED_UNIT('INCH', ...)``. ``(None, None, name)`` for a unit that is none
    of um, mm, cm, m, in, ft; ``(None, None, None)`` when there is none.
    """
    text = data.decode("latin-1")
    entities = {m.group(1): re.sub(r"\s+", "", m.group(2)).upper()
                for m in re.finditer(r"#(\d+)\s*=\s*([^;]*(?:LENGTH_UNIT|UNIT_ASSIGNED)[^;]*);",
                                     text)}
    order = []
    for body in entities.values():
        ctx = re.search(r"GLOBAL_UNIT_ASSIGNED_CONTEXT\(\(([^)]*)\)\)", body)
        if ctx:
            order = [r.strip("#") for r in ctx.group(1).split(",")]
            break
    candidates = [entities[r] for r in order if r in entities and "LENGTH_UNIT" in entities[r]]
    candidates += [b for b in entities.values() if "LENGTH_UNIT(" in b]
    for entity in candidates:
        si = re.search(r"SI_UNIT\((\$|\.\w+\.),\.METRE\.\)", entity)
        if si:
            units = _SI_PREFIX.get(si.group(1))
            return units, _METRES.get(units), si.group(1).strip(".$") + "METRE"
        conv = re.search(r"CONVERSION_BASED_UNIT\('([^']*)'", entity)
        if conv:
            units = _CONVERSION.get(conv.group(1).strip().upper())
            return units, _METRES.get(units), conv.group(1)
    return None, None, None


def read_step(data: bytes, linear_deflection: float | None = None,
              max_triangles: int | None = None) -> Tessellation:
    """Tessellate STEP bytes with Open CASCADE (``cascadio``), keeping each triangle's face.

    The geometry is returned in the file's length unit (cascadio writes metres). A coarse
    pass measures the part first: without ``linear_deflection`` the deflection is
    :data:`DEFAULT_DEFLECTION_REL` times its bounding-box diagonal, and a given one is
    checked against :data:`DEFLECTION_REL_RANGE` before the real pass.
    """
    units, metres, unit_name = step_length_unit(data)
    notes = []
    if metres is None:
        # Without a known unit the coordinates stay in cascadio's metres, and say so.
        units, metres = "m", 1.0
        notes.append(f"the STEP length unit {unit_name!r} is not one of "
                     f"{', '.join(_METRES)}: coordinates are in metres" if unit_name else
                     "the STEP file declares no length unit: coordinates are in metres")
    mm_per_unit = metres * 1000.0
    if linear_deflection is not None:
        linear_deflection = float(linear_deflection)
        if not (np.isfinite(linear_deflection) and linear_deflection > 0):
            raise InvalidParameterError(
                f"tolerance must be a positive number (linear deflection in the file's "
                f"unit), got {linear_deflection!r}", parameter="tolerance")
    with tempfile.TemporaryDirectory(prefix="fixture-step-") as tmp:
        src = os.path.join(tmp, "part.step")
        with open(src, "wb") as fh:
            fh.write(data)
        scene, info = _cascadio_scene(
            src, tmp, None if linear_deflection is None else linear_deflection * mm_per_unit)
    size = info["size_m"] / metres
    if info["refused"]:
        lo, hi = (r * size for r in DEFLECTION_REL_RANGE)
        raise InvalidParameterError(
            f"tolerance {linear_deflection:.6g} is outside [{lo:.3g}, {hi:.3g}]: "
            f"{DEFLECTION_REL_RANGE[0]:g} to {DEFLECTION_REL_RANGE[1]:g} times the "
            f"part size {size:.6g} ({units})", parameter="tolerance",
            value=linear_deflection, minimum=lo, maximum=hi)
    linear_deflection = info["tol_mm"] / mm_per_unit
    triangles, meshes, _ = _scene_triangles(scene, "step")
    triangles = _checked(triangles / metres, "step", max_triangles)
    brep_face, table = _brep(triangles, meshes, metres)
    return Tessellation(triangles, "step", units, brep_face, table, linear_deflection,
                        ANGULAR_DEFLECTION, tuple(notes))


#: Longest a STEP conversion may take, in seconds (a pathological file must not hold an
#: upload or a job for ever).
STEP_TIMEOUT_S = 600.0
#: The conversion, in a child process: a coarse pass (deflection relative to each edge, so
#: whatever the unit) whose bounding box (the GLB accessors' min/max) sizes the real pass.
#: argv: src, out, info, tolerance in mm or "auto", angular, default and range (relative).
_CONVERT = """
import json, math, struct, sys, cascadio
src, out, info, tol, ang, rel, lo, hi = sys.argv[1:9]
kw = dict(merge_primitives=True, use_parallel=False, include_brep=True)
code = cascadio.step_to_glb(src, out, tol_linear=0.5, tol_angular=0.5, tol_relative=True, **kw)
if code != 0:
    sys.exit(code)
with open(out, "rb") as fh:
    glb = fh.read()
doc = json.loads(glb[20:20 + struct.unpack_from("<I", glb, 12)[0]])
low, high = [math.inf] * 3, [-math.inf] * 3
for mesh in doc.get("meshes", []):
    for prim in mesh.get("primitives", []):
        if prim.get("mode", 4) != 4:
            continue  # PMI polylines, not the part's surface
        acc = doc["accessors"][prim["attributes"]["POSITION"]]
        low = [min(a, b) for a, b in zip(low, acc["min"])]
        high = [max(a, b) for a, b in zip(high, acc["max"])]
size = math.dist(low, high) if high[0] >= low[0] else 0.0
if not size > 0:
    sys.exit(3)
mm = float(rel) * size * 1000.0 if tol == "auto" else float(tol)
refused = not float(lo) * size * 1000.0 <= mm <= float(hi) * size * 1000.0
with open(info, "w") as fh:
    json.dump({"size_m": size, "tol_mm": mm, "refused": refused}, fh)
if refused:
    sys.exit(0)
sys.exit(cascadio.step_to_glb(src, out, tol_linear=mm, tol_angular=float(ang),
                              tol_relative=False, **kw))
"""


def _cascadio_scene(src: str, tmp: str, tol_mm: float | None):
    """cascadio's GLB of ``src`` (a trimesh Scene) and the child's ``info`` (part size in
    metres, the deflection used in mm, whether the given one was refused).

    The conversion runs in a child process: Open CASCADE crashes (SIGSEGV) on some
    malformed files, which is then a clear ``unreadable`` error instead of the death of the
    caller's process.
    """
    import json
    import subprocess
    import sys

    out, info_path = os.path.join(tmp, "part.glb"), os.path.join(tmp, "info.json")
    try:
        run = subprocess.run(
            [sys.executable, "-c", _CONVERT, src, out, info_path,
             "auto" if tol_mm is None else repr(float(tol_mm)), repr(ANGULAR_DEFLECTION),
             repr(DEFAULT_DEFLECTION_REL), *(repr(r) for r in DEFLECTION_REL_RANGE)],
            capture_output=True, timeout=STEP_TIMEOUT_S, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise InvalidMeshError(
            f"the STEP file could not be tessellated within {STEP_TIMEOUT_S:g} s",
            reason="unreadable", format="step") from None
    said = _occ_errors(run.stdout + run.stderr)
    if run.returncode != 0 or not os.path.exists(info_path):
        what = (f"Open CASCADE crashed on it (signal {-run.returncode})" if run.returncode < 0
                else "Open CASCADE found no shape in it (a syntax error, or a file without "
                     "B-rep geometry)")
        raise InvalidMeshError(f"the STEP file could not be read: {what}"
                               + (f"; it reported: {said}" if said else ""),
                               reason="unreadable", format="step", status=run.returncode)
    with open(info_path) as fh:
        info = json.load(fh)
    if info["refused"]:
        return None, info
    with open(out, "rb") as fh:
        return _load_scene(fh.read(), "glb"), info


def _occ_errors(output: bytes) -> str:
    """Open CASCADE's error lines (``*** ERR ... ***``), without colour codes, for a message."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", output.decode("utf-8", "replace"))
    lines = [ln.strip(" *") for ln in text.splitlines() if "ERR" in ln]
    return "; ".join(dict.fromkeys(lines))[:500]


def _brep(triangles: np.ndarray, meshes, metres: float):
    """Global B-rep face indices (meshes numbered on in node order) and the face table."""
    brep_face = np.full(len(triangles), -1, np.int64)
    table = []
    for start, stop, geom in meshes:
        faces = (geom.metadata.get("cascadio") or {}).get("brep_faces") or []
        local = (getattr(geom, "face_attributes", None) or {}).get("brep_index")
        if local is None or not len(faces):
            continue
        local = np.asarray(local, np.int64)
        ok = (local >= 0) & (local < len(faces))
        offset = len(table)
        brep_face[start:stop][ok] = local[ok] + offset
        for i, entry in enumerate(faces):
            table.append(_face_entry(offset + i, entry, metres))
    tri = triangles
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    have = brep_face >= 0
    counts = np.bincount(brep_face[have], minlength=len(table))
    areas = np.bincount(brep_face[have], area[have], minlength=len(table))
    for entry, n, a in zip(table, counts, areas, strict=True):
        entry["triangles"] = int(n)
        entry["area"] = float(a)
    return brep_face, tuple(table)


def _face_entry(index: int, entry, metres: float) -> dict:
    if not isinstance(entry, dict) or entry.get("type") is None:
        return {"index": index, "type": "other", "parameters": {}}
    params = {}
    for key, value in entry.items():
        if key in ("face_index", "type"):
            continue
        if key in _LENGTH_KEYS:
            value = (np.asarray(value, np.float64) / metres).tolist()
        params[key] = value
    return {"index": index, "type": str(entry["type"]), "parameters": params}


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
