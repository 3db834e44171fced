"""Bodies of a file: its connected components, and which of them a solve works on.

A file may hold several bodies (a bracket and a separate cube). Fixturing them "as one rigid
part" gives a fixture that holds neither unless they really are one rigid assembly, so a
solve refuses such a file unless the caller says what it means:

- ``body=i`` solves body ``i`` alone. Faces stay in file order; the other bodies' faces are
  forbidden (no contact, no region on them), and the wrenches are taken about the chosen
  body's own centre of mass, with the torque scale measured on its own candidates.
- ``bodies="rigid"`` keeps every body, as one rigid assembly (the behaviour before bodies
  were told apart).

Two faces belong to the same body when they share a vertex (after the grid merge of
:mod:`fixture_core.part`), which is how ``trimesh.Trimesh.body_count`` counts too. Bodies are
numbered largest first: by enclosed volume when every body is closed (watertight), otherwise
by surface area for all of them (an open body has no volume to compare); ties keep file
order (the body with the smaller first face index comes first).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .corners import Corners
from .errors import InvalidParameterError, MultipleBodiesError
from .keys import unique_rows

if TYPE_CHECKING:  # pragma: no cover
    from .part import Part

__all__ = ["BODY_MODES", "MAX_LISTED_BODIES", "BodyChoice", "bodies_warning", "label_bodies",
           "multiple_bodies_error", "select_body"]

#: ``bodies`` parameter: ``"one"`` (refuse several bodies unless ``body`` picks one) or
#: ``"rigid"`` (all bodies as one rigid assembly).
BODY_MODES = ("one", "rigid")
#: Bodies described in a summary or an error (a triangle soup may have thousands); the
#: ``body`` index may still name any of them.
MAX_LISTED_BODIES = 100


def label_bodies(faces: np.ndarray, vertices: np.ndarray, face_map: np.ndarray,
                 open_faces: np.ndarray | None = None, corners: Corners | None = None,
                 area: np.ndarray | None = None, all_used: bool = False, graph=None,
                 components: tuple | None = None):
    """Connected components of a mesh, numbered largest first.

    Parameters
    ----------
    faces : (F, 3) int64
        Mesh faces (vertex indices), consistently wound within each body.
    vertices : (V, 3) float64
    face_map : (F,) int64
        File triangle index of each face.
    open_faces : (F,) float64, optional
        1 where a face has an edge not shared by exactly one opposite face, if the caller
        has it already (see ``_open_faces``).
    corners : Corners, optional
        The corners of ``faces`` (:class:`fixture_core.corners.Corners`), if the caller has
        them already.
    area : (F,) float64, optional
        ``0.5 |(b - a) x (c - a)|`` of each face, if the caller has it already.
    all_used : bool
        Every vertex is a corner of some face (a loaded part's mesh), so one body's box
        is that of the vertices.
    graph : scipy.sparse.csr_array, (V, V), optional
        A graph on the vertices with the same connected components as the faces' edges
        (:meth:`fixture_core.edges.EdgeGroups.vertex_graph`), if the caller has one.
    components : (int, (F,) int64), optional
        The number of connected components and each face's, in any numbering, if the caller
        has them (the compiled passes of :mod:`fixture_core.merge`): the bodies' numbering and
        table depend only on which faces are grouped together.

    Returns
    -------
    labels : (F,) int64
        Body index of each face (0 is the largest).
    table : list of dict
        One entry per body, in index order: ``index``, ``triangles``, ``faces``
        (``first``/``last`` file index, ``count``, ``contiguous``), ``watertight``,
        ``volume`` (None when open), ``area``, ``bounding_box`` and ``center_of_mass``
        (of the solid when watertight, else the area-weighted surface centroid).
    """
    V = len(vertices)
    faces = np.asarray(faces)
    if components is None:
        raw = _components(faces, V, graph)
    else:
        raw = components[1]  # (all 0 for one component)
    n = int(raw.max()) + 1

    if corners is None:
        corners = Corners(vertices, faces)
    if area is None:
        area = corners.area(corners.part_cross())
    # Signed volume of the tetrahedron (origin, face): sums to a closed body's volume.
    six_vol = corners.six_volumes()
    if open_faces is None:
        open_faces = _open_faces(faces)
    watertight = np.bincount(raw, open_faces, n) == 0
    body_area = np.bincount(raw, area, n)
    body_vol = np.bincount(raw, six_vol, n) / 6.0
    if n == 1:
        first = np.array([face_map.min()])
    else:
        first = np.full(n, np.iinfo(np.int64).max)
        np.minimum.at(first, raw, face_map)
    # (F, 3, 3) triangles only for several bodies (their boxes and centres, body by body).
    tri = vertices[faces] if n > 1 else None
    size = np.abs(body_vol) if watertight.all() else body_area
    order = np.lexsort((first, -size))  # largest first, then file order
    rank = np.empty(n, np.int64)
    rank[order] = np.arange(n)
    labels = rank[raw]

    table = []
    for b in range(min(n, MAX_LISTED_BODIES)):
        r = order[b]
        sel = raw == r if n > 1 else slice(None)  # one body: views, not copies
        fm = face_map[sel]
        if n > 1:
            pts = tri[sel].reshape(-1, 3)
        else:
            # The corners of every face are the vertices they use (minima and maxima are
            # exact, so the box is the same without the 3F-row strided scans).
            if all_used:
                pts = vertices
            else:
                used = np.zeros(V, bool)
                used[faces.ravel()] = True
                pts = vertices if used.all() else vertices[used]
        if watertight[r] and body_vol[r] != 0:
            # Centroid of the signed tetrahedra (origin, face): the solid's centre of mass.
            if n == 1:
                com = corners.solid_centroid(six_vol)  # the expression below, to the bit
            else:
                com = ((six_vol[sel, None] * tri[sel].sum(1)).sum(0)
                       / (4.0 * six_vol[sel].sum()))
        elif n == 1:
            com = (area[:, None] * vertices[faces].mean(1)).sum(0) / max(body_area[r], 1e-300)
        else:
            com = (area[sel, None] * tri[sel].mean(1)).sum(0) / max(body_area[r], 1e-300)
        table.append({
            "index": b,
            "triangles": int(len(fm)),
            "faces": {"first": int(fm.min()), "last": int(fm.max()), "count": int(len(fm)),
                      "contiguous": bool(fm.max() - fm.min() + 1 == len(fm))},
            "watertight": bool(watertight[r]),
            "volume": float(abs(body_vol[r])) if watertight[r] else None,
            "area": float(body_area[r]),
            "bounding_box": {"min": [float(pts[:, j].min()) for j in range(3)],
                             "max": [float(pts[:, j].max()) for j in range(3)]},
            "center_of_mass": [float(x) for x in com],
        })
    return labels.astype(np.int64), table


def _components(faces: np.ndarray, n_vertices: int, graph=None) -> np.ndarray:
    """(F,) int64: each face's connected component (0 .. components - 1).

    Faces sharing a vertex are connected, so the components are those of the vertex graph
    whose edges are each face's two edges (a, b) and (b, c): V nodes and 2F edges, a
    smaller graph than faces and vertices as one bipartite graph (F + V nodes, 3F edges).
    The numbering only groups faces: bodies are ordered afterwards by size and first face.
    """
    F = len(faces)
    if F == 0:
        return np.zeros(0, np.int64)
    if graph is None:
        tail = np.concatenate([faces[:, 0], faces[:, 1]])
        head = np.concatenate([faces[:, 1], faces[:, 2]])
        graph = coo_matrix((np.ones(2 * F, np.int8), (tail, head)), shape=(n_vertices,) * 2)
    count, comp = connected_components(graph, directed=True, connection="weak")
    if count == 1:
        return np.zeros(F, np.int64)
    _, raw = np.unique(comp[faces[:, 0]], return_inverse=True)
    return raw.astype(np.int64)


def bodies_warning(count: int) -> str:
    """The load warning of a file with several bodies (a solve replaces it by its choice)."""
    return (f"the mesh has {count} disconnected bodies: a solve needs body=<index> (0 is the "
            f"largest) or bodies='rigid' (one rigid assembly)")


def _open_faces(faces: np.ndarray) -> np.ndarray:
    """(F,) float: 1 where a face has an edge not shared by exactly one opposite face."""
    directed = faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2)
    key = np.sort(directed, axis=1)
    _, inverse, counts = unique_rows(key)
    forward = np.bincount(inverse, directed[:, 0] < directed[:, 1], len(counts))
    bad = (counts != 2) | (forward != 1)
    return bad[inverse].reshape(-1, 3).any(axis=1).astype(np.float64)


def describe(table: list, count: int, limit: int = 10) -> list[str]:
    """One line per body for a message: triangles, volume or area, box, file faces."""
    parts = []
    for b in table[:limit]:
        size = (f"volume {b['volume']:.6g}" if b["volume"] is not None
                else f"open, area {b['area']:.6g}")
        f = b["faces"]
        faces = (f"faces {f['first']}..{f['last']}" if f["contiguous"]
                 else f"{f['count']} faces in {f['first']}..{f['last']}")
        box = b["bounding_box"]
        parts.append(f"body {b['index']}: {b['triangles']} triangles, {size}, box "
                     f"{_vec(box['min'])}..{_vec(box['max'])}, {faces}")
    if count > min(limit, len(table)):
        parts.append(f"and {count - min(limit, len(table))} more")
    return parts


def _vec(v) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"


def multiple_bodies_error(table: list, count: int) -> MultipleBodiesError:
    """The refusal of a file with ``count`` > 1 bodies, listing them (``table[:100]``)."""
    headline = (f"the file holds {count} bodies (connected components), which cannot be "
                f"held as one part unless they are one rigid assembly: choose one with "
                f"body=<index> (0 is the largest) or pass bodies='rigid'")
    lines = describe(table, count)
    err = MultipleBodiesError("; ".join([headline, *lines]), count=int(count),
                              bodies=list(table))
    err.lines = [headline, *lines]  # for a terminal: one body a line
    return err


@dataclass(frozen=True)
class BodyChoice:
    """The body a solve works on.

    Attributes
    ----------
    index : int
    count : int
        Bodies in the file.
    keep : (file_triangles,) bool
        File triangles of the chosen body (the others are forbidden).
    center_of_mass : (3,) float64
    watertight : bool
    info : dict
        The body's entry of :func:`label_bodies`'s table.
    """

    index: int
    count: int
    keep: np.ndarray
    center_of_mass: np.ndarray
    watertight: bool
    info: dict


def select_body(part: Part, body: int | None, bodies: str) -> BodyChoice | None:
    """Apply the ``body`` / ``bodies`` parameters to a part.

    Returns
    -------
    BodyChoice or None
        None when the whole file is solved (one body, or ``bodies="rigid"``).

    Raises
    ------
    MultipleBodiesError
        Several bodies, and neither ``body`` nor ``bodies="rigid"``.
    InvalidParameterError
        ``body`` out of range.
    """
    if bodies == "rigid":
        return None
    if body is None:
        if part.bodies > 1:
            raise multiple_bodies_error(part.body_table, part.bodies)
        return None
    if body >= part.bodies:
        raise InvalidParameterError(
            f"body must be in [0, {part.bodies - 1}]: the file holds {part.bodies} "
            f"bod{'y' if part.bodies == 1 else 'ies'}, got {body}",
            parameter="body", bodies=list(part.body_table),
        )
    if part.bodies == 1:
        return None
    sel = part.body_of == body
    keep = np.zeros(part.file_triangles, bool)
    keep[part.face_map[sel]] = True
    info = _entry(part, body)
    return BodyChoice(int(body), int(part.bodies), keep, np.asarray(info["center_of_mass"]),
                      bool(info["watertight"]), info)


def _entry(part: Part, body: int) -> dict:
    if body < len(part.body_table):
        return part.body_table[body]
    # Beyond the listed ones: describe it the same way on its own.
    sel = part.body_of == body
    _, table = label_bodies(part.mesh.faces[sel], np.asarray(part.mesh.vertices),
                            part.face_map[sel])
    return {**table[0], "index": int(body)}
