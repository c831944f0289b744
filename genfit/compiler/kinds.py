"""The primitives' kinds, without jax: each kind's packed parameters (LAYOUT), and B-spline patch
kinds, whose string `bspline[du,dv,nu,nv]` carries a patch's static structure, with their knots
(compiler.sdf and compiler.bspline evaluate them). The exporters read kinds, layouts and knots
alone, and their process need not import jax for them (~0.8 s)."""
from __future__ import annotations

import re

import numpy as np

LAYOUT = {
    "plane": (), "rectangle": ("sx", "sy"), "disc": ("radius",), "box": ("sx", "sy", "sz"),
    "cylinder": ("radius", "height", "caps"), "cone": ("radius", "top", "height", "caps"),
    "sphere": ("radius",), "torus": ("major", "minor"),
}

_KIND = re.compile(r"^bspline\[(\d+),(\d+),(\d+),(\d+)\]$")


def kind_name(du: int, dv: int, nu: int, nv: int) -> str:
    return f"bspline[{du},{dv},{nu},{nv}]"


def parse_kind(kind: str) -> tuple[int, int, int, int] | None:
    m = _KIND.match(kind)
    return tuple(int(g) for g in m.groups()) if m else None


def is_bspline(kind: str) -> bool:
    return kind.startswith("bspline[")


def knots(n: int, d: int) -> np.ndarray:
    """Clamped uniform knot vector of n control points and degree d on [0, 1]."""
    inner = np.arange(1, n - d) / (n - d)
    return np.concatenate([np.zeros(d + 1), inner, np.ones(d + 1)])
