"""Paper 2's case: a ridge template matched to a region of ~1150 points of a 130 mm part
(examples/ridge), from random poses, with both metrics; one evaluation's cost; the sparse case.

    python benchmarks/ridge.py [--seeds 5]

Targets (issue 5): w and h within 0.05 mm, position within 0.1 mm, orientation within 0.2 deg,
mean model-to-data distance at the noise level (paper 2: e = 0.31 mm), one evaluation <= 1 ms
(paper 2: ~4 s), the whole fit <= 10 s. The sparse case (230 data, 70 template points) reports
which parameters the data still determine. Runs `genfit fit` as a user would (the fit's own
time is result.json's timing.total_s; wall adds start-up and writing).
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

TOL = {"w_mm": 0.05, "h_mm": 0.05, "position_mm": 0.1, "rotation_deg": 0.2}


def errors(params: dict, truth: dict) -> dict:
    """Errors against the truth, allowing the ridge's half-turn symmetry (c1 at the far end)."""
    pl = np.asarray(params["place"])
    Rt, Rf = Rotation.from_rotvec(truth["rotvec"]), Rotation.from_rotvec(pl[3:])
    alt = (Rt * Rotation.from_euler("z", 180, degrees=True),
           np.asarray(truth["c1"]) + Rt.apply([truth["length"], 0, 0]))
    pos, rot = min((float(np.linalg.norm(pl[:3] - c) * 1000), float(np.degrees((Rf.inv() * R).magnitude())))
                   for R, c in ((Rt, np.asarray(truth["c1"])), alt))
    return {"w_mm": abs(params["w"] - truth["w"]) * 1000, "h_mm": abs(params["h"] - truth["h"]) * 1000,
            "position_mm": pos, "rotation_deg": rot}


def fit(part: Path, roi: Path, out: Path, *extra) -> tuple[dict, float]:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "genfit", "fit", "stdlib:ridge", str(part), "--roi-points", str(roi),
                        "--noise", "0.02mm", "-o", str(out), "--no-step", *extra], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"genfit fit failed: {r.stderr[-2000:]}")
    return json.loads((out / "result.json").read_text()), wall


def evaluation_ms(part: Path, roi: Path, result: dict) -> dict:
    """One evaluation of each metric at the optimum, median of 200 (in-process)."""
    from plyfile import PlyData

    from genfit.compiler.lower import compile_problem
    from genfit.fit.freeform import _pad, data_surface, make_model_to_data
    from genfit.jaxcfg import jax, jnp
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    v = PlyData.read(str(part))["vertex"]
    pts = np.c_[v["x"], v["y"], v["z"]][np.loadtxt(roi, int)]
    origin = np.asarray(result["cloud"]["offset"])
    pb = compile_problem(load_model("stdlib:ridge"), ScanInfo.of(pts), {}, {}, origin=tuple(origin))
    p = result["instances"][0]["params"]
    theta = jnp.asarray(np.r_[p["place"], p["a"], p["w"], p["h"]])
    x = pts - origin
    rows, mask = _pad(data_surface(x))
    m2d = make_model_to_data(pb, 595, 0.05, True)
    feet = pb.feet(theta, jnp.asarray(x))
    warm = jax.jit(lambda t, q, uv: pb.sqdistance_warm(t, q, uv))

    def med(f, *a):
        f(*a).block_until_ready()
        ts = []
        for _ in range(200):
            t0 = time.perf_counter()
            f(*a).block_until_ready()
            ts.append(time.perf_counter() - t0)
        return float(np.median(ts) * 1000)
    return {"model_to_data_ms": med(m2d._value, theta, rows, mask, m2d.consts),
            "data_to_model_exact_ms": med(pb.sqdistance, theta, jnp.asarray(x)),
            "data_to_model_warm_ms": med(warm, theta, jnp.asarray(x), feet),
            "template_samples": 595, "data_points": int(len(x))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    a = ap.parse_args(argv)
    generate = load_example("ridge")
    rows, sparse_rows = [], []
    evals = None
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for seed in range(1, a.seeds + 1):
            part, roi, truth_p = tmp / f"part{seed}.ply", tmp / f"roi{seed}.txt", tmp / f"truth{seed}.json"
            generate.main(["-o", str(part), "--roi", str(roi), "--truth", str(truth_p), "--seed", str(seed)])
            truth = json.loads(truth_p.read_text())
            for metric in ("data-to-model", "model-to-data"):
                res, wall = fit(part, roi, tmp / f"o{seed}{metric}", "--metric", metric)
                m = res["objective"]["model_to_data"]
                rows.append({"seed": seed, "metric": metric, "roi_points": truth["roi_points"],
                             **errors(res["instances"][0]["params"], truth),
                             "e_surface_mm": m["e_surface"] * 1000, "e_points_mm": m["e_points"] * 1000,
                             "fit_s": res["timing"]["total_s"], "wall_s": wall})
                if evals is None:
                    evals = evaluation_ms(part, roi, res)
            # the sparse case: 230 of the region's points, 70 template samples
            idx = np.loadtxt(roi, int)
            sub = np.sort(np.random.default_rng(seed).choice(idx, 230, replace=False))
            (tmp / f"sparse{seed}.txt").write_text("".join(f"{i}\n" for i in sub))
            res, wall = fit(part, tmp / f"sparse{seed}.txt", tmp / f"s{seed}", "--template-samples", "70")
            se = res["instances"][0]["stderr"]
            sparse_rows.append({"seed": seed, **errors(res["instances"][0]["params"], truth),
                                "stderr_w_mm": (se["w"] or float("nan")) * 1000,
                                "stderr_h_mm": (se["h"] or float("nan")) * 1000, "fit_s": res["timing"]["total_s"]})
    print(f"{'seed':>4} {'metric':<14} {'pos mm':>7} {'rot deg':>8} {'w mm':>7} {'h mm':>7} {'e mm':>7} "
          f"{'e_pts mm':>8} {'fit s':>6} {'wall s':>6}")
    for r in rows:
        print(f"{r['seed']:>4} {r['metric']:<14} {r['position_mm']:7.3f} {r['rotation_deg']:8.3f} {r['w_mm']:7.4f} "
              f"{r['h_mm']:7.4f} {r['e_surface_mm']:7.4f} {r['e_points_mm']:8.3f} {r['fit_s']:6.1f} {r['wall_s']:6.1f}")
    summary = {}
    for metric in ("data-to-model", "model-to-data"):
        rs = [r for r in rows if r["metric"] == metric]
        ok = [all(r[k] <= t for k, t in TOL.items()) for r in rs]
        summary[metric] = {"passed": int(sum(ok)), "runs": len(rs),
                           **{f"max_{k}": float(max(r[k] for r in rs)) for k in TOL},
                           "median_fit_s": float(np.median([r["fit_s"] for r in rs])),
                           "max_fit_s": float(max(r["fit_s"] for r in rs)),
                           "median_e_surface_mm": float(np.median([r["e_surface_mm"] for r in rs])),
                           "median_e_points_mm": float(np.median([r["e_points_mm"] for r in rs]))}
        s = summary[metric]
        print(f"{metric}: {s['passed']}/{s['runs']} within the targets; worst pos {s['max_position_mm']:.3f} mm, "
              f"rot {s['max_rotation_deg']:.3f} deg, w {s['max_w_mm']:.4f} mm, h {s['max_h_mm']:.4f} mm; "
              f"fit median {s['median_fit_s']:.1f} s (max {s['max_fit_s']:.1f})")
    print(f"one evaluation: model-to-data {evals['model_to_data_ms']:.3f} ms (595 x {evals['data_points']}; "
          f"paper 2: ~4000 ms), data-to-model exact {evals['data_to_model_exact_ms']:.2f} ms, "
          f"warm-started {evals['data_to_model_warm_ms']:.2f} ms")
    print("sparse case (230 data, 70 template samples):")
    for k in TOL:
        worst = max(r[k] for r in sparse_rows)
        print(f"  {k:<13} worst {worst:8.3f}  {'determined' if worst <= TOL[k] else 'blurred'} (target {TOL[k]})")
    determined = {k: bool(max(r[k] for r in sparse_rows) <= t) for k, t in TOL.items()}
    write_result("ridge", {"benchmark": "ridge", "targets": TOL, "rows": rows, "summary": summary,
                           "evaluation": evals, "sparse": {"rows": sparse_rows, "determined": determined},
                           "paper2": {"e_mm": 0.31, "evaluation_s": 4.0, "calls": 500}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
