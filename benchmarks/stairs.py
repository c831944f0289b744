"""Issue 4's stairway scene (examples/stairway/generate.py): two flights at 30 and 120 deg, 5 mm
noise, 20% outliers, 55k points on the flights. `stdlib:stairway --instances auto` from the
standard model's bounds must find both, once each, with their step counts. Three scans (seeds);
per flight the errors of rise, going, heading, origin and width, and the wall time of the fit.
Prints a table and writes benchmarks/results/stairs.json.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from _common import write_result  # noqa: E402
from examples import load_example  # noqa: E402
from genfit.cloud import Cloud  # noqa: E402
from genfit.compiler.lower import compile_problem  # noqa: E402
from genfit.fit.run import FitConfig, fit  # noqa: E402
from genfit.load import load_model  # noqa: E402
from genfit.problem import ScanInfo  # noqa: E402

gen = load_example("stairway")


def one(seed: int) -> dict:
    pts = gen.flights_points(seed=seed)
    pb = compile_problem(load_model("stdlib:stairway"), ScanInfo.of(pts))
    t = time.perf_counter()
    res = fit(pb, Cloud(pts, f"flights seed {seed}", "", len(pts), 0), FitConfig(noise=0.005, instances="auto", seed=seed))
    wall = time.perf_counter() - t
    flights, used = [], set()
    for truth in gen.FLIGHTS:
        o = np.asarray(truth["origin"])
        best = min((i for i in range(len(res.instances)) if i not in used),
                   key=lambda i: np.linalg.norm(np.asarray(res.instances[i].params["origin"]) - o), default=None)
        if best is None or np.linalg.norm(np.asarray(res.instances[best].params["origin"]) - o) > 0.5:
            flights.append({"found": False})
            continue
        used.add(best)
        p = res.instances[best].params
        flights.append({"found": True, "steps": int(p["steps"]), "steps_true": truth["steps"][0],
                        "rise_err_mm": abs(p["rise"] - truth["rise"][0]) * 1000,
                        "going_err_mm": abs(p["going"] - truth["going"][0]) * 1000,
                        "heading_err_deg": abs((math.degrees(p["heading"] - truth["heading"][0]) + 180) % 360 - 180),
                        "origin_err_mm": float(np.linalg.norm(np.asarray(p["origin"]) - o)) * 1000,
                        "width_err_mm": abs(p["width"] - truth["width"][0]) * 1000})
    return {"seed": seed, "points": len(pts), "instances": len(res.instances), "spurious": len(res.instances) - len(used),
            "flights": flights, "wall_s": wall}


def main(seeds=(0, 1, 2)) -> dict:
    runs = [one(s) for s in seeds]
    print("two flights of stairs (30 and 120 deg), stdlib:stairway --instances auto")
    print(f"{'seed':>4} {'flight':>6} {'steps':>7} {'rise mm':>8} {'going mm':>9} {'head deg':>9} {'origin mm':>10} "
          f"{'width mm':>9} {'wall s':>7}")
    for r in runs:
        for k, f in enumerate(r["flights"]):
            if not f["found"]:
                print(f"{r['seed']:>4} {'AB'[k]:>6}   not found")
                continue
            print(f"{r['seed']:>4} {'AB'[k]:>6} {f['steps']:>3}/{f['steps_true']:<3} {f['rise_err_mm']:8.2f} "
                  f"{f['going_err_mm']:9.2f} {f['heading_err_deg']:9.3f} {f['origin_err_mm']:10.1f} "
                  f"{f['width_err_mm']:9.1f} {r['wall_s']:7.1f}")
    ok = sum(all(f["found"] and f["steps"] == f["steps_true"] for f in r["flights"]) and r["spurious"] == 0 for r in runs)
    print(f"{ok}/{len(runs)} scans: both flights found with their step counts, nothing spurious; "
          f"median wall {np.median([r['wall_s'] for r in runs]):.1f} s")
    return {"benchmark": "stairs", "runs": runs, "all_right": ok}


if __name__ == "__main__":
    write_result("stairs", main())
