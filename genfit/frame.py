"""`genfit fit --up auto|X,Y,Z`: level a scan whose vertical is not +z before fitting, and map
the fitted geometry back to the scan's own frame.

Handheld, RGB-D and SfM clouds arrive in camera frames, while models such as column_row or
stairway say "vertical". The cloud is rotated about its box centre c by the smallest rotation R
that takes `up` to +z (x' = R (x - c) + c), the model is fitted there, and every part's
primitive is mapped back (x = R^T (x' - c) + c), so result.json's `primitive`s, the CAD files and
the deviation are in the input frame. The parameters stay in the levelled frame (that is where
"height" and "base" mean something); result.json's `settings.up` holds R and c.

`auto` takes gravity from the scene: the normal of its dominant plane (a floor, a table: the
plane with most points within 3 noise levels, by RANSAC), signed so that most of the other
points lie above it. A room whose largest plane is a wall would fool it: give the vector then.
"""
from __future__ import annotations

import numpy as np

from genfit.diagnostics import UsageError

POINT_KEYS = ("point", "center", "base", "apex")
DIRECTION_KEYS = ("normal", "axis", "xdir")


def parse_up(text: str | None):
    """None (no levelling), 'auto', or a unit vector."""
    if text is None or text.strip().lower() in ("", "z", "+z", "0,0,1"):
        return None
    if text.strip().lower() == "auto":
        return "auto"
    try:
        v = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise UsageError("must be auto or a vector X,Y,Z", field="--up") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0:
        raise UsageError("must be auto or a non-zero vector X,Y,Z", field="--up")
    return v / np.linalg.norm(v)


def rotation_to_z(up: np.ndarray) -> np.ndarray:
    """The smallest rotation R with R @ up = +z (Rodrigues)."""
    up = np.asarray(up, float) / np.linalg.norm(up)
    z = np.array([0.0, 0.0, 1.0])
    v, c = np.cross(up, z), float(up @ z)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k * (1 / (1 + c))


def dominant_plane(points: np.ndarray, rng, threshold: float, tries: int = 400, sample: int = 20000):
    """(unit normal, offset, inlier share) of the plane with most points within threshold."""
    p = points if len(points) <= sample else points[rng.choice(len(points), sample, replace=False)]
    best, best_n, best_d = -1, None, 0.0
    for _ in range(tries):
        a, b, c = p[rng.choice(len(p), 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) < 1e-12:
            continue
        n /= np.linalg.norm(n)
        cnt = int(np.sum(np.abs(p @ n - n @ a) < threshold))
        if cnt > best:
            best, best_n, best_d = cnt, n, float(n @ a)
    inl = np.abs(p @ best_n - best_d) < threshold
    c = p[inl].mean(0)
    _, _, vt = np.linalg.svd(p[inl] - c, full_matrices=False)
    n = vt[2]
    return n, float(n @ c), float(inl.mean())


def gravity(points: np.ndarray, rng, noise: float) -> tuple[np.ndarray, dict]:
    n, d, share = dominant_plane(points, rng, 3 * noise)
    h = points @ n - d
    off = np.abs(h) >= 3 * noise
    if off.any() and np.mean(h[off] > 0) < 0.5:
        n, d, h = -n, -d, -h
    return n, {"method": "dominant plane (RANSAC), signed so that most other points lie above it",
               "plane_share": share, "above_share": float(np.mean(h[off] > 0)) if off.any() else None}


def level_points(points: np.ndarray, R: np.ndarray, about: np.ndarray) -> np.ndarray:
    return (points - about) @ R.T + about


def unlevel_primitive(prim: dict, R: np.ndarray, about: np.ndarray) -> dict:
    out = dict(prim)
    for k in POINT_KEYS:
        if out.get(k) is not None:
            out[k] = [float(v) for v in R.T @ (np.asarray(out[k], float) - about) + about]
    for k in DIRECTION_KEYS:
        if out.get(k) is not None:
            out[k] = [float(v) for v in R.T @ np.asarray(out[k], float)]
    if out.get("rotation") is not None:
        out["rotation"] = [[float(v) for v in row] for row in R.T @ np.asarray(out["rotation"], float)]
    return out
