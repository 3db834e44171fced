"""The workpiece: a cleaned, consistently wound mesh that remembers the file's face order.

trimesh's default processing merges vertices and may drop or reorder faces. Clients refer to
faces by their index in the uploaded file, so the mesh is built here with ``process=False``
and every kept face carries the index of the file triangle it came from. Files of every
format are read by :mod:`fixture_core.formats`; a STEP part also keeps the B-rep face of
each file triangle (``Part.brep_face``) and the faces' table (``Part.brep_faces``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace

import numpy as np
import trimesh

from .bodies import bodies_warning, label_bodies
from .compiled import writeable
from .corners import Corners
from .edges import EdgeGroups as _Edges
from .errors import InvalidMeshError
from .formats import Tessellation, read_mesh
from .merge import bounds, compiled_kernels, duplicates, merge_vertices
from .notices import FixtureWarning, warning
from .tolerances import DEFAULT_TOLERANCES, Tolerances

__all__ = ["Part", "load_part"]


@dataclass(frozen=True)
class Part:
    """A workpiece ready for fixturing.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        Kept faces only, outward winding, merged vertices, ``process=False``.
    face_map : (F,) int64
        ``face_map[k]`` is the file triangle index of ``mesh.faces[k]``.
    offerable : (F,) bool
        Faces that may carry a contact. Zero-area faces with three distinct vertices stay in
        the mesh (they close T-junctions, so watertightness depends on them) but are never
        offered as contacts.
    file_triangles : int
        Number of triangles in the file.
    dropped_degenerate, dropped_duplicate : int
        Triangles of the file that are never offered as contacts.
    watertight : bool
    winding_repaired : bool
        Some faces were flipped to make the winding consistent or outward.
    bodies : int
        Connected components (see :mod:`fixture_core.bodies`): a solve refuses more than
        one unless it is told ``body=<index>`` or ``bodies="rigid"``.
    center_of_mass : (3,) float64
        Of the solid when watertight, else the area-weighted surface centroid.
    volume : float or None
        Enclosed volume when watertight.
    size : float
        Bounding-box diagonal, the length scale of every tolerance.
    warnings : tuple of FixtureWarning
    body_of : (F,) int64
        Body index of each mesh face, 0 the largest (see :mod:`fixture_core.bodies`).
    body_table : tuple of dict
        Each body (at most :data:`fixture_core.bodies.MAX_LISTED_BODIES`): triangles,
        file face range, watertight, volume, area, bounding box, centre of mass.
    format : str
        The file's format (:data:`fixture_core.formats.FORMATS`); ``"mesh"`` for arrays and
        ``trimesh.Trimesh`` objects.
    units : str or None
        The length unit the file states (STEP, 3MF), else None.
    brep_face : (file_triangles,) int64 or None
        STEP: the B-rep face of each file triangle (-1: none); None for other formats.
    brep_faces : tuple of dict
        STEP: ``index``, ``type``, ``parameters``, ``area``, ``triangles`` of each B-rep face.
    source_info : dict
        What the reader reports beyond that (the STEP tessellation's tolerances).
    edge_pairs : (E, 2) int64 or None
        The two edges (``3 f + k``: corner ``k`` to ``k + 1`` of mesh face ``f``) of each
        edge shared by exactly two faces, found while loading (slots of the faces before
        any winding repair; the faces are those of the mesh); the contact set's adjacency
        when the mesh is taken unrefined.
    corners : Corners or None
        The mesh faces' corner columns, gathered while loading (None when the winding was
        repaired after they were taken); the contact set's longest edges and face areas.
    """

    mesh: trimesh.Trimesh
    face_map: np.ndarray
    offerable: np.ndarray
    file_triangles: int
    dropped_degenerate: int
    dropped_duplicate: int
    watertight: bool
    winding_repaired: bool
    bodies: int
    center_of_mass: np.ndarray
    volume: float | None
    size: float
    warnings: tuple[FixtureWarning, ...] = field(default_factory=tuple)
    body_of: np.ndarray | None = None
    body_table: tuple = ()
    format: str = "mesh"
    units: str | None = None
    brep_face: np.ndarray | None = None
    brep_faces: tuple = ()
    source_info: dict = field(default_factory=dict)
    edge_pairs: np.ndarray | None = field(default=None, repr=False, compare=False)
    corners: Corners | None = field(default=None, repr=False, compare=False)

    @property
    def dropped(self) -> int:
        return self.dropped_degenerate + self.dropped_duplicate

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float64: minimum and maximum corner."""
        return self.mesh.bounds

    def brep_of(self, faces) -> list:
        """The B-rep face of each file face index (None for non-STEP parts)."""
        if self.brep_face is None:
            return [None for _ in faces]
        return [None if (b := int(self.brep_face[int(f)])) < 0 else b for f in faces]

    def summary(self, brep_table: bool = True) -> dict:
        """Plain-JSON description (the service's mesh body uses it).

        ``brep_table=False`` leaves the B-rep face table out (a result carries only the
        count; the mesh lists the faces).
        """
        out = {
            "triangles": self.file_triangles,
            "triangles_dropped": self.dropped,
            "dropped_degenerate": self.dropped_degenerate,
            "dropped_duplicate": self.dropped_duplicate,
            "watertight": self.watertight,
            "winding_repaired": self.winding_repaired,
            "bodies": self.bodies,
            "body_details": [dict(b) for b in self.body_table],
            "bounding_box": {
                "min": [float(x) for x in self.bounds[0]],
                "max": [float(x) for x in self.bounds[1]],
            },
            "volume": None if self.volume is None else float(self.volume),
            "center_of_mass": [float(x) for x in self.center_of_mass],
            "warnings": [w.to_dict() for w in self.warnings],
            "format": self.format,
            "units": self.units,
            "brep_face_count": None if self.brep_face is None else len(self.brep_faces),
            **self.source_info,
        }
        if brep_table:
            out["brep_faces"] = (None if self.brep_face is None
                                 else [dict(b) for b in self.brep_faces])
        return out


def load_part(
    source,
    tolerances: Tolerances = DEFAULT_TOLERANCES,
    max_triangles: int | None = None,
    *,
    linear_deflection: float | None = None,
    filename: str | None = None,
    media_type: str | None = None,
) -> Part:
    """Build a :class:`Part` from a file's bytes, a path, a ``trimesh.Trimesh`` or triangles.

    Parameters
    ----------
    source : bytes, str, os.PathLike, Tessellation, trimesh.Trimesh or (F, 3, 3) array_like
        Bytes and files may be STL, STEP, OBJ, PLY, 3MF or GLB (detected from the bytes,
        the name and the media type: :func:`fixture_core.formats.detect_format`). A
        ``Trimesh`` is taken face by face in its current order.
    tolerances : Tolerances
    max_triangles : int, optional
        Refuse larger files before parsing them.
    linear_deflection : float, optional
        STEP only: the tessellation tolerance in the file's unit (default 0.001 times the
        part size).
    filename, media_type : str, optional
        Format hints for bytes.

    Returns
    -------
    Part
    """
    if isinstance(source, Part):
        return source
    read = None
    if isinstance(source, Tessellation):
        read = source
    elif isinstance(source, trimesh.Trimesh):
        triangles = np.asarray(source.vertices, dtype=np.float64)[np.asarray(source.faces)]
    elif isinstance(source, (bytes, bytearray, memoryview, str, os.PathLike)):
        read = read_mesh(source if isinstance(source, (str, os.PathLike)) else bytes(source),
                         filename=filename, media_type=media_type,
                         linear_deflection=linear_deflection, max_triangles=max_triangles)
    else:
        triangles = np.asarray(source, dtype=np.float64)
        if triangles.ndim != 3 or triangles.shape[1:] != (3, 3):
            raise InvalidMeshError(
                f"triangles must have shape (F, 3, 3), got {triangles.shape}",
                reason="not_stl",
            )
    if read is None:
        return part_from_triangles(triangles, tolerances)
    part = part_from_triangles(read.triangles, tolerances)
    notes = tuple(warning("units_assumed", n) for n in read.notes)
    info = read.info()
    return replace(part, format=info.pop("format"), units=info.pop("units"),
                   brep_face=read.brep_face, brep_faces=tuple(read.brep_faces),
                   source_info=info, warnings=part.warnings + notes)


def part_from_triangles(triangles: np.ndarray, tolerances: Tolerances = DEFAULT_TOLERANCES) -> Part:
    """Clean ``(F, 3, 3)`` triangles in file order into a :class:`Part`."""
    n_file = len(triangles)
    if n_file == 0:
        raise InvalidMeshError("the mesh has no triangles", reason="empty")
    flat = triangles.reshape(-1, 3)
    # The compiled passes where numba is loaded and the mesh is large (fixture_core.merge).
    kernels = compiled_kernels(n_file)
    finite, lo, hi = bounds(flat, kernels)
    if not finite:
        raise InvalidMeshError("the mesh has non-finite coordinates", reason="non_finite")
    size = float(np.linalg.norm(hi - lo))
    if not size > 0:
        raise InvalidMeshError(
            f"all {n_file} triangles collapse to one point", reason="degenerate"
        )
    warnings: list[FixtureWarning] = []

    # Merge vertices on a grid scaled to the part, so that mm and m files behave alike.
    first, inverse = merge_vertices(flat, lo, tolerances.merge(size), kernels)
    vertices = flat[first]
    faces = inverse.reshape(-1, 3)

    # Degenerate: repeated vertex index or zero area; duplicate: same vertex set as an earlier face.
    # Every per-face quantity below comes from one gather of the corners (fixture_core.corners).
    if kernels is not None:
        corners, area = Corners.compiled(vertices, faces, kernels)  # the same, one pass
    else:
        corners = Corners(vertices, faces)
        area = corners.area(corners.part_cross())
    repeated, duplicate = duplicates(faces, kernels)
    zero_area = area <= tolerances.area(size)
    degenerate = repeated | zero_area
    keep = ~repeated
    keep &= ~duplicate
    n_degenerate, n_duplicate = int(degenerate.sum()), int(duplicate.sum())
    if not (keep & ~zero_area).any():
        raise InvalidMeshError(
            f"all {n_file} triangles are degenerate (zero area)", reason="degenerate",
            triangles=n_file,
        )
    if n_degenerate:
        warnings.append(warning("degenerate_faces",
                                f"{n_degenerate} degenerate (zero-area) triangles dropped",
                                count=n_degenerate))
    if n_duplicate:
        warnings.append(warning("duplicate_faces", f"{n_duplicate} duplicate triangles dropped",
                                count=n_duplicate))

    # Zero-area faces with three distinct vertices may close a T-junction (cast_manifold.stl
    # is watertight only with them) or may be strays that open the surface: keep them only
    # when that is what makes the mesh watertight.
    lean = keep & ~zero_area
    all_lean = bool(lean.all())  # the usual file: no copy of the faces
    if not (lean != keep).any():
        edges = _Edges(faces if all_lean else faces[lean], kernels)
    else:
        # The surface with them first: when it is watertight, every edge has two faces, so
        # the surface without them is watertight exactly when no edge loses one of its two
        # (then it is preferred); one edge grouping instead of two in the usual case.
        with_zero = _Edges(faces[keep], kernels)
        if with_zero.watertight and with_zero.splits(zero_area[keep]):
            lean, edges = keep, with_zero
        else:
            edges = _Edges(faces[lean], kernels)
    keep = lean
    offerable = ~zero_area[keep]
    all_kept = bool(keep.all())
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces if all_kept else faces[keep],
                           process=False)
    if not all_kept:
        # (Every vertex is some file corner's, so with every face kept all are referenced.)
        mesh.remove_unreferenced_vertices()  # keeps the order: the edge groups stay valid
        corners = corners.subset(keep)  # the same corners, whatever the vertex numbering
    # The faces before the first flip, copied only when one happens (flips are rare).
    before = None
    # Flipping faces keeps the undirected edges, so watertightness is known before the
    # repair; trimesh's traversal runs only when some shared edge is not reversed.
    winding_ok = edges.consistent
    if not winding_ok:
        before = mesh.faces.copy()
        trimesh.repair.fix_winding(mesh)
        corners = None  # the corners of flipped faces are in another order
    watertight = edges.watertight
    mass = None
    if watertight:
        if corners is None:
            corners = Corners(mesh.vertices, mesh.faces)
        mass = corners.mass()  # mesh.mass_properties' volume and centre, to the bit
        if mass[0] < 0:
            before = mesh.faces.copy() if before is None else before
            mesh.invert()
            mass = corners = None
    else:
        # An open surface has no inside: orient it so most of it faces away from its centroid.
        centroid = mesh.triangles_center.mean(0)
        outward = np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles_center - centroid)
        if np.sum(outward * mesh.area_faces) < 0:
            before = mesh.faces.copy() if before is None else before
            mesh.invert()
            corners = None
        warnings.append(warning(
            "open_mesh",
            "the mesh is not watertight: the reference point is the area-weighted surface "
            "centroid, not the centre of mass, and inward normals are a best guess"
        ))
    # A global flip keeps every edge's count of forward copies (1 of 2 stays 1 of 2).
    open_faces = edges.open_faces() if winding_ok else None
    # Unflipped faces have the corners, hence the areas, computed above (to the bit).
    same = before is None or np.array_equal(before, mesh.faces)
    if corners is None and same:
        corners = Corners(mesh.vertices, mesh.faces)
    # The edges' vertex numbers are the mesh's when no face was dropped.
    graph = components = None
    mesh_faces = np.ascontiguousarray(mesh.faces, np.int64) if kernels is not None else None
    if mesh_faces is not None and writeable(mesh_faces):
        components = kernels.components(mesh_faces, len(mesh.vertices))
    elif all_kept:
        graph = edges.vertex_graph()
    face_map = face_map_of(keep)
    body_of, body_table = label_bodies(mesh.faces, mesh.vertices, face_map,
                                       open_faces=open_faces, corners=corners if same else None,
                                       area=area[keep] if same else None, all_used=True,
                                       graph=graph, components=components)
    inward = np.zeros(len(mesh.faces), bool)
    for b in body_table if len(body_table) > 1 else ():
        # (One body: the whole-mesh sign above already made it point outward.)
        if b["watertight"] and _signed_volume(mesh, body_of == b["index"]) < 0:
            # One closed body of several wound inward: flip it alone, so that every closed
            # body's normals point out of it (the whole-mesh volume cannot tell).
            inward |= body_of == b["index"]
    if inward.any():
        before = mesh.faces.copy() if before is None else before
        faces_now = mesh.faces.copy()
        faces_now[inward] = faces_now[inward][:, ::-1]
        mesh.faces = faces_now  # the table does not depend on the winding
        mass = corners = None
    changed = 0
    if before is not None:
        changed_rows = np.unique(np.flatnonzero(before != mesh.faces) // 3)
        flipped = np.any(np.sort(before[changed_rows], 1)
                         != np.sort(mesh.faces[changed_rows], 1), axis=1)
        assert not flipped.any(), "winding repair must not reorder faces"
        changed = len(changed_rows)
    winding_repaired = changed > 0
    if winding_repaired:
        what = "inconsistent" if not winding_ok else "inverted (pointing inward)"
        warnings.append(warning("winding_repaired", f"winding was {what}: {changed} triangles "
                                f"flipped", count=changed))
    bodies = int(body_of.max()) + 1
    if bodies > 1:
        warnings.append(warning("multiple_bodies", bodies_warning(bodies), bodies=bodies))
    if watertight:
        volume, com = mass if mass is not None else Corners(mesh.vertices, mesh.faces).mass()
        volume = float(volume)
    else:
        com = (mesh.triangles_center * mesh.area_faces[:, None]).sum(0) / mesh.area
        volume = None
    return Part(
        mesh=mesh,
        face_map=face_map,
        offerable=offerable,
        file_triangles=n_file,
        dropped_degenerate=n_degenerate,
        dropped_duplicate=n_duplicate,
        watertight=watertight,
        winding_repaired=winding_repaired,
        bodies=bodies,
        center_of_mass=com,
        volume=volume,
        size=size,
        warnings=tuple(warnings),
        body_of=body_of,
        body_table=tuple(body_table),
        edge_pairs=edges.edge_pairs(),
        corners=corners,
    )


def face_map_of(keep: np.ndarray) -> np.ndarray:
    """File triangle index of each kept face."""
    return np.flatnonzero(keep).astype(np.int64)


def _signed_volume(mesh: trimesh.Trimesh, sel: np.ndarray) -> float:
    tri = np.asarray(mesh.vertices)[mesh.faces[sel]]
    return float(np.einsum("ij,ij->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0)
