"""Units of the language and the command line: factors to SI and physical dimensions."""
from __future__ import annotations

import math

# dimension = (length exponent, angle exponent)
LENGTH = (1, 0)
ANGLE = (0, 1)
NONE = (0, 0)

UNITS: dict[str, tuple[float, tuple[int, int]]] = {
    "mm": (1e-3, LENGTH), "cm": (1e-2, LENGTH), "dm": (0.1, LENGTH), "m": (1.0, LENGTH),
    "km": (1e3, LENGTH), "deg": (math.pi / 180.0, ANGLE), "rad": (1.0, ANGLE),
}

TYPE_DIMS = {"real": NONE, "length": LENGTH, "angle": ANGLE, "int": NONE,
             "vec2": LENGTH, "vec3": LENGTH, "bool": NONE, "pose": LENGTH}
# a pose is (x, y, z, rx, ry, rz): position, then a rotation vector (axis times angle, rad)
TYPE_SIZE = {"real": 1, "length": 1, "angle": 1, "int": 1, "vec2": 2, "vec3": 3, "bool": 1, "pose": 6}


def dim_name(dim) -> str:
    if dim is None:
        return "a plain number"
    names = {NONE: "dimensionless", LENGTH: "a length", ANGLE: "an angle", (2, 0): "an area",
             (3, 0): "a volume"}
    return names.get(tuple(dim), f"length^{dim[0]} angle^{dim[1]}")


def parse_quantity(text: str) -> tuple[float, tuple[int, int] | None]:
    """'30deg' -> (0.5236, ANGLE); '0.4' -> (0.4, None). Raises ValueError on junk."""
    t = text.strip()
    for u in sorted(UNITS, key=len, reverse=True):
        if t.endswith(u) and not t[: -len(u)].strip().endswith("e"):
            num = t[: -len(u)].strip()
            if num:
                f, d = UNITS[u]
                return float(num) * f, d
    return float(t), None
