"""Resolved parts <-> canonical primitive dictionaries (result.json's `primitive`), numpy only.

All values are SI and in the cloud's own coordinates. The same dictionaries drive CAD export.
"""
from __future__ import annotations

import math

import numpy as np

from genfit.compiler import mesh
from genfit.compiler.kinds import LAYOUT, is_bspline, kind_name, knots, parse_kind


def _l(v) -> list[float]:
    return [float(x) for x in np.asarray(v, float).reshape(-1)]


def to_json(kind: str, R, t, p) -> dict:
    R, t, p = np.asarray(R, float), np.asarray(t, float), np.asarray(p, float)
    if is_bspline(kind):
        du, dv, nu, nv = parse_kind(kind)
        net = p.reshape(nu, nv, 3) @ R.T + t
        return {"type": "bspline", "udegree": du, "vdegree": dv, "uknots": _l(knots(nu, du)),
                "vknots": _l(knots(nv, dv)), "control_points": [[_l(pt) for pt in row] for row in net]}
    if mesh.is_mesh(kind):
        md = mesh.get(kind)  # the file's own coordinates (x unit) placed by rotation, translation
        return {"type": "mesh", "file": md.path, "sha256": md.sha256, "unit": md.unit,
                "rotation": [_l(row) for row in R], "translation": _l(t - R @ md.center),
                "triangles": int(len(md.faces)), "area": md.area}
    x, z = R[:, 0], R[:, 2]
    v = dict(zip(LAYOUT[kind], p.tolist()))
    if kind == "plane":
        return {"type": "plane", "point": _l(t), "normal": _l(z)}
    if kind == "rectangle":
        return {"type": "rectangle", "center": _l(t), "normal": _l(z), "xdir": _l(x),
                "size": [v["sx"], v["sy"]]}
    if kind == "disc":
        return {"type": "disc", "center": _l(t), "normal": _l(z), "radius": v["radius"]}
    if kind == "box":
        return {"type": "box", "center": _l(t), "size": [v["sx"], v["sy"], v["sz"]],
                "rotation": [_l(row) for row in R]}
    if kind == "cylinder":
        return {"type": "cylinder", "base": _l(t), "axis": _l(z), "radius": v["radius"],
                "height": v["height"], "caps": bool(v["caps"] > 0.5)}
    if kind == "cone":
        r0, r1, h = v["radius"], v["top"], v["height"]
        slope = (r0 - r1) / h if h > 0 else 0.0
        apex = t + z * (r0 / slope) if slope > 0 else None
        return {"type": "cone", "base": _l(t), "axis": _l(z), "radius": r0, "top_radius": r1,
                "height": h, "half_angle": math.atan2(r0 - r1, h) if h > 0 else 0.0,
                "apex": _l(apex) if apex is not None else None, "caps": bool(v["caps"] > 0.5)}
    if kind == "sphere":
        return {"type": "sphere", "center": _l(t), "radius": v["radius"]}
    if kind == "torus":
        return {"type": "torus", "center": _l(t), "axis": _l(z), "major_radius": v["major"],
                "minor_radius": v["minor"]}
    raise KeyError(kind)


EPS = 1e-24  # a zero vector normalises to zero, as compiler.frames' JAX frames do


def normalized(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.sqrt(max(float(v @ v), EPS))


def frame_from_z(z) -> np.ndarray:
    """compiler.frames.frame_from_z in numpy (columns: the local x, y, z axes)."""
    z = normalized(z)
    return frame_zx(z, np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0]))


def frame_zx(z, x) -> np.ndarray:
    """compiler.frames.frame_zx in numpy."""
    z = normalized(z)
    x = np.asarray(x, float)
    x = normalized(x - (x @ z) * z)
    return np.stack([x, np.cross(z, x), z], axis=1)


def from_json(d: dict) -> tuple[str, np.ndarray, np.ndarray, np.ndarray]:
    """Canonical dictionary -> (kind, R, t, packed parameters)."""
    k = d["type"]
    if k == "bspline":
        net = np.asarray(d["control_points"], float)
        if net.ndim != 3 or net.shape[2] != 3 or min(net.shape[:2]) < 2:
            raise ValueError(f"control_points must be rows of 3-d points, not shape {net.shape}")
        nu, nv = net.shape[:2]
        du, dv = int(d["udegree"]), int(d["vdegree"])
        for n, deg, key in ((nu, du, "uknots"), (nv, dv, "vknots")):
            if not 1 <= deg < n or (key in d and not np.allclose(d[key], knots(n, deg))):
                raise ValueError(f"only clamped uniform knots of degree 1 .. {n - 1} are supported ({key})")
        t = net.reshape(-1, 3).mean(0)
        return kind_name(du, dv, nu, nv), np.eye(3), t, (net - t).reshape(-1)
    if k == "mesh":
        kind = mesh.load(d["file"], float(d["unit"]))
        md = mesh.get(kind)
        if d.get("sha256") and md.sha256 != d["sha256"]:
            raise ValueError(f"{d['file']} has changed since the fit (sha256 differs)")
        R = np.asarray(d["rotation"], float)
        return kind, R, np.asarray(d["translation"], float) + R @ md.center, np.zeros(0)
    if k == "plane":
        return k, frame_from_z(d["normal"]), np.asarray(d["point"], float), np.zeros(0)
    if k == "rectangle":
        return k, frame_zx(d["normal"], d["xdir"]), np.asarray(d["center"], float), np.asarray(d["size"], float)
    if k == "disc":
        return k, frame_from_z(d["normal"]), np.asarray(d["center"], float), np.array([d["radius"]])
    if k == "box":
        return k, np.asarray(d["rotation"], float), np.asarray(d["center"], float), np.asarray(d["size"], float)
    if k == "cylinder":
        return k, frame_from_z(d["axis"]), np.asarray(d["base"], float), \
            np.array([d["radius"], d["height"], float(d.get("caps", True))])
    if k == "cone":
        return k, frame_from_z(d["axis"]), np.asarray(d["base"], float), \
            np.array([d["radius"], d["top_radius"], d["height"], float(d.get("caps", True))])
    if k == "sphere":
        return k, np.eye(3), np.asarray(d["center"], float), np.array([d["radius"]])
    if k == "torus":
        return k, frame_from_z(d["axis"]), np.asarray(d["center"], float), \
            np.array([d["major_radius"], d["minor_radius"]])
    raise KeyError(k)
