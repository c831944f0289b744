"""The synthetic temple (examples/temple: 28 columns, platform, roof, 1 cm noise, 5% outliers) at
N = 100k, 1M, 2M points, with peers in the same run on the same cloud:

  objective : one evaluation of an 11-column row at the solution: genfit over every point (JAX,
              nearest-instance lookup; native kernels); genfit grid-culled (fit.grid: the model
              at the occupied cells' centres, then the points of the cells kept, summed where
              they lie, the rest counting 1 each; and with those points gathered first, as the
              fitter did before session 15); the points within 5 sigma alone (what a polish
              evaluates while its near set holds); numpy over every point (nearest column)
  growth    : the same row's evaluation on the scene cut to the north row (y > 3.75 m) and on the
              whole temple, at equal density: how each evaluation grows with the scene
  fit row   : `stdlib:column_row` with base and height set, from the standard bounds otherwise,
              several seeds: wall time, count, worst centre and radius error against the nearer
              long row
  plane     : the dominant plane, genfit `stdlib:plane --noise 0.01` (5 seeds: median, min-max
              and first wall time) against Open3D's RANSAC `segment_plane(0.03, 3, 1000)` (bench
              extra, 2 runs; skipped when Open3D is missing): wall time and angle from +z (every
              large face of the temple is horizontal)
  column    : at 1M points, one column cropped (the north row's middle: points within 1 m of its
              axis, z 1.5-9.5 m): genfit `stdlib:cylinder` from its own bounds, pyransac3d
              `Cylinder` (bench extra; thresh 3 cm, 1000 iterations) and scipy `least_squares`
              (soft_l1, f_scale 2 cm) from a rough start (5 cm off, radius 0.45 m): centre error
              at mid-height, radius error, time
  scene     : at 1M points, every column: genfit `stdlib:column_row --instances auto` (base and
              height set) against CGAL's Efficient RANSAC (bench extra: `cgal`; normals by PCA
              over 12 neighbours, which it needs, then planes and cylinders at epsilon 3 cm):
              columns found, spurious ones, centre and radius errors, wall time

Prints tables and writes benchmarks/results/temple.json (with peak RSS).
"""
from __future__ import annotations

import re
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "examples" / "temple"))

from _common import write_result  # noqa: E402
from generate import ROWS, temple_points  # noqa: E402
from objective_speed import median_time  # noqa: E402

from genfit.cloud import Cloud  # noqa: E402
from genfit.compiler.lower import compile_problem  # noqa: E402
from genfit.fit.grid import CellGrid  # noqa: E402
from genfit.fit.objective import culled_value, make_objective, native_of  # noqa: E402
from genfit.fit.pool import dist_fn  # noqa: E402
from genfit.fit.run import FitConfig, fit  # noqa: E402
from genfit.jaxcfg import jnp  # noqa: E402
from genfit.load import load_model  # noqa: E402
from genfit.problem import ScanInfo  # noqa: E402

SIGMA = 0.012


def _row_errors(p) -> tuple[float, float]:
    """Worst centre error (m) against the nearer long row (either direction), radius error (m)."""
    f, l, k = np.array(p["first"]), np.array(p["last"]), int(p["count"])
    cs = [f + i / (k - 1) * (l - f) for i in range(k)]
    best = np.inf
    for name in ("north", "south"):
        a, b, n = ROWS[name]
        if n != k:
            continue
        truth = [np.array(a) + i / (n - 1) * (np.array(b) - np.array(a)) for i in range(n)]
        for order in (cs, cs[::-1]):
            best = min(best, max(float(np.linalg.norm(x - y)) for x, y in zip(order, truth)))
    return best, abs(p["radius"] - 0.4)


def objective_row(pts: np.ndarray, repeat: int = 5) -> dict:
    pb = compile_problem(load_model("stdlib:column_row"), ScanInfo.of(pts), sets=dict(base=[1.5], height=[8.0]))
    obj = make_objective(pb)
    a, b, _ = ROWS["north"]
    theta = np.array([11, *a, *b, 0.4])
    s2 = SIGMA ** 2
    P, w = jnp.asarray(pts), jnp.ones(len(pts))
    full = median_time(lambda: float(obj.kernel_value(theta, P, s2, w)), repeat)
    near = pts[np.asarray(pb.sqdistance(theta, pts)) < (5 * SIGMA) ** 2]
    Pn, wn = jnp.asarray(near), jnp.ones(len(near))
    culled = median_time(lambda: float(obj.kernel_value(theta, Pn, s2, wn)) + (len(pts) - len(near)), repeat)
    # the native kernels (compiler.native, float64 as the polish runs them), what `value` calls
    nat_full = median_time(lambda: obj.value(theta, pts, s2), repeat) if native_of(pb) else float("nan")
    nat_near = median_time(lambda: obj.value(theta, near, s2) + (len(pts) - len(near)), repeat) \
        if native_of(pb) else float("nan")
    # the search's kernel (float32) on the same near points: what a generation pays per candidate
    nat_near32 = median_time(lambda: float(obj.values(theta[None], near, s2, single=True)[0]), repeat) \
        if native_of(pb) else float("nan")
    ref = median_time(lambda: _numpy_row(pts, a, b, s2), repeat)
    v_full = float(obj.kernel_value(theta, P, s2, w))
    t0 = time.perf_counter()
    grid = CellGrid(pts)
    build = time.perf_counter() - t0
    grid_eval = median_time(lambda: _culled(grid, pb, obj, theta, s2), repeat)
    grid32 = median_time(lambda: _culled(grid, pb, obj, theta, s2, double=False), repeat)
    gathered = median_time(lambda: _gathered(grid, pb, obj, theta, s2), repeat)
    v_grid = _culled(grid, pb, obj, theta, s2)
    return {"genfit_full_ms": full * 1e3, "genfit_near_ms": culled * 1e3, "near_points": len(near),
            "native_full_ms": nat_full * 1e3, "native_near_ms": nat_near * 1e3, "native_near_f32_ms": nat_near32 * 1e3,
            "native_vs_full_rel": abs(obj.value(theta, pts, s2) - v_full) / v_full,
            "genfit_grid_ms": grid_eval * 1e3, "grid_f32_ms": grid32 * 1e3, "grid_gathered_ms": gathered * 1e3,
            "grid_build_s": build, "grid_cells": grid.n_cells,
            "grid_cell_m": grid.h, "numpy_ms": ref * 1e3, "ratio_numpy_full": ref / full,
            "ratio_numpy_near": ref / culled, "ratio_full_grid": full / grid_eval,
            "grid_vs_full_rel": abs(v_grid - v_full) / v_full}


def _culled(grid: CellGrid, pb, obj, theta, s2, double: bool = True) -> float:
    """One grid-culled evaluation (fit.objective.culled_value: the model at the cells' centres,
    then the kept cells' points summed where they lie; the rest count 1 each)."""
    v = culled_value(pb, theta, grid, s2, double=double)
    return _gathered(grid, pb, obj, theta, s2) if v is None else v


def _gathered(grid: CellGrid, pb, obj, theta, s2) -> float:
    """The same, the kept cells' points gathered first (grid.near), as before session 15."""
    nr = grid.near(dist_fn(pb, theta), 6 * np.sqrt(s2))
    return float(obj.value(theta, nr.points, s2)) + nr.n_far


def growth(pts: np.ndarray, repeat: int = 21) -> dict:
    """The north row's evaluation on the scene cut to that row and on the whole temple."""
    a, b, _ = ROWS["north"]
    theta = np.array([11, *a, *b, 0.4])
    s2 = SIGMA ** 2
    out = {}
    for name, cloud in (("one_row", pts[pts[:, 1] > 3.75]), ("four_rows", pts)):
        pb = compile_problem(load_model("stdlib:column_row"), ScanInfo.of(pts), sets=dict(base=[1.5], height=[8.0]))
        obj = make_objective(pb)
        P, w = jnp.asarray(cloud), jnp.ones(len(cloud))
        grid = CellGrid(cloud)
        out[name] = {"points": len(cloud),
                     "full_ms": 1e3 * median_time(lambda: float(obj.kernel_value(theta, P, s2, w)), repeat),
                     "grid_ms": 1e3 * median_time(lambda: _culled(grid, pb, obj, theta, s2), repeat)}
    out["full_growth"] = out["four_rows"]["full_ms"] / out["one_row"]["full_ms"]
    out["grid_growth"] = out["four_rows"]["grid_ms"] / out["one_row"]["grid_ms"]
    return out


def _numpy_row(pts, a, b, s2):
    """numpy peer: nearest column of the row, open tubes from z = 1.5 to 9.5."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    u = b - a
    i = np.clip(np.round((pts[:, :2] - a) @ u / (u @ u) * 10), 0, 10)
    c = a + (i / 10)[:, None] * u
    rho = np.hypot(pts[:, 0] - c[:, 0], pts[:, 1] - c[:, 1])
    z = pts[:, 2] - 1.5
    dz = np.maximum(np.maximum(-z, z - 8.0), 0.0)
    return float(np.sum(-np.expm1(-((rho - 0.4) ** 2 + dz ** 2) / s2)))


def fit_rows(pts: np.ndarray, seeds) -> list[dict]:
    pb = compile_problem(load_model("stdlib:column_row"), ScanInfo.of(pts), sets=dict(base=[1.5], height=[8.0]))
    cloud = Cloud(pts, "synthetic temple", "", len(pts), 0)
    out = []
    for seed in seeds:
        t = time.perf_counter()
        res = fit(pb, cloud, FitConfig(seed=seed))
        dt = time.perf_counter() - t
        p = res.instances[0].params
        ce, re = _row_errors(p)
        out.append({"seed": seed, "count": int(p["count"]), "centre_mm": ce * 1e3, "radius_mm": re * 1e3,
                    "fit_s": dt, "search_s": res.timing["search_s"], "polish_s": res.timing["polish_s"],
                    "ok": bool(ce < 5e-4 and re < 2e-4)})
    return out


def planes(pts: np.ndarray, runs: int = 5) -> dict:
    """genfit: `runs` fits (seeds 0..), the median wall time (the target's) and the first (which
    pays the plane's compiles at the first size); Open3D: two runs."""
    pb = compile_problem(load_model("stdlib:plane"), ScanInfo.of(pts))
    cloud = Cloud(pts, "synthetic temple", "", len(pts), 0)
    times, angles = [], []
    for seed in range(runs):
        t = time.perf_counter()
        res = fit(pb, cloud, FitConfig(noise=0.01, seed=seed))
        times.append(time.perf_counter() - t)
        n = np.asarray(res.instances[0].parts[0]["primitive"]["normal"])
        angles.append(float(np.degrees(np.arccos(min(1.0, abs(n[2]) / np.linalg.norm(n))))))
    g_s = float(np.median(times))
    out = {"genfit_s": g_s, "genfit_runs_s": times, "genfit_first_s": times[0],
           "genfit_angle_deg": float(np.max(angles))}
    try:
        import open3d as o3d
    except Exception as e:  # the bench extra is optional (Open3D also needs libusb-1.0 on Debian)
        out["open3d"] = f"not run: {type(e).__name__}: {e}"
        return out
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    o_times, o_angles = [], []
    for _ in range(2):
        t = time.perf_counter()
        model, _ = pc.segment_plane(0.03, 3, 1000)
        o_times.append(time.perf_counter() - t)
        m = np.asarray(model[:3])
        o_angles.append(float(np.degrees(np.arccos(min(1.0, abs(m[2]) / np.linalg.norm(m))))))
    out["open3d_s"], out["open3d_runs_s"] = float(np.median(o_times)), o_times
    out["open3d_angle_deg"] = float(np.min(o_angles))
    out["ratio_open3d_s"] = out["open3d_s"] / g_s
    return out


def true_columns(rows=None) -> np.ndarray:
    """(k, 2): the centres of the columns of `rows` (names of ROWS; all 28 by default)."""
    out = []
    for name, (a, b, n) in ROWS.items():
        if rows is not None and name not in rows:
            continue
        a, b = np.asarray(a, float), np.asarray(b, float)
        out += [a + i / max(n - 1, 1) * (b - a) for i in range(n)]
    return np.asarray(out)


def column_errors(found: list[tuple[np.ndarray, float]], match: float = 0.2, cols=None) -> dict:
    """found: (centre xy, radius) per reported column; each true column (cols, default all 28)
    takes its nearest report within `match` m; reports matching no column are spurious."""
    cols = true_columns() if cols is None else cols
    used, centre, radius = set(), [], []
    for c in cols:
        d = [float(np.linalg.norm(xy - c)) for xy, _ in found]
        j = int(np.argmin(d)) if d else -1
        if j >= 0 and d[j] < match:
            used.add(j)
            centre.append(d[j])
            radius.append(abs(found[j][1] - 0.4))
    out = {"columns": len(cols), "found": len(centre), "reported": len(found),
           "spurious": len([j for j in range(len(found)) if j not in used and
                            min(float(np.linalg.norm(found[j][0] - c)) for c in cols) >= match])}
    if centre:
        out.update({"centre_median_mm": 1e3 * float(np.median(centre)), "centre_max_mm": 1e3 * max(centre),
                    "radius_median_mm": 1e3 * float(np.median(radius)), "radius_max_mm": 1e3 * max(radius)})
    return out


def genfit_scene(pts: np.ndarray, cols=None, noise=None) -> dict:
    pb = compile_problem(load_model("stdlib:column_row"), ScanInfo.of(pts), sets=dict(base=[1.5], height=[8.0]))
    t = time.perf_counter()
    res = fit(pb, Cloud(pts, "synthetic temple", "", len(pts), 0), FitConfig(seed=0, instances="auto", noise=noise))
    wall = time.perf_counter() - t
    found = []
    for inst in res.instances:
        p = inst.params
        f, l, k = np.array(p["first"]), np.array(p["last"]), int(p["count"])
        found += [(f + i / max(k - 1, 1) * (l - f), p["radius"]) for i in range(k)]
    rows = [{"count": int(i.params["count"]), "first": i.params["first"], "last": i.params["last"],
             "radius": i.params["radius"], "inliers": i.inliers} for i in res.instances]
    return {"wall_s": wall, "rows": len(res.instances), "counts": [r["count"] for r in rows], "instances": rows,
            "auto_stop": res.settings.get("auto_stop"), "noise_m": res.objective["noise"],
            **column_errors(found, cols=cols)}


_CYL = re.compile(r"cylinder center: \(([^)]*)\) axis: \(([^)]*)\) radius:\s*([-0-9.e+]+)")


def cgal_scene(pts: np.ndarray) -> dict:
    """CGAL's Efficient RANSAC as its Python bindings are used (the points go in through a PLY
    file: inserting 1M points one by one from Python would dominate); each cylinder's axis taken
    at mid-column height (z = 5.5 m)."""
    try:
        from CGAL.CGAL_Point_set_3 import Point_set_3
        from CGAL.CGAL_Point_set_processing_3 import pca_estimate_normals
        from CGAL.CGAL_Shape_detection import efficient_RANSAC
    except Exception as e:  # the bench extra is optional
        return {"not_run": f"{type(e).__name__}: {e}"}
    from genfit.writers import write_cloud
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "temple.ply"
        write_cloud(path, pts)
        t0 = time.perf_counter()
        ps = Point_set_3(str(path))
        ps.add_normal_map()
        pca_estimate_normals(ps, 12)
        t1 = time.perf_counter()
        shapes = efficient_RANSAC(ps, ps.add_int_map("shape"), planes=True, cylinders=True, epsilon=0.03,
                                  cluster_epsilon=0.3, normal_threshold=0.9, min_points=max(200, len(pts) // 2000))
        t2 = time.perf_counter()
    found = []
    for sh in shapes:
        m = _CYL.search(sh)
        if not m:
            continue
        c, a, r = (np.array(m.group(1).replace(",", " ").split(), float),
                   np.array(m.group(2).replace(",", " ").split(), float), float(m.group(3)))
        if abs(a[2]) < 0.9:  # not a column (lying cylinders on the platform's edges)
            continue
        found.append(((c + a * (5.5 - c[2]) / a[2])[:2], r))
    return {"wall_s": t2 - t0, "normals_s": t1 - t0, "ransac_s": t2 - t1, "shapes": len(shapes),
            **column_errors(found)}


COLUMN = np.array([0.0, 7.5])  # the north row's middle column


def _axis_errors(point, axis, radius) -> tuple[float, float]:
    """Centre error at mid-height (z = 5.5 m) and radius error (m) of a fitted axis."""
    point, axis = np.asarray(point, float), np.asarray(axis, float)
    if abs(axis[2]) < 1e-9:
        return float("inf"), abs(radius - 0.4)
    at = point + axis * (5.5 - point[2]) / axis[2]
    return float(np.linalg.norm(at[:2] - COLUMN)), abs(float(radius) - 0.4)


def one_column(pts: np.ndarray) -> dict:
    crop = pts[(np.linalg.norm(pts[:, :2] - COLUMN, axis=1) < 1.0) & (pts[:, 2] > 1.5) & (pts[:, 2] < 9.5)]
    out = {"points": len(crop)}
    pb = compile_problem(load_model("stdlib:cylinder"), ScanInfo.of(crop))
    t = time.perf_counter()
    res = fit(pb, Cloud(crop, "one column", "", len(crop), 0), FitConfig(noise=0.01, seed=0))
    dt = time.perf_counter() - t
    prim = res.instances[0].parts[0]["primitive"]
    ce, re_ = _axis_errors(prim["base"], prim["axis"], prim["radius"])
    out["genfit"] = {"s": dt, "centre_mm": ce * 1e3, "radius_mm": re_ * 1e3}
    try:
        import pyransac3d
        t = time.perf_counter()
        r = pyransac3d.Cylinder().fit(crop, thresh=0.03, maxIteration=1000)
        dt = time.perf_counter() - t
        centre, axis, radius = (getattr(r, "center", None), getattr(r, "axis", None), getattr(r, "radius", None))
        if centre is None:  # older releases return a tuple
            centre, axis, radius = r[0], r[1], r[2]
        ce, re_ = _axis_errors(centre, axis, radius)
        out["pyransac3d"] = {"s": dt, "centre_mm": ce * 1e3, "radius_mm": re_ * 1e3}
    except Exception as e:  # the bench extra is optional
        out["pyransac3d"] = {"not_run": f"{type(e).__name__}: {e}"}
    from scipy.optimize import least_squares

    def resid(x):
        c, a = np.array([x[0], x[1], 0.0]), np.array([x[2], x[3], 1.0])
        a = a / np.linalg.norm(a)
        d = crop - c
        return np.linalg.norm(d - (d @ a)[:, None] * a, axis=1) - x[4]
    t = time.perf_counter()
    sol = least_squares(resid, [COLUMN[0] + 0.05, COLUMN[1] - 0.05, 0.0, 0.0, 0.45], loss="soft_l1", f_scale=0.02)
    dt = time.perf_counter() - t
    a = np.array([sol.x[2], sol.x[3], 1.0])
    ce, re_ = _axis_errors([sol.x[0], sol.x[1], 0.0], a / np.linalg.norm(a), sol.x[4])
    out["least_squares"] = {"s": dt, "centre_mm": ce * 1e3, "radius_mm": re_ * 1e3}
    return out


def main(sizes=(100_000, 1_000_000, 2_000_000), seeds=range(3), seeds_at_max=range(10)) -> dict:
    """seeds_at_max: the row fit's seeds at the largest size (the target: 10/10 at 2M)."""
    rows, grown, scene, column = [], None, None, None
    for n in sizes:
        pts = temple_points(n)
        rows.append({"points": n, "objective": objective_row(pts),
                     "fit_row": fit_rows(pts, seeds_at_max if n == max(sizes) else seeds),
                     "plane": planes(pts)})
        if n == max(sizes):
            grown = growth(pts)
        if n == 1_000_000:
            scene = {"genfit": genfit_scene(pts), "cgal": cgal_scene(pts)}
            column = one_column(pts)
    print("one evaluation at the solution (ms): XLA over every point / the near points; native (float64)"
          " over every point / the near points, and float32 (the search's kernel) on the near points; "
          "grid-culled (native, the kept cells summed in place) in float64 and float32, and with their points "
          "gathered first; numpy")
    print(f"{'points':>9} {'xla full':>8} {'xla near':>8} {'nat full':>8} {'nat near':>8} {'f32 near':>8} {'grid':>8} "
          f"{'grid f32':>8} {'gathered':>8} "
          f"{'numpy':>9} {'numpy/nat':>9} {'near pts':>9} {'cells':>7} {'build s':>7} {'grid rel':>8} {'nat rel':>8}")
    for r in rows:
        o = r["objective"]
        print(f"{r['points']:>9} {o['genfit_full_ms']:>8.2f} {o['genfit_near_ms']:>8.2f} {o['native_full_ms']:>8.2f} "
              f"{o['native_near_ms']:>8.3f} {o['native_near_f32_ms']:>8.3f} {o['genfit_grid_ms']:>8.2f} "
              f"{o['grid_f32_ms']:>8.2f} {o['grid_gathered_ms']:>8.2f} {o['numpy_ms']:>9.1f} "
              f"{o['numpy_ms'] / o['native_full_ms']:>9.1f} {o['near_points']:>9} {o['grid_cells']:>7} "
              f"{o['grid_build_s']:>7.2f} {o['grid_vs_full_rel']:>8.1e} {o['native_vs_full_rel']:>8.1e}")
    g = grown
    print(f"\ngrowth at {max(sizes)} points, one row -> four rows at equal density "
          f"({g['one_row']['points']} -> {g['four_rows']['points']} points): full scan "
          f"{g['one_row']['full_ms']:.2f} -> {g['four_rows']['full_ms']:.2f} ms ({g['full_growth']:.2f}x), grid "
          f"{g['one_row']['grid_ms']:.2f} -> {g['four_rows']['grid_ms']:.2f} ms ({g['grid_growth']:.2f}x; target <= 1.3x)")
    print(f"\n{'points':>9} {'seed':>4} {'count':>5} {'centre mm':>9} {'radius mm':>9} {'fit s':>6} {'search s':>8} ok")
    for r in rows:
        for f in r["fit_row"]:
            print(f"{r['points']:>9} {f['seed']:>4} {f['count']:>5} {f['centre_mm']:>9.2f} {f['radius_mm']:>9.3f} "
                  f"{f['fit_s']:>6.1f} {f['search_s']:>8.1f} {'yes' if f['ok'] else 'NO'}")
    for r in rows:
        fr = r["fit_row"]
        print(f"{r['points']:>9}: {sum(f['ok'] for f in fr)}/{len(fr)} seeds within 0.5 mm (centres) and 0.2 mm "
              f"(radius); fit median {np.median([f['fit_s'] for f in fr]):.1f} s, min-max "
              f"{min(f['fit_s'] for f in fr):.1f}-{max(f['fit_s'] for f in fr):.1f} s (target <= 1.5 s)")
    print("\nthe dominant plane: genfit's median of 5 fits (min-max; the first, which compiles at the first size) and "
          "its worst angle; Open3D's median of 2 runs and its best angle (target: genfit <= 0.5 s, angle below Open3D's)")
    print(f"{'points':>9} {'genfit s':>8} {'min-max':>11} {'first':>6} {'angle deg':>10} {'open3d s':>8} {'angle deg':>10} "
          f"{'o3d/genfit':>10}")
    for r in rows:
        p = r["plane"]
        o3 = (f"{p['open3d_s']:>8.2f} {p['open3d_angle_deg']:>10.4f} {p['ratio_open3d_s']:>10.2f}"
              if "open3d_s" in p else p["open3d"])
        print(f"{r['points']:>9} {p['genfit_s']:>8.2f} {min(p['genfit_runs_s']):>5.2f}-{max(p['genfit_runs_s']):<5.2f} "
              f"{p['genfit_first_s']:>6.2f} {p['genfit_angle_deg']:>10.4f} {o3}")
    if scene is not None:
        print(f"\nevery column at 1M points ({scene['genfit']['columns']} columns):")
        print(f"{'':>8} {'found':>5} {'spurious':>8} {'centre med/max mm':>18} {'radius med/max mm':>18} {'wall s':>7}")
        for name in ("genfit", "cgal"):
            r = scene[name]
            if "not_run" in r:
                print(f"{name:>8} not run: {r['not_run']}")
                continue
            print(f"{name:>8} {r['found']:>5} {r['spurious']:>8} "
                  f"{r.get('centre_median_mm', float('nan')):>8.2f}/{r.get('centre_max_mm', float('nan')):<8.2f} "
                  f"{r.get('radius_median_mm', float('nan')):>9.2f}/{r.get('radius_max_mm', float('nan')):<8.2f} "
                  f"{r['wall_s']:>7.1f}")
        if "wall_s" in scene["cgal"]:
            scene["ratio_genfit_cgal_wall"] = scene["genfit"]["wall_s"] / scene["cgal"]["wall_s"]
            print(f"genfit / CGAL wall time: {scene['ratio_genfit_cgal_wall']:.2f} (target <= 0.5; CGAL's includes "
                  f"normals {scene['cgal']['normals_s']:.1f} s)")
    if column is not None:
        print(f"\none column at 1M points ({column['points']} points in the crop):")
        for name in ("genfit", "pyransac3d", "least_squares"):
            r = column[name]
            print(f"{name:>14} " + (f"not run: {r['not_run']}" if "not_run" in r else
                                    f"centre {r['centre_mm']:8.2f} mm, radius {r['radius_mm']:8.2f} mm, {r['s']:.2f} s"))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\npeak RSS of the whole benchmark: {rss:.0f} MB")
    return {"benchmark": "temple", "sigma": SIGMA, "rows": rows, "growth": grown, "scene": scene,
            "column": column, "peak_rss_mb": rss}


if __name__ == "__main__":
    write_result("temple", main())
