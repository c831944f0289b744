"""Randomised families of scenes, each fitted by genfit and by CGAL's Efficient RANSAC in the same
run: success rate, errors and time per family. Prints a table and writes
benchmarks/results/corpus.json.

    python benchmarks/corpus.py [--family lidar] [-n 20] [--seed 0]

Families:
- lidar: spinning-LiDAR sweeps (16/32/64 beams at random) of random rooms with a sphere target,
  two boxes and a pipe (examples/lidar), range noise 0.5-3 cm. genfit: `stdlib:sphere` with the
  standard model's bounds (the radius 1 mm .. the scan's diagonal), noise estimated. Right: the
  target found with its centre and radius within 2 cm and 3 standard errors of the truth (the
  larger), exit 0. CGAL: planes, spheres, cylinders and cones on normals from 64 neighbours
  (its usual 12 see one ring of the sweep), epsilon 3 range noises; right when one of its
  spheres has centre and radius within the same tolerance.
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import write_result  # noqa: E402
from examples import load_example  # noqa: E402

TOL = 0.02  # m: the lidar family's stated tolerance on the sphere's centre and radius
_SPHERE = re.compile(r"sphere center: \(([^)]*)\) radius:\s*([-0-9.e+]+)")


def _genfit(model: str, cloud: Path, out: Path, extra=()) -> tuple[int, dict | None, float, str]:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "genfit", "fit", model, str(cloud), "-o", str(out), "--no-step",
                        "--seed", "0", *extra], capture_output=True, text=True, timeout=900)
    wall = time.perf_counter() - t0
    res = json.loads((out / "result.json").read_text()) if (out / "result.json").exists() else None
    return r.returncode, res, wall, r.stderr.strip().splitlines()[-1] if r.stderr.strip() else ""


def _cgal_spheres(cloud: Path, eps: float) -> tuple[list[tuple[np.ndarray, float]], float] | dict:
    try:
        from CGAL.CGAL_Point_set_3 import Point_set_3
        from CGAL.CGAL_Point_set_processing_3 import pca_estimate_normals
        from CGAL.CGAL_Shape_detection import efficient_RANSAC
    except Exception as e:  # the bench extra is optional
        return {"not_run": f"{type(e).__name__}: {e}"}
    t0 = time.perf_counter()
    ps = Point_set_3(str(cloud))
    ps.add_normal_map()
    pca_estimate_normals(ps, 64)
    shapes = efficient_RANSAC(ps, ps.add_int_map("shape"), planes=True, spheres=True, cylinders=True, cones=True,
                              epsilon=eps, cluster_epsilon=0.3, normal_threshold=0.9, min_points=50)
    wall = time.perf_counter() - t0
    out = []
    for sh in shapes:
        m = _SPHERE.search(sh)
        if m:
            out.append((np.array(m.group(1).replace(",", " ").split(), float), float(m.group(2))))
    return out, wall


def lidar_scene(k: int, seed: int, d: Path) -> dict:
    lidar = load_example("lidar")
    rng = np.random.default_rng([seed, k])
    beams = int(rng.choice([16, 32, 64]))
    noise = float(rng.uniform(0.005, 0.03))
    truth = lidar.scene(rng, beams)
    pts, owner, _ = lidar.sweep(truth, rng, beams, noise)
    from genfit.writers import write_cloud
    cloud = d / f"lidar{k}.ply"
    write_cloud(cloud, pts)
    sph = truth["objects"][0]
    c0, r0 = np.asarray(sph["center"]), sph["radius"]
    row = {"scene": k, "beams": beams, "noise_m": noise, "points": len(pts), "target_points": int((owner == 0).sum())}
    rc, res, wall, last = _genfit("stdlib:sphere", cloud, d / f"out{k}")
    row["genfit"] = g = {"exit": rc, "wall_s": wall}
    if res and res["instances"]:
        inst = res["instances"][0]
        c, r = np.asarray(inst["params"]["center"]), inst["params"]["radius"]
        se_c = np.asarray([s if s is not None else 0.0 for s in inst["stderr"]["center"]])
        se_r = inst["stderr"]["radius"] or 0.0
        g.update(center_err=float(np.linalg.norm(c - c0)), radius_err=float(abs(r - r0)),
                 noise_est=res["objective"]["noise"], warnings=res["status"].get("warnings", []),
                 source=res["settings"].get("sources", {}).get("instances", [{}])[0].get("source"))
        tol_c, tol_r = max(TOL, 3 * float(np.linalg.norm(se_c))), max(TOL, 3 * se_r)
        g["right"] = bool(rc == 0 and g["center_err"] <= tol_c and g["radius_err"] <= tol_r)
        g["silent_wrong"] = bool(not g["right"] and rc == 0 and not g["warnings"])
    else:
        g.update(right=False, message=last)
    cg = _cgal_spheres(cloud, 3 * noise)
    if isinstance(cg, dict):
        row["cgal"] = cg
    else:
        found, cwall = cg
        errs = [(float(np.linalg.norm(c - c0)), abs(r - r0)) for c, r in found]
        best = min(errs, key=lambda e: e[0] + e[1]) if errs else None
        row["cgal"] = {"wall_s": cwall, "spheres": len(found),
                       "center_err": best[0] if best else None, "radius_err": best[1] if best else None,
                       "right": bool(best and best[0] <= TOL and best[1] <= TOL)}
    return row


FAMILIES = {"lidar": lidar_scene}


def summary(rows: list[dict], who: str) -> dict:
    got = [r[who] for r in rows if "not_run" not in r[who]]
    if not got:
        return {"not_run": True}
    ok = [g for g in got if g.get("right")]
    ce = [g["center_err"] for g in got if g.get("center_err") is not None]
    return {"right": len(ok), "of": len(got), "rate": len(ok) / len(got),
            "silent_wrong": sum(bool(g.get("silent_wrong")) for g in got),
            "center_err_median_m": float(np.median(ce)) if ce else None,
            "center_err_worst_m": float(np.max(ce)) if ce else None,
            "wall_median_s": float(np.median([g["wall_s"] for g in got]))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--family", choices=sorted(FAMILIES), action="append")
    ap.add_argument("-n", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    out = {"machine": "2-core CPU", "date": time.strftime("%Y-%m-%d"), "n": a.n, "seed": a.seed, "families": {}}
    try:
        out["commit"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                       cwd=ROOT).stdout.strip()
    except OSError:
        pass
    for fam in a.family or sorted(FAMILIES):
        rows = []
        with tempfile.TemporaryDirectory() as d:
            for k in range(a.n):
                rows.append(FAMILIES[fam](k, a.seed, Path(d)))
                g, c = rows[-1]["genfit"], rows[-1]["cgal"]
                print(f"{fam} {k:3d}: genfit {'ok ' if g.get('right') else 'BAD'}{' (warned)' if g.get('warnings') else ''} exit {g['exit']} "
                      f"centre {g.get('center_err', float('nan')) * 1000:7.1f} mm  {g['wall_s']:5.1f} s | "
                      f"CGAL {'ok ' if c.get('right') else 'BAD'} "
                      f"centre {(c.get('center_err') or float('nan')) * 1000:7.1f} mm  {c.get('wall_s', float('nan')):5.1f} s",
                      flush=True)
        out["families"][fam] = {"genfit": summary(rows, "genfit"), "cgal": summary(rows, "cgal"), "scenes": rows}
    print(f"\n{'family':8s} {'who':7s} {'right':>7s} {'silent wrong':>12s} {'centre median':>14s} {'worst':>10s} {'wall median':>12s}")
    for fam, f in out["families"].items():
        for who in ("genfit", "cgal"):
            s = f[who]
            if s.get("not_run"):
                print(f"{fam:8s} {who:7s} not run")
                continue
            print(f"{fam:8s} {who:7s} {s['right']:3d}/{s['of']:<3d} {s.get('silent_wrong', '-'):>12} "
                  f"{s['center_err_median_m'] * 1000:11.1f} mm "
                  f"{s['center_err_worst_m'] * 1000:7.1f} mm {s['wall_median_s']:9.1f} s")
    write_result("corpus", out)


if __name__ == "__main__":
    main()
