"""Signatures of the language's built-in shapes, transforms and functions.

Argument types: "len" (a length), "angle", "real", "point" (vec3 length), "size2"/"size3"
(vec2/vec3 lengths), "dir" (a vec3 of any dimension, normalised where used), "bool", "file" (a
string: a path relative to the model's .gm file).
Defaults are SI values; REQUIRED marks an argument without one.
"""
from __future__ import annotations

REQUIRED = object()

ZERO3 = (0.0, 0.0, 0.0)
PLUS_X, PLUS_Z = (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)

# primitive name -> ordered (argument, type, default)
PRIMITIVES: dict[str, tuple[tuple[str, str, object], ...]] = {
    "plane": (("point", "point", ZERO3), ("normal", "dir", PLUS_Z)),
    "rectangle": (("center", "point", ZERO3), ("size", "size2", REQUIRED),
                  ("normal", "dir", PLUS_Z), ("xdir", "dir", PLUS_X)),
    "disc": (("center", "point", ZERO3), ("radius", "len", REQUIRED), ("normal", "dir", PLUS_Z)),
    "box": (("center", "point", ZERO3), ("size", "size3", REQUIRED),
            ("normal", "dir", PLUS_Z), ("xdir", "dir", PLUS_X)),
    "cylinder": (("base", "point", ZERO3), ("axis", "dir", PLUS_Z), ("radius", "len", REQUIRED),
                 ("height", "len", REQUIRED), ("caps", "bool", True)),
    "cone": (("base", "point", ZERO3), ("axis", "dir", PLUS_Z), ("radius", "len", REQUIRED),
             ("top", "len", 0.0), ("height", "len", REQUIRED), ("caps", "bool", True)),
    "sphere": (("center", "point", ZERO3), ("radius", "len", REQUIRED)),
    "torus": (("center", "point", ZERO3), ("axis", "dir", PLUS_Z), ("major", "len", REQUIRED),
              ("minor", "len", REQUIRED)),
    # tensor-product B-spline patch on clamped uniform knots; net: rows (u) of points (v)
    "bspline": (("net", "net", REQUIRED), ("udegree", "int", 3), ("vdegree", "int", 3)),
    # a rigid triangle mesh from a file (STL/OBJ/PLY/OFF), its coordinates in `unit`s
    "mesh": (("file", "file", REQUIRED), ("unit", "len", 1e-3)),
}

TRANSFORMS: dict[str, tuple[tuple[str, str, object], ...]] = {
    "translate": (("by", "point", REQUIRED),),
    "rotate": (("angle", "angle", REQUIRED), ("axis", "dir", PLUS_Z)),
    "pose": (("at", "point", ZERO3), ("yaw", "angle", 0.0), ("pitch", "angle", 0.0),
             ("roll", "angle", 0.0)),
}

# functions over values; their typing rules live in check.py
FUNCTIONS = {"sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sqrt", "abs", "min", "max",
             "lerp", "vec2", "vec3", "norm", "dot", "cross", "normalize", "floor", "round",
             "clamp", "union"}

# names every model sees unless it defines its own
CONSTANTS = {"x": "dir", "y": "dir", "z": "dir", "pi": "real"}

SCAN_ATTRS = {
    "xy": ("box", 2), "box": ("box", 3), "x": ("box", 1), "y": ("box", 1), "z": ("box", 1),
    "xmin": ("len", 1), "xmax": ("len", 1), "ymin": ("len", 1), "ymax": ("len", 1),
    "zmin": ("len", 1), "zmax": ("len", 1), "diag": ("len", 1), "center": ("point", 3),
    "size": ("size3", 3),
}


def signature(name: str):
    return PRIMITIVES.get(name) or TRANSFORMS.get(name)
