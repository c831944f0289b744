"""A spinning multi-beam LiDAR sweep of a room with spheres, boxes and pipes, with ground truth.

    python examples/lidar/generate.py -o sweep.ply [--beams 16|32|64] [--noise 0.01] [--seed 0]

The sensor (Velodyne VLP-16 / HDL-32 / HDL-64 class) stands on a tripod in a box-shaped room
and turns once: `beams` rings over the sensor's vertical field of view, one ray per 0.2 deg of
azimuth. Each ray stops at the first surface it meets (walls, floor, ceiling, the objects), its
range is perturbed by Gaussian noise (the sensor's range noise) and ~3% of the rays return
nothing. Points are therefore dense along a ring and sparse across rings, and objects shadow what
lies behind them. The truth (room, sensor, objects with their parameters) is written beside the
cloud as JSON.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

# vertical fields of view (deg) of the common spinning sensors, by beam count
FOV = {16: (-15.0, 15.0), 32: (-30.67, 10.67), 64: (-24.9, 2.0)}
AZIMUTH_STEP = 0.2  # deg
DROPOUT = 0.03


def _rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _hit_room(o, d, lo, hi):
    """Ray parameter where rays from o (3,) along d (n, 3) leave the box lo..hi (o inside),
    and the normal of the face they hit."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d > 0, (hi - o) / d, np.where(d < 0, (lo - o) / d, np.inf))
    axis = np.argmin(t, axis=1)
    normal = np.zeros_like(d)
    normal[np.arange(len(d)), axis] = 1.0
    return t[np.arange(len(d)), axis], normal


def _hit_sphere(o, d, c, r):
    oc = o - c
    b = d @ oc
    disc = b * b - (oc @ oc - r * r)
    t = -b - np.sqrt(np.maximum(disc, 0))
    t = np.where((disc > 0) & (t > 1e-6), t, np.inf)
    p = o + t[:, None] * d
    return t, (p - c) / r


def _hit_cylinder(o, d, base, axis, r, h):
    """The outer surface of a finite cylinder (caps left open: pipes run into walls)."""
    oc = o - base
    dp = d - np.outer(d @ axis, axis)
    op = oc - (oc @ axis) * axis
    a = np.einsum("ij,ij->i", dp, dp)
    b = dp @ op
    cc = op @ op - r * r
    disc = b * b - a * cc
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-b - np.sqrt(np.maximum(disc, 0))) / a
    s = oc @ axis + t * (d @ axis)
    t = np.where((disc > 0) & (a > 1e-12) & (t > 1e-6) & (s >= 0) & (s <= h), t, np.inf)
    p = o + np.where(np.isfinite(t), t, 0)[:, None] * d
    q = p - base
    n = q - np.outer(q @ axis, axis)
    return t, n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def _hit_box(o, d, center, size, rot):
    """Slab test in the box's frame; the normal of the entry face, in the world frame."""
    ol, dl = (o - center) @ rot, d @ rot
    half = np.asarray(size) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - ol) / dl, (half - ol) / dl
    tmin, tmax = np.minimum(t1, t2), np.maximum(t1, t2)
    tmin = np.where(np.isnan(tmin), -np.inf, tmin)
    tmax = np.where(np.isnan(tmax), np.inf, tmax)
    enter, axis = tmin.max(1), tmin.argmax(1)
    leave = tmax.min(1)
    t = np.where((enter <= leave) & (enter > 1e-6), enter, np.inf)
    nl = np.zeros_like(d)
    nl[np.arange(len(d)), axis] = -np.sign(dl[np.arange(len(d)), axis])
    return t, nl @ rot.T


def _free_spot(rng, lo, hi, r, taken, margin=0.3):
    for _ in range(200):
        c = rng.uniform(lo[:2] + r + margin, hi[:2] - r - margin)
        if all(np.linalg.norm(c - q) > r + rq + margin for q, rq in taken):
            taken.append((c, r))
            return c
    raise RuntimeError("room too full")


def scene(rng: np.random.Generator, beams: int = 16, spheres: int = 1, boxes: int = 2, pipes: int = 1) -> dict:
    """A random room, sensor position and objects (all in metres); the spheres stand where the
    sensor's `beams` see them."""
    size = np.array([rng.uniform(6, 12), rng.uniform(4, 8), rng.uniform(2.6, 3.4)])
    lo = np.array([0.0, 0.0, 0.0])
    hi = size
    sensor = np.array([*(lo[:2] + size[:2] * rng.uniform(0.35, 0.65, 2)), rng.uniform(0.8, 1.6)])
    taken = [(sensor[:2], 0.4)]
    objects = []
    for _ in range(spheres):  # calibration targets on stands, 2-4 m from the sensor
        r = rng.uniform(0.15, 0.35)
        for _ in range(200):
            c = sensor[:2] + rng.uniform(2.0, 4.0) * np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a)])
            if np.all(c > lo[:2] + r + 0.3) and np.all(c < hi[:2] - r - 0.3) and \
                    all(np.linalg.norm(c - q) > r + rq + 0.3 for q, rq in taken):
                taken.append((c, r))
                break
        lo_el, hi_el = np.radians(FOV[beams][0] + 2), np.radians(FOV[beams][1] - 2)
        dist = float(np.linalg.norm(c - sensor[:2]))
        z = sensor[2] + dist * np.tan(rng.uniform(lo_el, hi_el))
        z = float(np.clip(z, r + 0.3, size[2] - r - 0.3))
        objects.append({"type": "sphere", "center": [*c, z], "radius": float(r)})
    for _ in range(boxes):
        s = rng.uniform([0.4, 0.4, 0.4], [1.2, 1.0, 1.0])
        c = _free_spot(rng, lo, hi, float(np.linalg.norm(s[:2])) / 2, taken)
        yaw = float(rng.uniform(0, np.pi / 2))
        objects.append({"type": "box", "center": [*c, s[2] / 2], "size": s.tolist(), "rotation": _rot_z(yaw).tolist()})
    for _ in range(pipes):  # a horizontal pipe under the ceiling, wall to wall along x or y
        r = rng.uniform(0.05, 0.15)
        along = int(rng.integers(2))
        z = hi[2] - rng.uniform(0.3, 0.6)
        off = rng.uniform(lo[1 - along] + 0.5, hi[1 - along] - 0.5)
        base = np.array([0.0, 0.0, z])
        base[1 - along] = off
        axis = np.zeros(3)
        axis[along] = 1.0
        objects.append({"type": "cylinder", "base": base.tolist(), "axis": axis.tolist(), "radius": float(r),
                        "height": float(size[along])})
    return {"room": {"lo": lo.tolist(), "hi": hi.tolist()}, "sensor": sensor.tolist(), "objects": objects}


def sweep(truth: dict, rng: np.random.Generator, beams: int = 16, noise: float = 0.01) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points (n, 3), index of the object each point lies on (-1: the room), the noise along the
    surface normal at each point (m): the range noise times the cosine of the incidence)."""
    lo, hi = np.asarray(truth["room"]["lo"]), np.asarray(truth["room"]["hi"])
    o = np.asarray(truth["sensor"])
    el = np.radians(np.linspace(*FOV[beams], beams))
    az = np.radians(np.arange(0, 360, AZIMUTH_STEP) + rng.uniform(0, AZIMUTH_STEP))
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    t, normal = _hit_room(o, d, lo, hi)
    owner = np.full(len(d), -1)
    for k, ob in enumerate(truth["objects"]):
        if ob["type"] == "sphere":
            tk, nk = _hit_sphere(o, d, np.asarray(ob["center"]), ob["radius"])
        elif ob["type"] == "box":
            tk, nk = _hit_box(o, d, np.asarray(ob["center"]), ob["size"], np.asarray(ob["rotation"]))
        else:
            tk, nk = _hit_cylinder(o, d, np.asarray(ob["base"]), np.asarray(ob["axis"]), ob["radius"], ob["height"])
        closer = tk < t
        t, owner = np.where(closer, tk, t), np.where(closer, k, owner)
        normal[closer] = nk[closer]
    keep = rng.random(len(d)) > DROPOUT
    t, d, owner, normal = t[keep], d[keep], owner[keep], normal[keep]
    r = t + rng.normal(0, noise, len(t))
    cos_inc = np.abs(np.einsum("ij,ij->i", d, normal))
    return o + r[:, None] * d, owner, noise * cos_inc


def main(argv=None):
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from genfit.writers import write_cloud
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", required=True, type=Path)
    ap.add_argument("--beams", type=int, choices=sorted(FOV), default=16)
    ap.add_argument("--noise", type=float, default=0.01, help="range noise (m, standard deviation)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(a.seed)
    truth = scene(rng, a.beams)
    pts, owner, normal_noise = sweep(truth, rng, a.beams, a.noise)
    write_cloud(a.output, pts)
    truth.update(beams=a.beams, range_noise=a.noise, normal_noise_median=float(np.median(normal_noise)),
                 points=int(len(pts)), points_per_object=[int((owner == k).sum()) for k in range(len(truth["objects"]))])
    a.output.with_suffix(".truth.json").write_text(json.dumps(truth, indent=1) + "\n")
    print(f"{len(pts)} points -> {a.output}; truth -> {a.output.with_suffix('.truth.json')}")


if __name__ == "__main__":
    main()
