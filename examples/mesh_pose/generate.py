"""A rigid-template case (issue 4, paper 1's isometric case): an L-bracket with a boss, written as
an STL in millimetres, and a scan of it in metres at a random pose: 0.2 mm noise along the
normals and 5% uniform outliers. truth.json holds the pose of the STL's own coordinates:
world = R @ (file coordinates x 1 mm) + t.

    python examples/mesh_pose/generate.py --mesh bracket.stl -o scan.ply --truth truth.json --seed 1
    genfit fit bracket.stl scan.ply --noise 0.2mm -o out
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation


def bracket() -> trimesh.Trimesh:
    """60 x 40 mm base plate 5 mm thick, a 35 mm upright at one end, a 12 mm boss off-centre:
    no symmetry, so the pose is unique."""
    base = trimesh.creation.box((60, 40, 5))
    base.apply_translation((30, 20, 2.5))
    upright = trimesh.creation.box((5, 40, 35))
    upright.apply_translation((2.5, 20, 17.5))
    boss = trimesh.creation.cylinder(radius=6, height=12, sections=32)
    boss.apply_translation((45, 12, 11))
    return trimesh.util.concatenate([base, upright, boss])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", type=Path, default=Path("bracket.stl"))
    ap.add_argument("-o", "--output", type=Path, default=Path("scan.ply"))
    ap.add_argument("--truth", type=Path, default=Path("truth.json"))
    ap.add_argument("-n", type=int, default=20000)
    ap.add_argument("--noise", type=float, default=0.2e-3, help="m, along the normals")
    ap.add_argument("--outliers", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(a.seed)
    m = bracket()
    m.export(str(a.mesh))
    n_out = int(round(a.n * a.outliers))
    pts, face = trimesh.sample.sample_surface(m, a.n - n_out, seed=a.seed)
    pts = pts / 1000.0 + m.face_normals[face] * rng.normal(0, a.noise, (len(pts), 1))
    R = Rotation.random(random_state=int(rng.integers(2**31)))
    t = rng.uniform(-0.2, 0.2, 3) + np.array([1.0, 2.0, 0.5])
    world = R.apply(pts) + t
    lo, hi = world.min(0), world.max(0)
    cloud = np.vstack([world, rng.uniform(lo - 0.01, hi + 0.01, (n_out, 3))])
    from genfit.writers import write_cloud
    write_cloud(a.output, cloud)
    a.truth.write_text(json.dumps({"rotvec": R.as_rotvec().tolist(), "matrix": R.as_matrix().tolist(),
                                   "t": t.tolist(), "noise": a.noise, "points": len(cloud), "unit": 1e-3,
                                   "seed": a.seed}, indent=2))
    print(f"wrote {a.mesh} ({len(m.faces)} triangles) and {len(cloud)} points to {a.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
