"""STEP to triangles: Open CASCADE (through ``cascadio``) tessellates, each triangle keeps
its B-rep face, and the geometry stays in the file's length unit.

cascadio writes GLB in metres (the glTF convention) whatever the STEP file's unit is; the
coordinates and the B-rep parameters are scaled back here with the unit the file declares
(:func:`step_length_unit`). Its tolerance argument is in millimetres (Open CASCADE's working
unit): the caller's linear deflection, in the file's unit, is converted to it. The
conversion runs in a child process (:func:`_cascadio_scene`): Open CASCADE dies of SIGSEGV
on some malformed files. :mod:`fixture_core.formats` calls :func:`read_step`.
"""

from __future__ import annotations

import os
import re
import tempfile

import numpy as np

from .errors import InvalidMeshError, InvalidParameterError
from .formats import _METRES, Tessellation, _checked, _load_scene, _scene_triangles

__all__ = ["ANGULAR_DEFLECTION", "DEFAULT_DEFLECTION_REL", "DEFLECTION_REL_RANGE",
           "STEP_TIMEOUT_S", "read_step", "step_length_unit"]

#: Default linear deflection of a STEP tessellation, times the part's bounding-box diagonal.
DEFAULT_DEFLECTION_REL = 1e-3
#: Accepted linear deflections, times the part size: finer explodes the triangle count,
#: coarser loses the shape.
DEFLECTION_REL_RANGE = (1e-5, 0.05)
#: Angular deflection of the STEP tessellation (radians): curved faces get a segment at
#: least every 0.25 rad (about 14 degrees), so a contact's normal is within 0.125 rad of
#: the surface's.
ANGULAR_DEFLECTION = 0.25
_SI_PREFIX = {"$": "m", ".MILLI.": "mm", ".CENTI.": "cm", ".MICRO.": "um"}
_CONVERSION = {"INCH": "in", "IN": "in", "FOOT": "ft", "FT": "ft", "MILLIMETRE": "mm",
               "MILLIMETER": "mm", "METRE": "m", "METER": "m", "CENTIMETRE": "cm"}
#: B-rep parameters that are lengths or points (scaled with the unit); others are angles or
#: unit vectors.
_LENGTH_KEYS = {"origin", "extent_x", "extent_y", "extent_height", "radius", "apex",
                "extent_distance", "ref_radius", "center", "major_radius", "minor_radius"}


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
