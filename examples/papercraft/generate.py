"""A synthetic paper-craft object scanned the way photogrammetry scans it (issue: mesh pipeline).

    python examples/papercraft/generate.py -n 1000000 -o lantern.ply [--truth lantern_truth.ply]

The object: a lantern-like house (0.40 x 0.30 m walls 0.25 m high under a pitched roof rising
to 0.37 m; 7 faces), a triangular prism lying beside it (5 faces) and an obelisk (a 0.10 m square
shaft 0.20 m high under a 0.08 m pyramid; 9 faces): 21 planar faces, 40 straight edges, about
0.6 m across. Standing on a table, the bottoms are never seen: `visible_mesh` (18 faces, 28 sharp
edges) is what a comparison can judge. Points are drawn over the faces with uneven density
(a smooth random factor of 0.25 .. 1.75 per face and across it, as texture varies in SfM), holes
(discs with no points), Gaussian noise of 1% of the size (6 mm) along the normals and 10% uniform
outliers in the box grown by 10%. The bottom faces are not seen (the object stands on a table).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

SIZE = 0.6          # m, about the object's extent
NOISE = 0.01 * SIZE


def lantern_mesh():
    """The true geometry as one trimesh (two closed bodies), in metres, z up."""
    import trimesh
    w, d, h, top = 0.40, 0.30, 0.25, 0.37
    v = np.array([[0, 0, 0], [w, 0, 0], [w, d, 0], [0, d, 0],
                  [0, 0, h], [w, 0, h], [w, d, h], [0, d, h],
                  [0, d / 2, top], [w, d / 2, top]], float)
    f = [[0, 2, 1], [0, 3, 2],                       # bottom
         [0, 1, 5], [0, 5, 4],                       # front wall (y = 0)
         [2, 3, 7], [2, 7, 6],                       # back wall
         [1, 2, 6], [1, 6, 5], [5, 6, 9],            # right gable wall (x = w): rectangle + triangle
         [3, 0, 4], [3, 4, 7], [7, 4, 8],            # left gable wall
         [4, 5, 9], [4, 9, 8],                       # roof slope (front)
         [6, 7, 8], [6, 8, 9]]                       # roof slope (back)
    house = trimesh.Trimesh(v, f, process=True)
    # a triangular prism lying along x beside the house: cross-section base 0.16, height 0.12
    x0, x1, y0, b, ht = 0.05, 0.35, -0.26, 0.16, 0.12
    pv = np.array([[x0, y0, 0], [x0, y0 + b, 0], [x0, y0 + b / 2, ht],
                   [x1, y0, 0], [x1, y0 + b, 0], [x1, y0 + b / 2, ht]], float)
    pf = [[0, 2, 1], [3, 4, 5],                      # end triangles
          [0, 1, 4], [0, 4, 3],                      # bottom
          [0, 3, 5], [0, 5, 2],                      # slope (-y side)
          [1, 2, 5], [1, 5, 4]]                      # slope (+y side)
    prism = trimesh.Trimesh(pv, pf, process=True)
    # an obelisk behind the prism: square shaft and pyramid
    ox, oy, s_, hs, hp = 0.48, -0.22, 0.10, 0.20, 0.08
    ov = np.array([[ox, oy, 0], [ox + s_, oy, 0], [ox + s_, oy + s_, 0], [ox, oy + s_, 0],
                   [ox, oy, hs], [ox + s_, oy, hs], [ox + s_, oy + s_, hs], [ox, oy + s_, hs],
                   [ox + s_ / 2, oy + s_ / 2, hs + hp]], float)
    of = [[0, 2, 1], [0, 3, 2],
          [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7],
          [4, 5, 8], [5, 6, 8], [6, 7, 8], [7, 4, 8]]
    obelisk = trimesh.Trimesh(ov, of, process=True)
    for m in (house, prism, obelisk):
        m.fix_normals()
    return trimesh.util.concatenate([house, prism, obelisk])


def visible_mesh():
    """The true surface a scan can see: lantern_mesh without the faces standing on the table."""
    m = lantern_mesh()
    keep = m.face_normals[:, 2] > -0.9
    out = m.copy()
    out.update_faces(keep)
    out.remove_unreferenced_vertices()
    return out


def scan(n: int = 1_000_000, noise: float = NOISE, outliers: float = 0.10, holes: int = 12, seed: int = 0):
    """(points (n, 3), truth mesh): uneven density, holes, noise along normals, outliers."""
    rng = np.random.default_rng(seed)
    mesh = lantern_mesh()
    seen = mesh.face_normals[:, 2] > -0.9          # the bottoms stand on the table
    n_in = int(n * (1 - outliers))
    # uneven density: a per-triangle factor (faces of one plane share it: they are coplanar) and
    # a smooth modulation across the object
    groups = _coplanar_groups(mesh)
    factor = rng.uniform(0.25, 1.75, groups.max() + 1)[groups] * seen
    weights = mesh.area_faces * factor
    pts, fid = _sample(mesh, int(n_in * 2.4), weights, rng)  # about 45% survive the modulation and holes
    mod = 0.55 + 0.45 * np.sin(pts @ np.array([9.0, 13.0, 7.0]) + rng.uniform(0, 6.3))
    keep = rng.random(len(pts)) < mod
    centres = pts[rng.choice(len(pts), holes, replace=False)]
    for c in centres:  # holes: texture-less spots where matching found nothing
        keep &= np.linalg.norm(pts - c, axis=1) > rng.uniform(0.015, 0.04)
    pts, fid = pts[keep][:n_in], fid[keep][:n_in]
    assert len(pts) == n_in, (len(pts), n_in)
    pts = pts + rng.normal(0, noise, (len(pts), 1)) * mesh.face_normals[fid]
    lo, hi = mesh.bounds
    pad = 0.1 * (hi - lo)
    out = rng.uniform(lo - pad, hi + pad, (n - len(pts), 3))
    allp = np.vstack([pts, out])
    return allp[rng.permutation(len(allp))], mesh


def _sample(mesh, m, weights, rng):
    p = weights / weights.sum()
    fid = rng.choice(len(p), m, p=p)
    tri = mesh.triangles[fid]
    u, v = rng.random(m), rng.random(m)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    pts = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    return pts, fid


def _coplanar_groups(mesh) -> np.ndarray:
    """Face -> index of its plane (faces with the same normal and offset)."""
    key = np.round(np.c_[mesh.face_normals, np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles[:, 0])], 6)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    return inv.reshape(-1)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=1_000_000)
    ap.add_argument("-o", "--output", type=Path, default=HERE / "lantern.ply")
    ap.add_argument("--truth", type=Path, default=None, help="also write the true visible surface (PLY/OBJ/STL)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    from genfit.writers import write_cloud
    pts, mesh = scan(a.n, seed=a.seed)
    write_cloud(a.output, pts)
    print(f"wrote {len(pts)} points to {a.output}")
    if a.truth:
        visible_mesh().export(a.truth)
        print(f"wrote the true mesh to {a.truth}")


if __name__ == "__main__":
    main()
