"""Are the reported standard errors right? Over R synthetic repetitions (new noise, outliers and
search seed each time) of the spine's column row and stairway, the share of fits where the true
value lies within +-2 stderr, per parameter (a calibrated stderr gives ~95%; the target is >= 90%).

    python benchmarks/uncertainty.py [--reps 50] [--points-row 50000] [--points-stairs 30000] [--only MODEL]

Prints a table and writes benchmarks/results/uncertainty.json.
"""
from __future__ import annotations

import argparse
import math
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
from genfit.diagnostics import FitFailure  # noqa: E402
from genfit.fit.run import FitConfig, fit  # noqa: E402
from genfit.load import load_model  # noqa: E402
from genfit.problem import ScanInfo  # noqa: E402

CASES = {
    "column_row": dict(truth=dict(count=[11], first=[-12.5, -7.5], last=[12.5, -7.5], radius=[0.4], base=[0.0],
                                  height=[8.0]), sets=dict(base=[0.0], height=[8.0]), noise=0.01, outliers=0.2),
    "stairway": dict(truth=dict(origin=[1.0, 2.0, 0.0], heading=[math.radians(30)], steps=[6], rise=[0.17],
                                going=[0.28], width=[1.2]), sets={}, noise=0.005, outliers=0.2),
}


def _components(name: str, case: dict, params: dict, stderr: dict) -> dict:
    """Continuous components as {label: (value, stderr)}, in the truth's orientation."""
    out = {}
    p, s = dict(params), dict(stderr)
    if name == "column_row":  # the row may come out reversed: first <-> last
        t = case["truth"]
        if np.linalg.norm(np.subtract(p["first"], t["last"])) < np.linalg.norm(np.subtract(p["first"], t["first"])):
            p["first"], p["last"], s["first"], s["last"] = p["last"], p["first"], s["last"], s["first"]
    for k, v in p.items():
        if k in ("count", "steps") or isinstance(v, bool) or k in case["sets"]:
            continue
        if isinstance(v, list):
            for i, (x, e) in enumerate(zip(v, s[k])):
                out[f"{k}[{i}]"] = (x, e)
        else:
            out[k] = (v, s[k])
    return out


def run_case(name: str, reps: int, n: int, case: dict | None = None) -> dict:
    """R repetitions of the standard model `name` (case: truth, sets, noise, outliers; CASES[name]
    by default), n points each."""
    case = case or CASES[name]
    prog = load_model(f"stdlib:{name}")
    sampler = compile_problem(prog, ScanInfo((-1, -1, -1), (1, 1, 1)), sets=case["truth"])
    truth = _components(name, case, {k: (v[0] if len(v) == 1 else v) for k, v in case["truth"].items()},
                        {k: (0.0 if len(v) == 1 else [0.0] * len(v)) for k, v in case["truth"].items()})
    hits = {k: 0 for k in truth}
    used, times, wrong, wrong_counts, failed = 0, [], 0, [], []
    z = {k: [] for k in truth}
    pb = None
    for r in range(reps):
        pts = synthetic_scan(sampler.parts(np.zeros(0)), n, case["noise"], case["outliers"], np.random.default_rng(1000 + r))
        # one problem for every repetition (bounds from the first scan's box; the others' differ by
        # their outliers' extremes): its kernels are traced once, not once per fit
        pb = pb or compile_problem(prog, ScanInfo.of(pts), sets=case["sets"])
        t = time.perf_counter()
        try:
            res = fit(pb, Cloud(pts, name, "", len(pts), 0), FitConfig(seed=r))
        except FitFailure as e:  # a search failure too, not a stderr question
            times.append(time.perf_counter() - t)
            failed.append({"rep": r, "message": str(e).splitlines()[0]})
            continue
        times.append(time.perf_counter() - t)
        inst = res.instances[0]
        if inst.params.get("count", inst.params.get("steps")) != case["truth"].get("count", case["truth"].get("steps"))[0]:
            wrong += 1  # a wrong count is a search failure, not a stderr question
            wrong_counts.append(inst.params.get("count", inst.params.get("steps")))
            continue
        got = _components(name, case, inst.params, inst.stderr)
        used += 1
        for k, (x0, _) in truth.items():
            x, e = got[k]
            d = x - x0
            if k == "heading":
                d = (d + math.pi) % (2 * math.pi) - math.pi
            ok = e is not None and np.isfinite(e) and e > 0 and abs(d) <= 2 * e
            hits[k] += int(ok)
            if e:
                z[k].append(d / e)
    rows = [{"parameter": k, "within_2se": hits[k] / max(used, 1),
             "rms_z": float(np.sqrt(np.mean(np.square(z[k])))) if z[k] else None,
             "mean_z": float(np.mean(z[k])) if z[k] else None} for k in truth]  # a bias shows in the mean
    return {"model": name, "reps": reps, "points": n, "used": used, "wrong_count": wrong, "wrong_counts": wrong_counts,
            "failed": failed,
            "median_fit_s": float(np.median(times)), "parameters": rows,
            "worst_within_2se": min(r["within_2se"] for r in rows)}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=50)
    ap.add_argument("--points-row", type=int, default=50_000)
    ap.add_argument("--points-stairs", type=int, default=30_000)
    ap.add_argument("--only", choices=sorted(CASES), default=None)
    a = ap.parse_args(argv)
    sizes = {"column_row": a.points_row, "stairway": a.points_stairs}
    out = [run_case(name, a.reps, sizes[name]) for name in CASES if a.only in (None, name)]
    print(f"{'model':>11} {'parameter':>10} {'within 2 se':>11} {'rms z':>6}")
    for c in out:
        for r in c["parameters"]:
            rz = "-" if r["rms_z"] is None else f"{r['rms_z']:.2f}"
            print(f"{c['model']:>11} {r['parameter']:>10} {r['within_2se']:>11.0%} {rz:>6}")
        print(f"{c['model']:>11}: {c['used']}/{c['reps']} fits with the right count ({len(c['failed'])} found nothing), "
              f"worst parameter {c['worst_within_2se']:.0%} within 2 se, median fit {c['median_fit_s']:.1f} s")
    return {"benchmark": "uncertainty", "cases": out}


if __name__ == "__main__":
    write_result("uncertainty", main())
