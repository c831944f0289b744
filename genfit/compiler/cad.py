"""Canonical primitive dictionaries -> build123d shapes in world coordinates (lazy import).

Closed primitives become solids; open ones (cylinder or cone without caps, plane, rectangle,
disc) become faces, so the CAD surface is the surface the fit measured against.
"""
from __future__ import annotations

import numpy as np

from genfit.compiler.canonical import from_json
from genfit.compiler.kinds import LAYOUT


def _local_shape(kind: str, v: dict, plane_size: float):
    import build123d as bd

    if kind in ("plane", "rectangle"):
        sx, sy = (plane_size, plane_size) if kind == "plane" else (v["sx"], v["sy"])
        return bd.Face.make_rect(sx, sy)
    if kind == "disc":
        return bd.Face(bd.Wire([bd.Edge.make_circle(v["radius"])]))
    if kind == "box":
        return bd.Solid.make_box(v["sx"], v["sy"], v["sz"]).moved(
            bd.Location((-v["sx"] / 2, -v["sy"] / 2, -v["sz"] / 2)))
    if kind in ("cylinder", "cone"):
        r0, h = v["radius"], v["height"]
        r1 = v.get("top", r0)
        solid = bd.Solid.make_cylinder(r0, h) if kind == "cylinder" else bd.Solid.make_cone(r0, max(r1, 0.0), h)
        if v["caps"] > 0.5:
            return solid
        want = bd.GeomType.CYLINDER if kind == "cylinder" else bd.GeomType.CONE
        side = [f for f in solid.faces() if f.geom_type == want]
        return side[0] if len(side) == 1 else bd.Shell(side)
    if kind == "sphere":
        return bd.Solid.make_sphere(v["radius"])
    if kind == "torus":
        return bd.Solid.make_torus(v["major"], v["minor"])
    raise KeyError(kind)


def bspline_face(primitive: dict):
    """A B-spline patch as an OCCT B-spline face (Geom_BSplineSurface), in world coordinates:
    the exact surface the fit measured against, not a tessellation."""
    import build123d as bd
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace
    from OCP.Geom import Geom_BSplineSurface
    from OCP.collections import Array1_double, Array1_int, Array2_gp_Pnt  # OCP 8's NCollection arrays
    from OCP.gp import gp_Pnt

    net = np.asarray(primitive["control_points"], float)
    nu, nv = net.shape[:2]
    poles = Array2_gp_Pnt(1, nu, 1, nv)
    for i in range(nu):
        for j in range(nv):
            poles.SetValue(i + 1, j + 1, gp_Pnt(*(float(c) for c in net[i, j])))

    def knots_mults(kn):
        vals, mults = np.unique(np.round(np.asarray(kn, float), 12), return_counts=True)
        k, m = Array1_double(1, len(vals)), Array1_int(1, len(vals))
        for i, (a, b) in enumerate(zip(vals, mults)):
            k.SetValue(i + 1, float(a))
            m.SetValue(i + 1, int(b))
        return k, m

    uk, um = knots_mults(primitive["uknots"])
    vk, vm = knots_mults(primitive["vknots"])
    surf = Geom_BSplineSurface(poles, uk, vk, um, vm, int(primitive["udegree"]), int(primitive["vdegree"]))
    return bd.Face(BRepBuilderAPI_MakeFace(surf, 1e-9).Face())


def mesh_shell(primitive: dict):
    """A rigid mesh template as a sewn shell of planar triangular faces, placed where it was fitted
    (a solid when the mesh is closed)."""
    import build123d as bd
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakePolygon, BRepBuilderAPI_MakeFace, BRepBuilderAPI_Sewing
    from OCP.gp import gp_Pnt

    from genfit.compiler import mesh
    kind, R, t, _ = from_json(primitive)
    md = mesh.get(kind)
    world = md.vertices @ R.T + t
    sew = BRepBuilderAPI_Sewing(1e-9 + 1e-7 * md.diag)
    for f in md.faces:
        a, b, c = (gp_Pnt(*(float(x) for x in world[i])) for i in f)
        poly = BRepBuilderAPI_MakePolygon(a, b, c, True)
        if poly.IsDone():
            face = BRepBuilderAPI_MakeFace(poly.Wire(), True)
            if face.IsDone():
                sew.Add(face.Face())
    sew.Perform()
    return bd.Shape.cast(sew.SewedShape())


def part_shape(primitive: dict, plane_size: float = 2.0):
    """One part's build123d shape, placed in the cloud's coordinates."""
    import build123d as bd

    if primitive.get("type") == "bspline":
        return bspline_face(primitive)
    if primitive.get("type") == "mesh":
        return mesh_shell(primitive)
    kind, R, t, p = from_json(primitive)
    v = dict(zip(LAYOUT[kind], np.asarray(p, float).tolist()))
    shape = _local_shape(kind, v, plane_size)
    frame = bd.Plane(origin=tuple(t), x_dir=tuple(R[:, 0]), z_dir=tuple(R[:, 2]))
    return shape.moved(bd.Location(frame))


def build_cad(parts: list[dict], plane_size: float = 2.0):
    """Resolved parts (label, class, primitive) -> labelled build123d shapes."""
    out = []
    for q in parts:
        s = part_shape(q["primitive"], plane_size)
        s.label = q["label"]
        out.append(s)
    return out
