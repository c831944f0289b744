"""Rigid mesh template (issue 4, item 6): the bracket of examples/mesh_pose fitted by its pose to
scans at random poses (20k points, 0.2 mm noise, 5% outliers), against Open3D's global
registration (FPFH features + RANSAC, then point-to-plane ICP) on the same scan, when the
`bench` extra is installed.

    python benchmarks/mesh_pose.py [--seeds 5]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))  # examples/
from _common import write_result  # noqa: E402
from examples import load_example  # noqa: E402


def pose_error(R, t, truth) -> tuple[float, float]:
    rot = np.degrees((Rotation.from_matrix(R).inv() * Rotation.from_rotvec(truth["rotvec"])).magnitude())
    return float(np.linalg.norm(np.asarray(t) - truth["t"]) * 1000), float(rot)


def open3d_registration(mesh_path: Path, scan: np.ndarray, seed: int):
    """Open3D's recipe: voxel-down both, FPFH, RANSAC on feature matches, point-to-plane ICP."""
    import open3d as o3d
    o3d.utility.random.seed(seed)
    m = o3d.io.read_triangle_mesh(str(mesh_path))
    m.scale(1e-3, center=(0, 0, 0))
    src = m.sample_points_uniformly(20000)  # seeded by o3d.utility.random.seed
    dst = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scan))
    v = 0.002
    feats = []
    for pc in (src, dst):
        d = pc.voxel_down_sample(v)
        d.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * v, max_nn=30))
        f = o3d.pipelines.registration.compute_fpfh_feature(d, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * v, max_nn=100))
        feats.append((d, f))
    (s, fs), (d, fd) = feats
    reg = o3d.pipelines.registration
    res = reg.registration_ransac_based_on_feature_matching(
        s, d, fs, fd, True, 1.5 * v, reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(1.5 * v)],
        reg.RANSACConvergenceCriteria(100000, 0.999))
    dst.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * v, max_nn=30))
    icp = reg.registration_icp(src, dst, 0.5 * v, res.transformation, reg.TransformationEstimationPointToPlane())
    T = np.asarray(icp.transformation)
    return T[:3, :3], T[:3, 3]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    a = ap.parse_args(argv)
    gen = load_example("mesh_pose")
    try:
        import open3d  # noqa: F401
        have_o3d = True
    except ImportError:
        have_o3d = False
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for seed in range(1, a.seeds + 1):
            mesh, scan, truth_p = tmp / "bracket.stl", tmp / f"scan{seed}.ply", tmp / f"truth{seed}.json"
            gen.main(["--mesh", str(mesh), "-o", str(scan), "--truth", str(truth_p), "--seed", str(seed)])
            truth = json.loads(truth_p.read_text())
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "genfit", "fit", str(mesh), str(scan), "--noise", "0.2mm",
                                "-o", str(tmp / f"o{seed}"), "--no-step"], capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if r.returncode != 0:
                raise SystemExit(f"genfit fit failed: {r.stderr[-2000:]}")
            res = json.loads((tmp / f"o{seed}" / "result.json").read_text())
            prim = res["instances"][0]["parts"][0]["primitive"]
            pos, rot = pose_error(np.asarray(prim["rotation"]), prim["translation"], truth)
            row = {"seed": seed, "genfit_position_mm": pos, "genfit_rotation_deg": rot,
                   "genfit_fit_s": res["timing"]["total_s"], "genfit_wall_s": wall}
            if have_o3d:
                from plyfile import PlyData
                v = PlyData.read(str(scan))["vertex"]
                pts = np.c_[v["x"], v["y"], v["z"]].astype(float)
                t0 = time.perf_counter()
                R, t = open3d_registration(mesh, pts, seed)
                row["open3d_s"] = time.perf_counter() - t0
                row["open3d_position_mm"], row["open3d_rotation_deg"] = pose_error(R, t, truth)
            rows.append(row)
    print(f"{'seed':>4} {'genfit pos mm':>13} {'rot deg':>8} {'fit s':>6} {'wall s':>6}"
          + (f" {'open3d pos mm':>13} {'rot deg':>8} {'s':>6}" if have_o3d else ""))
    for r in rows:
        line = (f"{r['seed']:>4} {r['genfit_position_mm']:13.3f} {r['genfit_rotation_deg']:8.3f} "
                f"{r['genfit_fit_s']:6.1f} {r['genfit_wall_s']:6.1f}")
        if have_o3d:
            line += f" {r['open3d_position_mm']:13.3f} {r['open3d_rotation_deg']:8.3f} {r['open3d_s']:6.1f}"
        print(line)
    summary = {k: {"median": float(np.median([r[k] for r in rows])), "max": float(max(r[k] for r in rows))}
               for k in rows[0] if k != "seed"}
    print(f"genfit: worst position {summary['genfit_position_mm']['max']:.3f} mm, rotation "
          f"{summary['genfit_rotation_deg']['max']:.3f} deg; fit median {summary['genfit_fit_s']['median']:.1f} s")
    if not have_o3d:
        print("Open3D not installed (pip install .[bench]): its row is skipped")
    write_result("mesh_pose", {"rows": rows, "summary": summary, "points": 20000, "noise_m": 2e-4, "outliers": 0.05})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
