"""Paper 3's pipeline on the synthetic paper-craft object (examples/papercraft), against Poisson.

denoise -> mesh -> regularize on a 1M-point photogrammetry-like scan (uneven density, holes, 1%
of size noise, 10% outliers), judged against the true visible surface with `compare` (planes:
accuracy and flatness; edges: distance from the true lines to the surface). The peer is Open3D's
screened Poisson reconstruction (depth 9, the 5% least dense vertices cut), on the raw cloud
after statistical outlier removal (what a user would run instead) and on genfit's denoised cloud
(the same input as genfit's mesher). Also the real RGB-D box corner ../shared/data/pyransac3d_box:
its three face planes and the angles between them.

Two scans (seeds 0 and 1: different holes, densities and noise). Prints tables and writes
benchmarks/results/papercraft.json.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "examples" / "papercraft"))

from _common import write_result  # noqa: E402

from generate import scan, visible_mesh  # noqa: E402
from genfit.mesh.compare import compare  # noqa: E402
from genfit.mesh.denoise import denoise, statistical_outliers  # noqa: E402
from genfit.mesh.regularize import regularize  # noqa: E402
from genfit.mesh.triangulate import mesh_cloud  # noqa: E402


def poisson(points: np.ndarray, depth: int = 9):
    import open3d as o3d
    import trimesh
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(30))
    pc.orient_normals_consistent_tangent_plane(20)
    m, dens = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pc, depth=depth)
    dens = np.asarray(dens)
    m.remove_vertices_by_mask(dens < np.quantile(dens, 0.05))
    return trimesh.Trimesh(np.asarray(m.vertices), np.asarray(m.triangles), process=False)


def _row(name, r, seconds):
    return {"method": name, "seconds": seconds, "plane_accuracy_m": r["planes"]["accuracy_m"],
            "plane_flatness_m": r["planes"]["flatness_m"], "edge_accuracy_m": r["edges"]["accuracy_m"],
            "edge_std_m": r["edges"]["flatness_m"]}


# ../shared/data/SOURCES.md: the three dominant planes (RANSAC at 1 cm), n . x + d = 0
BOX_REFERENCE = np.array([[0.709, -0.266, 0.653, 1.102], [-0.606, -0.101, 0.789, 0.826], [-0.140, -0.940, -0.311, -0.693]])


def box_corner() -> dict | None:
    """The real RGB-D box corner: with the measured thresholds, and with a tolerance a user would
    give a warped cardboard face (15 deg, 15 mm: its faces stray ~1 cm from a plane)."""
    f = ROOT.parent / "shared" / "data" / "pyransac3d_box" / "caixa.ply"
    if not f.exists():
        return None
    from genfit.cloud import read_cloud
    pts = read_cloud(str(f)).points
    t = time.perf_counter()
    clean, rep = denoise(pts)
    m = mesh_cloud(clean)
    base = time.perf_counter() - t
    out = {"points": len(pts), "noise_before_m": rep.noise_before, "noise_after_m": rep.noise_after, "runs": []}
    for name, d1, d2 in (("measured thresholds", None, None), ("--delta1 15 --delta2 0.015", 15.0, 0.015)):
        t = time.perf_counter()
        reg = regularize(m.vertices, m.faces, cloud=pts, delta1_deg=d1, delta2=d2)
        secs = base + time.perf_counter() - t
        big = sorted(reg.planes, key=lambda p: -p.area)[:3]
        ang = [float(np.degrees(np.arccos(min(1.0, abs(a.normal @ b.normal))))) for a, b in
               ((big[0], big[1]), (big[0], big[2]), (big[1], big[2]))]
        to_ref = [float(np.degrees(np.arccos(min(1.0, np.abs(BOX_REFERENCE[:, :3] @ p.normal).max())))) for p in big]
        out["runs"].append({"thresholds": name, "seconds": secs, "planes_found": len(reg.planes),
                            "planes": [p.to_dict() for p in big], "angles_deg": ang, "off_reference_deg": to_ref})
    return out


def one_scan(n: int, seed: int) -> dict:
    pts, _ = scan(n, seed=seed)
    ref = visible_mesh()
    t0 = time.perf_counter()
    clean, rep = denoise(pts)
    t1 = time.perf_counter()
    m = mesh_cloud(clean)
    t2 = time.perf_counter()
    reg = regularize(m.vertices, m.faces, cloud=pts)
    t3 = time.perf_counter()
    import trimesh
    rows = [_row("genfit denoise+mesh", compare(m, ref), t2 - t0),
            _row("genfit denoise+mesh+regularize", compare(trimesh.Trimesh(reg.vertices, reg.faces, process=False), ref),
                 t3 - t0)]
    peers = True
    try:
        raw = pts[~statistical_outliers(pts)]
        t = time.perf_counter()
        pr = poisson(raw)
        rows.append(_row("Open3D Poisson (raw cloud, SOR)", compare(pr, ref), time.perf_counter() - t))
        t = time.perf_counter()
        pd = poisson(clean)
        rows.append(_row("Open3D Poisson (genfit's denoised cloud)", compare(pd, ref), time.perf_counter() - t))
    except ImportError:
        peers = False
    print(f"papercraft, seed {seed}: {n} points; denoise {t1 - t0:.1f} s ({rep.noise_before * 1000:.2f} -> "
          f"{rep.noise_after * 1000:.2f} mm), mesh {t2 - t1:.1f} s, regularize {t3 - t2:.1f} s; "
          f"{len(reg.planes)} planes, {len(reg.lines)} lines (truth: 18 visible faces, 28 sharp edges)")
    print(f"{'method':<42} {'s':>6} {'plane acc':>10} {'flatness':>9} {'edge acc':>9} {'edge std':>9}   (mm)")
    for r in rows:
        print(f"{r['method']:<42} {r['seconds']:6.1f} {r['plane_accuracy_m'] * 1000:10.3f} "
              f"{r['plane_flatness_m'] * 1000:9.3f} {r['edge_accuracy_m'] * 1000:9.3f} {r['edge_std_m'] * 1000:9.3f}")
    ratios = {}
    if peers:
        ours = rows[1]
        for peer in rows[2:]:
            ratios[peer["method"]] = {k: ours[k] / peer[k] for k in ("plane_accuracy_m", "plane_flatness_m",
                                                                      "edge_accuracy_m")}
            print(f"ratio to {peer['method']}: plane accuracy {ratios[peer['method']]['plane_accuracy_m']:.2f} "
                  f"(target <= 0.5), flatness {ratios[peer['method']]['plane_flatness_m']:.2f} (target <= 0.125), "
                  f"edges {ratios[peer['method']]['edge_accuracy_m']:.2f} (target <= 0.5)")
    else:
        print("Open3D not installed (the bench extra): Poisson rows skipped")
    return {"seed": seed, "points": n, "timing_s": {"denoise": t1 - t0, "mesh": t2 - t1, "regularize": t3 - t2,
                                                    "total": t3 - t0},
            "noise_m": {"before": rep.noise_before, "after": rep.noise_after}, "planes_found": len(reg.planes),
            "lines_found": len(reg.lines), "rows": rows, "ratios": ratios}


def main(n: int = 1_000_000, seeds=(0, 1)) -> dict:
    scans = [one_scan(n, s) for s in seeds]
    box = box_corner()
    if box:
        print(f"caixa.ply (real RGB-D box corner, {box['points']} points; noise {box['noise_before_m'] * 1000:.2f} -> "
              f"{box['noise_after_m'] * 1000:.2f} mm): the three largest planes")
        for run in box["runs"]:
            print(f"  {run['thresholds']} ({run['planes_found']} planes, {run['seconds']:.1f} s):")
            for p, r in zip(run["planes"], run["off_reference_deg"]):
                print(f"    n = ({p['normal'][0]:+.3f}, {p['normal'][1]:+.3f}, {p['normal'][2]:+.3f}), d = {p['offset']:.3f}, "
                      f"{p['area_m2']:.4f} m2, {r:.2f} deg from the nearest reference plane")
            print("    angles between them: " + ", ".join(f"{a:.1f}" for a in run["angles_deg"]) +
                  " deg (reference: 83.5, 87.0, 86.2)")
    out = {"scans": scans, "box_corner": box}
    write_result("papercraft", out)
    return out


if __name__ == "__main__":
    main()
