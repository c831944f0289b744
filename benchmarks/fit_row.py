"""End-to-end fit of the spine's column row (200k points, 1 cm noise, 20% outliers) over several
seeds, from the standard model's own bounds: success rate and time per fit.

Prints a table and writes benchmarks/results/fit_row.json.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from _common import write_result  # noqa: E402

from genfit.cloud import Cloud  # noqa: E402
from genfit.compiler.lower import compile_problem  # noqa: E402
from genfit.compiler.sample import synthetic_scan  # noqa: E402
from genfit.fit.run import FitConfig, fit  # noqa: E402
from genfit.load import load_model  # noqa: E402
from genfit.problem import ScanInfo  # noqa: E402

TRUTH = dict(count=[11], first=[-12.5, -7.5], last=[12.5, -7.5], radius=[0.4], base=[0.0], height=[8.0])


def main(seeds=range(10), n=200_000) -> dict:
    prog = load_model("stdlib:column_row")
    sampler = compile_problem(prog, ScanInfo((-1, -1, -1), (1, 1, 1)), sets=TRUTH)
    pts = synthetic_scan(sampler.parts(np.zeros(0)), n, 0.01, 0.2, np.random.default_rng(1))
    pb = compile_problem(prog, ScanInfo.of(pts), sets=dict(base=[0.0], height=[8.0]))
    cloud = Cloud(pts, "synthetic row", "", len(pts), 0)
    truth = [np.array([-12.5 + 2.5 * i, -7.5]) for i in range(11)]
    rows = []
    for seed in seeds:
        t = time.perf_counter()
        res = fit(pb, cloud, FitConfig(seed=seed))
        dt = time.perf_counter() - t
        p = res.instances[0].params
        ok = p["count"] == 11
        err = None
        if ok:
            f, l = np.array(p["first"]), np.array(p["last"])
            cs = [f + i / 10 * (l - f) for i in range(11)]
            err = min(max(np.linalg.norm(a - b) for a, b in zip(cs, truth)),
                      max(np.linalg.norm(a - b) for a, b in zip(cs[::-1], truth)))
        rows.append({"seed": seed, "count": int(p["count"]), "max_centre_error_mm": None if err is None else err * 1e3,
                     "radius_error_mm": abs(p["radius"] - 0.4) * 1e3, "fit_s": dt,
                     "search_s": res.timing["search_s"], "polish_s": res.timing["polish_s"],
                     "success": bool(ok and err < 0.005 and abs(p["radius"] - 0.4) < 0.002)})
    print(f"{'seed':>4} {'count':>5} {'centre mm':>10} {'radius mm':>10} {'fit s':>7} {'search s':>9} {'polish s':>9} ok")
    for r in rows:
        ce = "-" if r["max_centre_error_mm"] is None else f"{r['max_centre_error_mm']:.2f}"
        print(f"{r['seed']:>4} {r['count']:>5} {ce:>10} {r['radius_error_mm']:>10.2f} {r['fit_s']:>7.1f} "
              f"{r['search_s']:>9.1f} {r['polish_s']:>9.1f} {'yes' if r['success'] else 'NO'}")
    ok = sum(r["success"] for r in rows)
    print(f"{ok}/{len(rows)} seeds within 5 mm (centres) and 2 mm (radius); median fit "
          f"{np.median([r['fit_s'] for r in rows]):.1f} s")
    return {"benchmark": "fit_row", "points": n, "rows": rows, "successes": ok}


if __name__ == "__main__":
    write_result("fit_row", main())
