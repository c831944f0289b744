"""The whole-colonnade model `stdlib:temple` on the synthetic temple (examples/temple: 28 columns,
platform, roof, 1 cm noise, 5% outliers), one fit per run, through its rows (fit.compose):

  given  : base and height set (what `column_row` needs too), every other parameter from the
           model's bounds; several seeds
  free   : nothing set at all (the height then runs on into the roof slab: a taller tube always
           explains more of it; the counts and the plan are what is checked)
  plain  : base and height set, the composed search switched off (the search over all the
           temple's parameters on the scan, as before): the baseline in the same run, same seeds

at 200k and 1M points (the same scene, sampled anew); and

  theseus: the Theseus-like survey at 1M points (examples/temple/generate.py --theseus: seen from
           an arc only, 3 cm noise, 30% outliers, the east short row missing whole), base and
           height given, seed 0: the rows found are three, the temple's counts still 11 and 5

Each row: counts (long, short; truth 11, 5), worst plan error (centre, length, width; mm),
heading error, radius, margin and plinth errors, fit time. Prints a table and writes
benchmarks/results/temple_model.json.

    python benchmarks/temple_model.py [--points 200000,1000000] [--seeds 3]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "examples" / "temple"))

from _common import write_result  # noqa: E402
from generate import TRUTH, temple_points, theseus_points  # noqa: E402

from genfit.cloud import Cloud  # noqa: E402
from genfit.compiler.lower import compile_problem  # noqa: E402
from genfit.fit.run import FitConfig, fit  # noqa: E402
from genfit.load import load_model  # noqa: E402
from genfit.problem import ScanInfo  # noqa: E402


def one(pts: np.ndarray, sets: dict, seed: int, compose: bool = True) -> dict:
    pb = compile_problem(load_model("stdlib:temple"), ScanInfo.of(pts), sets=sets)
    t = time.perf_counter()
    res = fit(pb, Cloud(pts, "synthetic temple", "", len(pts), 0),
              FitConfig(seed=seed, extra={} if compose else {"compose": False}))
    wall = time.perf_counter() - t
    p = res.instances[0].params
    plan = max(float(np.linalg.norm(np.subtract(p["center"], TRUTH["center"]))),
               abs(p["length"] - TRUTH["length"]), abs(p["width"] - TRUTH["width"]))
    return {"seed": seed, "set": sorted(sets), "composed": res.objective["history"][0].get("stage") == "composed",
            "long": p["long"], "short": p["short"], "counts_ok": (p["long"], p["short"]) == (11, 5),
            "plan_mm": 1000 * plan, "heading_deg": float(np.degrees(abs(p["heading"] - TRUTH["heading"]))),
            "radius_mm": 1000 * abs(p["radius"] - TRUTH["radius"]),
            "margin_mm": 1000 * float(np.max(np.abs(np.subtract(p["margin"], TRUTH["margin"])))),
            "plinth_mm": 1000 * abs(p["plinth"] - TRUTH["plinth"]), "height_m": p["height"],
            "objective": res.objective["value"], "fit_s": wall}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", default="200000,1000000")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--theseus", type=int, default=1_000_000, help="points of the Theseus-like case (0: none)")
    a = ap.parse_args(argv)
    given = {"base": [1.5], "height": [8.0]}
    runs = []
    for n in (int(v) for v in a.points.split(",")):
        pts = temple_points(n)
        runs += [dict(points=n, case="given", **one(pts, given, s)) for s in range(a.seeds)]
        runs.append(dict(points=n, case="free", **one(pts, {}, 0)))
        runs += [dict(points=n, case="plain", **one(pts, given, s, compose=False)) for s in range(a.seeds)]
    if a.theseus:
        runs.append(dict(points=a.theseus, case="theseus", **one(theseus_points(a.theseus), given, 0)))
    print("stdlib:temple on the synthetic temple (truth: long 11, short 5)")
    print(f"{'points':>8} {'case':>6} {'seed':>4} {'long':>4} {'short':>5} {'plan mm':>8} {'heading deg':>11} "
          f"{'radius mm':>9} {'margin mm':>9} {'plinth mm':>9} {'height m':>8} {'objective':>10} {'fit s':>6}")
    for r in runs:
        print(f"{r['points']:>8} {r['case']:>6} {r['seed']:>4} {r['long']:>4} {r['short']:>5} {r['plan_mm']:>8.2f} "
              f"{r['heading_deg']:>11.5f} {r['radius_mm']:>9.3f} {r['margin_mm']:>9.2f} {r['plinth_mm']:>9.2f} "
              f"{r['height_m']:>8.3f} {r['objective']:>10.0f} {r['fit_s']:>6.1f}")
    for case in ("given", "free", "plain", "theseus"):
        rs = [r for r in runs if r["case"] == case]
        if not rs:
            continue
        print(f"{case}: counts right in {sum(r['counts_ok'] for r in rs)} of {len(rs)} fits, "
              f"median fit {np.median([r['fit_s'] for r in rs]):.1f} s")
    return {"benchmark": "temple_model", "runs": runs}


if __name__ == "__main__":
    write_result("temple_model", main())
