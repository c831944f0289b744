"""A synthetic freeform part at paper 2's scale: a ridge on a 130 mm part, CMM-like noise.

    python examples/ridge/generate.py -o part.ply --roi roi.txt --truth truth.json [--seed S]
    genfit fit stdlib:ridge part.ply --roi-points roi.txt --metric model-to-data --noise 0.02mm -o out

The part, in its own frame (mm): a 130 x 40 plate, flat over the ridge and bending away beyond
it (a steering-wheel-like grip), with a ridge 30 mm long, w = 3.2 mm foot to foot and h = 1.8 mm
high, the shape of genfit's `stdlib:ridge` template (c1 at the origin, along +x). The true surface
is evaluated with scipy's BSpline, independently of genfit's own B-spline code. Points are spread
evenly (2.8 per mm^2, so the region of interest, 34 x 12 mm around the ridge, holds ~1150), with
0.02 mm Gaussian noise along the normals, and the part is placed at a random pose. `roi.txt`
lists the indices of the points of that region (a user's selection); `truth.json` the pose
(c1 and rotation vector, metres and radians) and the profile.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.interpolate import BSpline
from scipy.spatial.transform import Rotation

NOISE = 0.02      # mm
DENSITY = 2.8     # points per mm^2
LENGTH, A, W, H = 30.0, 8.0, 3.2, 1.8   # mm
ROI = ((-2.0, 32.0), (-6.0, 6.0))        # x, y in the part's frame, mm


def knots(n: int, d: int) -> np.ndarray:
    return np.concatenate([np.zeros(d + 1), np.arange(1, n - d) / (n - d), np.ones(d + 1)])


def ridge_net(a=A, w=W, h=H, length=LENGTH) -> np.ndarray:
    """The template's control net (7 x 9 x 3, mm), as stdlib/ridge.gm builds it on a straight path."""
    xs = np.arange(7) / 6 * length
    ys = np.array([-a / 2, -2 * w / 3, -w / 2, -w / 4, 0, w / 4, w / 2, 2 * w / 3, a / 2])
    zs = np.array([0, 0, 0, 0, 1.5, 0, 0, 0, 0]) * h
    lift = np.array([0, 1, 1, 1, 1, 1, 0])
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    return np.stack([X, Y, lift[:, None] * zs[None, :]], axis=-1)


def surface(net: np.ndarray, u: np.ndarray, v: np.ndarray):
    """Points and normals of the cubic patch at (u, v), with scipy's BSpline."""
    nu, nv = net.shape[:2]
    tu, tv = knots(nu, 3), knots(nv, 3)
    Bu = BSpline.design_matrix(np.clip(u, 0, 1), tu, 3).toarray()
    Bv = BSpline.design_matrix(np.clip(v, 0, 1), tv, 3).toarray()
    dBu = np.stack([BSpline(tu, np.eye(nu)[i], 3).derivative()(u) for i in range(nu)], 1)
    dBv = np.stack([BSpline(tv, np.eye(nv)[j], 3).derivative()(v) for j in range(nv)], 1)
    S = np.einsum("mi,ijk,mj->mk", Bu, net, Bv)
    Su = np.einsum("mi,ijk,mj->mk", dBu, net, Bv)
    Sv = np.einsum("mi,ijk,mj->mk", Bu, net, dBv)
    n = np.cross(Su, Sv)
    return S, n / np.linalg.norm(n, axis=1, keepdims=True), np.linalg.norm(np.cross(Su, Sv), axis=1)


def plate_z(x: np.ndarray):
    """The grip bends away beyond the ridge: z and dz/dx (mm)."""
    bend = np.where(x > 45, x - 45, np.where(x < -15, x + 15, 0.0))
    return -bend ** 2 / 120.0, -2 * bend / 120.0


def make_part(rng: np.random.Generator):
    """Points (mm, part frame) and their unit normals."""
    net = ridge_net()
    # the template's area, sampled by area from its parameters
    m = int(20 * DENSITY * LENGTH * A)
    S, N, jac = surface(net, rng.random(m), rng.random(m))
    keep = rng.random(m) < jac / jac.max()
    n_t = min(int(keep.sum()), int(rng.poisson(DENSITY * jac.mean())))  # jac.mean(): the area, mm^2
    S, N = S[keep][:n_t], N[keep][:n_t]
    # the plate around it
    k = int(DENSITY * 130 * 40)
    x, y = rng.uniform(-50, 80, k), rng.uniform(-20, 20, k)
    out = ~((x >= 0) & (x <= LENGTH) & (np.abs(y) <= A / 2))
    x, y = x[out], y[out]
    z, dz = plate_z(x)
    P = np.stack([x, y, z], 1)
    PN = np.stack([-dz, np.zeros_like(x), np.ones_like(x)], 1)
    PN /= np.linalg.norm(PN, axis=1, keepdims=True)
    pts, nrm = np.concatenate([S, P]), np.concatenate([N, PN])
    return pts + rng.normal(0, NOISE, (len(pts), 1)) * nrm, pts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", type=Path, required=True, help="the scan (PLY, metres)")
    ap.add_argument("--roi", type=Path, required=True, help="indices of the region of interest (text)")
    ap.add_argument("--truth", type=Path, required=True, help="true pose and profile (JSON)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(a.seed)
    local, clean = make_part(rng)
    rot = Rotation.random(random_state=a.seed)
    t = rng.uniform(0, 100, 3)                       # mm
    world = (rot.apply(local) + t) / 1000.0           # metres
    (lo_x, hi_x), (lo_y, hi_y) = ROI
    roi = np.nonzero((clean[:, 0] >= lo_x) & (clean[:, 0] <= hi_x) & (np.abs(clean[:, 1]) <= hi_y))[0]
    from plyfile import PlyData, PlyElement
    v = np.zeros(len(world), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
    v["x"], v["y"], v["z"] = world.T
    a.o.parent.mkdir(parents=True, exist_ok=True)
    PlyData([PlyElement.describe(v, "vertex")]).write(str(a.o))
    a.roi.write_text("".join(f"{i}\n" for i in roi))
    truth = {"c1": (t / 1000).tolist(), "rotvec": rot.as_rotvec().tolist(), "matrix": rot.as_matrix().tolist(),
             "a": A / 1000, "w": W / 1000, "h": H / 1000, "length": LENGTH / 1000, "noise": NOISE / 1000,
             "points": int(len(world)), "roi_points": int(len(roi)), "seed": a.seed}
    a.truth.write_text(json.dumps(truth, indent=2))
    print(f"wrote {len(world)} points to {a.o}, {len(roi)} in the region of interest ({a.roi})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
