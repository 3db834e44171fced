"""STEP files written by the tests: planar-faced solids as AP214 text (no shared files needed).

:func:`polyhedron_step` writes solids given as vertices and outward, counter-clockwise
polygon faces, each polygon one planar B-rep face (``ADVANCED_FACE`` on a ``PLANE``, edges on
``LINE``\\ s, shared edges used once in each direction). :func:`lblock` is the L-shaped prism
the tests fixture; its B-rep faces are numbered as listed here, which is also the order Open
CASCADE reads them in.
"""

from __future__ import annotations

import numpy as np

__all__ = ["LBLOCK_FACES", "lblock", "lblock_step", "polyhedron_step"]

_UNITS = {
    "mm": "#10=(LENGTH_UNIT()NAMED_UNIT(*)SI_UNIT(.MILLI.,.METRE.));",
    "m": "#10=(LENGTH_UNIT()NAMED_UNIT(*)SI_UNIT($,.METRE.));",
    "in": "#10=(CONVERSION_BASED_UNIT('INCH',#15)LENGTH_UNIT()NAMED_UNIT(#17));\n"
          "#15=LENGTH_MEASURE_WITH_UNIT(LENGTH_MEASURE(25.4),#16);\n"
          "#16=(LENGTH_UNIT()NAMED_UNIT(*)SI_UNIT(.MILLI.,.METRE.));\n"
          "#17=DIMENSIONAL_EXPONENTS(1.,0.,0.,0.,0.,0.,0.);",
}


def _f(x: float) -> str:
    text = repr(float(x))
    return text if "e" in text or "." in text else text + "."


class _Writer:
    def __init__(self, start: int = 100):
        self.n = start
        self.lines: list[str] = []

    def add(self, text: str) -> str:
        self.n += 1
        self.lines.append(f"#{self.n}={text};")
        return f"#{self.n}"

    def point(self, p) -> str:
        return self.add(f"CARTESIAN_POINT('',({','.join(_f(v) for v in p)}))")

    def direction(self, d) -> str:
        d = np.asarray(d, float) / np.linalg.norm(d)
        return self.add(f"DIRECTION('',({','.join(_f(v) for v in d)}))")


def polyhedron_step(solids, units: str = "mm", name: str = "part") -> bytes:
    """AP214 STEP text of planar-faced solids.

    Parameters
    ----------
    solids : list of (vertices (V, 3), faces list of vertex-index lists)
        Each polygon counter-clockwise seen from outside the solid.
    units : str
        ``mm``, ``m`` or ``in`` (a conversion-based unit).
    """
    w = _Writer()
    items = []
    for vertices, faces in solids:
        vertices = np.asarray(vertices, float)
        vp = [w.add(f"VERTEX_POINT('',{w.point(v)})") for v in vertices]
        edges: dict[tuple[int, int], str] = {}
        face_refs = []
        for poly in faces:
            oriented = []
            for a, b in zip(poly, poly[1:] + poly[:1], strict=True):
                key = (min(a, b), max(a, b))
                if key not in edges:
                    p, q = vertices[key[0]], vertices[key[1]]
                    vec = w.add(f"VECTOR('',{w.direction(q - p)},{_f(np.linalg.norm(q - p))})")
                    line = w.add(f"LINE('',{w.point(p)},{vec})")
                    edges[key] = w.add(f"EDGE_CURVE('',{vp[key[0]]},{vp[key[1]]},{line},.T.)")
                sense = ".T." if (a, b) == key else ".F."
                oriented.append(w.add(f"ORIENTED_EDGE('',*,*,{edges[key]},{sense})"))
            loop = w.add(f"EDGE_LOOP('',({','.join(oriented)}))")
            bound = w.add(f"FACE_OUTER_BOUND('',{loop},.T.)")
            pts = vertices[poly]
            normal = np.sum([np.cross(pts[i], pts[(i + 1) % len(pts)])
                             for i in range(len(pts))], axis=0)
            ref = pts[1] - pts[0]
            axis = w.add(f"AXIS2_PLACEMENT_3D('',{w.point(pts[0])},{w.direction(normal)},"
                         f"{w.direction(ref)})")
            plane = w.add(f"PLANE('',{axis})")
            face_refs.append(w.add(f"ADVANCED_FACE('',({bound}),{plane},.T.)"))
        shell = w.add(f"CLOSED_SHELL('',({','.join(face_refs)}))")
        items.append(w.add(f"MANIFOLD_SOLID_BREP('{name}',{shell})"))
    origin = w.add(f"AXIS2_PLACEMENT_3D('',{w.point((0, 0, 0))},{w.direction((0, 0, 1))},"
                   f"{w.direction((1, 0, 0))})")
    rep = w.add(f"ADVANCED_BREP_SHAPE_REPRESENTATION('{name}',({','.join(items + [origin])}),#14)")
    head = [
        "ISO-10303-21;", "HEADER;", "FILE_DESCRIPTION(('fixture-service test part'),'2;1');",
        f"FILE_NAME('{name}.step','2026-01-01T00:00:00',('tests'),('fixture-service'),"
        "'tests/step_files.py','tests','');",
        "FILE_SCHEMA(('AUTOMOTIVE_DESIGN { 1 0 10303 214 1 1 1 1 }'));", "ENDSEC;", "DATA;",
        "#1=APPLICATION_CONTEXT('automotive design');",
        "#2=APPLICATION_PROTOCOL_DEFINITION('international standard','automotive_design',"
        "2000,#1);",
        "#3=PRODUCT_CONTEXT('',#1,'mechanical');",
        f"#4=PRODUCT('{name}','{name}','',(#3));",
        "#5=PRODUCT_DEFINITION_FORMATION('','',#4);",
        "#6=PRODUCT_DEFINITION_CONTEXT('part definition',#1,'design');",
        "#7=PRODUCT_DEFINITION('design','',#5,#6);",
        "#8=PRODUCT_DEFINITION_SHAPE('','',#7);",
        f"#9=SHAPE_DEFINITION_REPRESENTATION(#8,{rep});",
        _UNITS[units],
        "#11=(NAMED_UNIT(*)PLANE_ANGLE_UNIT()SI_UNIT($,.RADIAN.));",
        "#12=(NAMED_UNIT(*)SI_UNIT($,.STERADIAN.)SOLID_ANGLE_UNIT());",
        "#13=UNCERTAINTY_MEASURE_WITH_UNIT(LENGTH_MEASURE(1.E-07),#10,"
        "'distance_accuracy_value','confusion accuracy');",
        "#14=(GEOMETRIC_REPRESENTATION_CONTEXT(3)GLOBAL_UNCERTAINTY_ASSIGNED_CONTEXT((#13))"
        "GLOBAL_UNIT_ASSIGNED_CONTEXT((#10,#11,#12))REPRESENTATION_CONTEXT('',''));",
    ]
    return ("\n".join(head + w.lines + ["ENDSEC;", "END-ISO-10303-21;", ""])).encode()


#: The L-block's B-rep faces in order: their outward normals.
LBLOCK_FACES = ("-z", "+z", "-y", "+x (foot)", "+y (step)", "+x (leg)", "+y (top)", "-x")


def lblock(size: float = 1.0, offset=(0.0, 0.0, 0.0)):
    """An L-shaped prism (vertices, faces): a 60 x 40 foot with a 20 wide, 50 tall leg,
    extruded 30 along z, times ``size``; its 8 planar faces as in :data:`LBLOCK_FACES`."""
    outline = np.array([(0, 0), (60, 0), (60, 15), (20, 15), (20, 50), (0, 50)], float)
    n = len(outline)
    bottom = np.column_stack([outline, np.zeros(n)])
    top = np.column_stack([outline, np.full(n, 30.0)])
    vertices = np.vstack([bottom, top]) * size + np.asarray(offset, float)
    faces = [list(range(n))[::-1], list(range(n, 2 * n))]
    faces += [[i, (i + 1) % n, n + (i + 1) % n, n + i] for i in range(n)]
    return vertices, faces


def lblock_step(units: str = "mm", size: float = 1.0, bodies: int = 1) -> bytes:
    """The L-block as STEP (``bodies`` > 1: that many copies side by side, one file)."""
    solids = [lblock(size, (100.0 * size * i, 0.0, 0.0)) for i in range(bodies)]
    return polyhedron_step(solids, units, name="lblock")
