"""Surface sampling of resolved parts (numpy): area-weighted points with normals, and synthetic scans."""
from __future__ import annotations

import numpy as np

from genfit.compiler import bspline, mesh
from genfit.compiler.kinds import LAYOUT


def _area(kind: str, v: dict, plane_size: float) -> float:
    if kind == "plane":
        return plane_size ** 2
    if kind == "rectangle":
        return v["sx"] * v["sy"]
    if kind == "disc":
        return np.pi * v["radius"] ** 2
    if kind == "box":
        sx, sy, sz = v["sx"], v["sy"], v["sz"]
        return 2 * (sx * sy + sy * sz + sx * sz)
    if kind in ("cylinder", "cone"):
        r0, r1, h = v["radius"], v.get("top", v["radius"]), v["height"]
        side = np.pi * (r0 + r1) * np.hypot(h, r0 - r1)
        return side + (np.pi * (r0 ** 2 + r1 ** 2) if v["caps"] > 0.5 else 0.0)
    if kind == "sphere":
        return 4 * np.pi * v["radius"] ** 2
    if kind == "torus":
        return 4 * np.pi ** 2 * v["major"] * v["minor"]
    raise KeyError(kind)


def _disc(rng, m, r, z=0.0, up=1.0):
    rho, phi = r * np.sqrt(rng.random(m)), rng.random(m) * 2 * np.pi
    pts = np.stack([rho * np.cos(phi), rho * np.sin(phi), np.full(m, z)], 1)
    return pts, np.tile([0, 0, up], (m, 1)).astype(float)


def _local(kind: str, v: dict, m: int, rng, plane_size: float):
    if kind in ("plane", "rectangle"):
        sx, sy = (plane_size, plane_size) if kind == "plane" else (v["sx"], v["sy"])
        pts = np.stack([(rng.random(m) - .5) * sx, (rng.random(m) - .5) * sy, np.zeros(m)], 1)
        return pts, np.tile([0, 0, 1.0], (m, 1))
    if kind == "disc":
        return _disc(rng, m, v["radius"])
    if kind == "box":
        s = np.array([v["sx"], v["sy"], v["sz"]])
        areas = np.array([s[1] * s[2], s[0] * s[2], s[0] * s[1]])
        ax = rng.choice(3, size=m, p=areas / areas.sum())
        pts = (rng.random((m, 3)) - .5) * s
        sign = rng.choice([-1.0, 1.0], size=m)
        pts[np.arange(m), ax] = sign * s[ax] / 2
        nrm = np.zeros((m, 3))
        nrm[np.arange(m), ax] = sign
        return pts, nrm
    if kind in ("cylinder", "cone"):
        r0, r1, h = v["radius"], v.get("top", v["radius"]), v["height"]
        side = np.pi * (r0 + r1) * np.hypot(h, r0 - r1)
        parts = [side] + ([np.pi * r0 ** 2, np.pi * r1 ** 2] if v["caps"] > 0.5 else [])
        which = rng.choice(len(parts), size=m, p=np.array(parts) / sum(parts))
        pts, nrm = np.zeros((m, 3)), np.zeros((m, 3))
        s = which == 0
        k = int(s.sum())
        # area-uniform along the slant: radius linear in the slant coordinate
        u = rng.random(k)
        if abs(r1 - r0) > 1e-12:
            r = np.sqrt(r0 ** 2 + u * (r1 ** 2 - r0 ** 2))
            zz = (r - r0) / (r1 - r0) * h
        else:
            r, zz = np.full(k, r0), u * h
        phi = rng.random(k) * 2 * np.pi
        pts[s] = np.stack([r * np.cos(phi), r * np.sin(phi), zz], 1)
        slant = np.hypot(h, r0 - r1)
        nrm[s] = np.stack([np.cos(phi) * h / slant, np.sin(phi) * h / slant, np.full(k, (r0 - r1) / slant)], 1)
        for j, (rad, z, up) in ((1, (r0, 0.0, -1.0)), (2, (r1, h, 1.0))):
            sel = which == j
            if sel.any():
                pts[sel], nrm[sel] = _disc(rng, int(sel.sum()), rad, z, up)
        return pts, nrm
    if kind == "sphere":
        d = rng.normal(size=(m, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return d * v["radius"], d
    if kind == "torus":
        R, r = v["major"], v["minor"]
        # rejection sampling for area uniformity: density ~ (R + r cos(theta))
        out_t = np.empty(0)
        while out_t.size < m:
            t = rng.random(2 * m) * 2 * np.pi
            keep = rng.random(2 * m) < (R + r * np.cos(t)) / (R + r)
            out_t = np.concatenate([out_t, t[keep]])
        t, phi = out_t[:m], rng.random(m) * 2 * np.pi
        nrm = np.stack([np.cos(t) * np.cos(phi), np.cos(t) * np.sin(phi), np.sin(t)], 1)
        ctr = np.stack([R * np.cos(phi), R * np.sin(phi), np.zeros(m)], 1)
        return ctr + r * nrm, nrm
    raise KeyError(kind)


def _part_area(q: dict, v: dict | None, plane_size: float) -> float:
    if mesh.is_mesh(q["kind"]):
        return mesh.area_np(q["kind"])
    if v is None:
        return bspline.area_np(q["kind"], q["p"])
    return _area(q["kind"], v, plane_size)


def sample_parts(parts: list[dict], n: int, rng: np.random.Generator, plane_size: float = 2.0):
    """parts: resolved parts (kind, R, t, p). Returns points (n, 3) and unit normals (n, 3)."""
    if not parts:
        return np.zeros((0, 3)), np.zeros((0, 3))
    vals = [None if bspline.is_bspline(q["kind"]) or mesh.is_mesh(q["kind"])
            else dict(zip(LAYOUT[q["kind"]], np.asarray(q["p"], float).tolist())) for q in parts]
    areas = np.array([_part_area(q, v, plane_size) for q, v in zip(parts, vals)])
    if not np.isfinite(areas).all() or areas.sum() <= 0:
        raise ValueError("the model has no surface area at these parameters")
    counts = rng.multinomial(n, areas / areas.sum())
    pts, nrms = [], []
    for q, v, m in zip(parts, vals, counts):
        if m == 0:
            continue
        if mesh.is_mesh(q["kind"]):
            lp, ln = mesh.sample(q["kind"], int(m), rng)
        elif v is None:
            lp, ln = bspline.sample(q["kind"], np.asarray(q["p"], float), int(m), rng)
        else:
            lp, ln = _local(q["kind"], v, int(m), rng, plane_size)
        R, t = np.asarray(q["R"], float), np.asarray(q["t"], float)
        pts.append(lp @ R.T + t)
        nrms.append(ln @ R.T)
    return np.concatenate(pts), np.concatenate(nrms)


def synthetic_scan(parts: list[dict], n: int, noise: float, outliers: float, rng: np.random.Generator,
                   plane_size: float = 2.0) -> np.ndarray:
    """n points: (1 - outliers) on the surface with Gaussian noise along the normals, the rest
    uniform in the surface points' bounding box grown by 5%."""
    n_out = int(round(n * outliers))
    pts, nrm = sample_parts(parts, n - n_out, rng, plane_size)
    pts = pts + nrm * rng.normal(scale=noise, size=(len(pts), 1))
    if n_out:
        lo, hi = pts.min(0), pts.max(0)
        pad = 0.05 * (hi - lo) + 1e-3
        out = rng.uniform(lo - pad, hi + pad, size=(n_out, 3))
        pts = np.concatenate([pts, out])
        pts = pts[rng.permutation(len(pts))]
    return pts
