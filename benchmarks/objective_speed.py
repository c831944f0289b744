"""Objective cost on an 11-column row (paper 1's colonnade, 1 cm noise, 20% outliers) against a
plain numpy peer, at several cloud sizes, in the same run.

  genfit      : the compiled JAX objective (nearest-instance lookup for the row, f64, jit)
  numpy-min   : numpy f64, minimum over the 11 open cylinders, then the robust sum
  numpy-near  : numpy f64, the nearest column only (the peer a careful user would write)

Prints a table and writes benchmarks/results/objective_speed.json. Timings are medians of
`repeat` calls after one warm-up; the ratio column is numpy-min / genfit.
"""
from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from _common import write_result  # noqa: E402

from genfit.compiler.lower import compile_problem  # noqa: E402
from genfit.compiler.sample import synthetic_scan  # noqa: E402
from genfit.fit.objective import make_objective  # noqa: E402
from genfit.load import load_model  # noqa: E402
from genfit.problem import ScanInfo  # noqa: E402

TRUTH = dict(count=[11], first=[-12.5, -7.5], last=[12.5, -7.5], radius=[0.4], base=[0.0], height=[8.0])
SIGMA = 0.012


def numpy_min(points, centres, r, h, s2):
    d2 = np.full(len(points), np.inf)
    for c in centres:
        rho = np.hypot(points[:, 0] - c[0], points[:, 1] - c[1])
        z = points[:, 2]
        dz = np.maximum(np.maximum(-z, z - h), 0.0)
        d2 = np.minimum(d2, (rho - r) ** 2 + dz ** 2)
    return float(np.sum(-np.expm1(-d2 / s2)))


def numpy_near(points, first, last, k, r, h, s2):
    u = last - first
    i = np.clip(np.round((points[:, :2] - first) @ u / (u @ u) * (k - 1)), 0, k - 1)
    c = first + (i / (k - 1))[:, None] * u
    rho = np.hypot(points[:, 0] - c[:, 0], points[:, 1] - c[:, 1])
    z = points[:, 2]
    dz = np.maximum(np.maximum(-z, z - h), 0.0)
    return float(np.sum(-np.expm1(-((rho - r) ** 2 + dz ** 2) / s2)))


def median_time(fn, repeat):
    fn()
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def main(sizes=(100_000, 1_000_000), repeat=5) -> dict:
    prog = load_model("stdlib:column_row")
    sampler = compile_problem(prog, ScanInfo((-1, -1, -1), (1, 1, 1)), sets=TRUTH)
    rows = []
    for n in sizes:
        pts = synthetic_scan(sampler.parts(np.zeros(0)), n, 0.01, 0.2, np.random.default_rng(0))
        pb = compile_problem(prog, ScanInfo.of(pts), sets=dict(base=[0.0], height=[8.0]))
        obj = make_objective(pb)
        theta = np.array([11, -12.5, -7.5, 12.5, -7.5, 0.4])
        first, last = np.array([-12.5, -7.5]), np.array([12.5, -7.5])
        centres = [first + i / 10 * (last - first) for i in range(11)]
        s2 = SIGMA ** 2
        import jax.numpy as jnp
        P = jnp.asarray(pts)
        w = jnp.ones(len(pts))
        g = median_time(lambda: float(obj.kernel_value(theta, P, s2, w)), repeat)
        vals = {"genfit": float(obj.kernel_value(theta, P, s2, w)),
                "numpy-min": numpy_min(pts, centres, 0.4, 8.0, s2),
                "numpy-near": numpy_near(pts, first, last, 11, 0.4, 8.0, s2)}
        a = median_time(lambda: numpy_min(pts, centres, 0.4, 8.0, s2), repeat)
        b = median_time(lambda: numpy_near(pts, first, last, 11, 0.4, 8.0, s2), repeat)
        agree = max(abs(v - vals["genfit"]) / max(abs(vals["genfit"]), 1.0) for v in vals.values())
        rows.append({"points": n, "genfit_ms": g * 1e3, "numpy_min_ms": a * 1e3, "numpy_near_ms": b * 1e3,
                     "ratio_numpy_min": a / g, "ratio_numpy_near": b / g, "max_rel_disagreement": agree})
    print(f"{'points':>10} {'genfit ms':>10} {'numpy-min ms':>13} {'numpy-near ms':>14} {'min/genfit':>11} "
          f"{'near/genfit':>12} {'agree':>9}")
    for r in rows:
        print(f"{r['points']:>10} {r['genfit_ms']:>10.2f} {r['numpy_min_ms']:>13.2f} {r['numpy_near_ms']:>14.2f} "
              f"{r['ratio_numpy_min']:>11.1f} {r['ratio_numpy_near']:>12.1f} {r['max_rel_disagreement']:>9.1e}")
    out = {"benchmark": "objective_speed", "model": "stdlib:column_row (11 columns)", "sigma": SIGMA,
           "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
           "rows": rows}
    return out


if __name__ == "__main__":
    write_result("objective_speed", main())
