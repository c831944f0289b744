"""Canonical primitive dictionaries -> build123d shapes in world coordinates (lazy import).

Closed primitives become solids; open ones (cylinder or cone without caps, plane, rectangle,
disc) become faces, so the CAD surface is the surface the fit measured against.
"""
from __future__ import annotations

import numpy as np

from genfit.compiler.canonical import from_json
from genfit.compiler.sdf import LAYOUT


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


def part_shape(primitive: dict, plane_size: float = 2.0):
    """One part's build123d shape, placed in the cloud's coordinates."""
    import build123d as bd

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
