"""Deviation of the scan from the fitted model: nominal/actual comparison (paper 1's "wear and
tear"). Each point gets the signed distance to its nearest fitted part (positive outside the
part's material or on the side its normal points to, negative inside) and that part's index;
a per-part summary says how far the object departs from its ideal form.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from genfit.result import FitResult, write_atomic

NEAR_THRESHOLDS = 5  # points within 5 inlier thresholds of a part count towards its summary


def _inside(kind: str, q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Points (local frame) on the negative side: inside the solid, below a plane, behind a
    B-spline patch (against its normal Su x Sv at the closest point)."""
    from genfit.compiler import bspline, mesh
    if mesh.is_mesh(kind):
        return mesh.inside(kind, q)
    if bspline.is_bspline(kind):
        from genfit.jaxcfg import jnp
        du, dv, nu, nv = bspline.parse_kind(kind)
        net = jnp.asarray(np.reshape(p, (nu, nv, 3)))
        u, v = bspline.closest_uv(net, jnp.asarray(q), du, dv)
        S, Su, Sv = (np.asarray(a) for a in bspline.surface(net, u, v, du, dv))
        return np.sum((q - S) * np.cross(Su, Sv), axis=1) < 0
    rho = np.hypot(q[:, 0], q[:, 1])
    if kind in ("plane", "rectangle", "disc"):
        return q[:, 2] < 0
    if kind == "box":
        return np.all(np.abs(q) < p[:3] / 2, axis=1)
    if kind == "cylinder":
        return rho < p[0]
    if kind == "cone":
        r0, r1, h = p[0], p[1], p[2]
        t = np.clip(q[:, 2] / h, 0, 1) if h > 0 else np.zeros(len(q))
        return rho < r0 + t * (r1 - r0)
    if kind == "sphere":
        return np.linalg.norm(q, axis=1) < p[0]
    if kind == "torus":
        return np.hypot(rho - p[0], q[:, 2]) < p[1]
    raise KeyError(kind)


def signed_deviation(parts: list[dict], points: np.ndarray, chunk: int = 1 << 18) -> tuple[np.ndarray, np.ndarray]:
    """(signed distance (n,), index of the nearest part (n,)) for points in the cloud's coordinates."""
    from genfit.compiler.canonical import from_json
    from genfit.compiler.sdf import kernel
    from genfit.jaxcfg import jax, jnp

    n = len(points)
    best = np.full(n, np.inf)
    which = np.full(n, -1, np.int32)
    sign = np.ones(n)
    kernels = {}
    for j, part in enumerate(parts):
        kind, R, t, p = from_json(part["primitive"])
        f = kernels.setdefault(kind, jax.jit(kernel(kind)))
        for a in range(0, n, chunk):
            q = (points[a:a + chunk] - t) @ R  # world -> local
            d = np.sqrt(np.asarray(f(jnp.asarray(p), jnp.asarray(q))))
            closer = d < best[a:a + chunk]
            idx = np.nonzero(closer)[0] + a
            best[idx] = d[closer]
            which[idx] = j
            sign[idx] = np.where(_inside(kind, q[closer], p), -1.0, 1.0)
    return sign * best, which


def deviation_summary(result: FitResult, dev: np.ndarray, which: np.ndarray) -> dict:
    thr = float(result.objective.get("inlier_threshold") or 0.0) or float(np.median(np.abs(dev)))
    labels = [p["label"] for inst in result.instances for p in inst.parts]
    parts = []
    for j, label in enumerate(labels):
        d = dev[(which == j) & (np.abs(dev) < NEAR_THRESHOLDS * thr)]
        row = {"label": label, "points": int(len(d))}
        if len(d):
            row.update({"mean_m": float(d.mean()), "median_m": float(np.median(d)), "rms_m": float(np.sqrt(np.mean(d ** 2))),
                        "p05_m": float(np.percentile(d, 5)), "p95_m": float(np.percentile(d, 95)),
                        "max_abs_m": float(np.abs(d).max()), "inside_share": float(np.mean(d < 0))})
        parts.append(row)
    near = np.abs(dev) < NEAR_THRESHOLDS * thr
    return {"sign": "positive outside the part's material (or on the side a plane's normal points to), negative inside",
            "near_m": NEAR_THRESHOLDS * thr, "points": int(len(dev)), "points_near": int(near.sum()),
            "rms_near_m": float(np.sqrt(np.mean(dev[near] ** 2))) if near.any() else None, "parts": parts}


def write_deviation(result: FitResult, points: np.ndarray, dev: np.ndarray, which: np.ndarray,
                    outdir: Path) -> tuple[Path, Path]:
    """deviation.ply (x, y, z float64 in the scan file's own unit, so it lies on the scan;
    deviation float32 in m; part int32, -1 none) and deviation.json (the summary); points in
    metres, dev, which from `signed_deviation`. CloudCompare shows `deviation` as a scalar field."""
    import io

    from plyfile import PlyData, PlyElement
    arr = np.empty(len(points), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"), ("deviation", "f4"), ("part", "i4")])
    unit = float(result.cloud.get("unit_m", 1.0))  # --cloud-unit: metres per unit of the file
    for i, c in enumerate("xyz"):
        arr[c] = points[:, i] / unit
    arr["deviation"], arr["part"] = dev, which
    buf = io.BytesIO()
    ply = PlyData([PlyElement.describe(arr, "vertex")], text=False,
                  comments=["genfit deviation: signed distance to the nearest fitted part (m)",
                            f"x y z: the scan's own coordinates ({unit:g} m per unit)",
                            "part: index into the parts of deviation.json, -1 none"])
    ply.write(buf)
    outdir = Path(outdir)
    write_atomic(outdir / "deviation.ply", buf.getvalue())
    summary = deviation_summary(result, dev, which)
    write_atomic(outdir / "deviation.json", (json.dumps(summary, indent=2) + "\n").encode())
    return outdir / "deviation.ply", outdir / "deviation.json"
