"""`genfit fit` end to end: load, read, compile, fit, write result.json and model.step, summarise."""
from __future__ import annotations

import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from genfit.diagnostics import FitFailure, InputError, UsageError


def _progress():
    if not sys.stderr.isatty():
        return None, None
    from rich.console import Console
    status = Console(stderr=True).status("fitting ...")
    status.start()
    return status, (lambda msg: status.update(msg))


def fit_command(model, cloud_path, outdir: Path, sets, bounds, noise, instances, roi, objective, seed,
                as_json, no_step, settings_fn, roi_fn, values_fn, exclude=()) -> None:
    import numpy as np

    from genfit.cloud import choose_origin, read_cloud
    from genfit.compiler.lower import compile_problem
    from genfit.fit.objective import OBJECTIVES
    from genfit.fit.run import FitConfig, fit
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    from genfit.result import save_result

    t0 = time.perf_counter()
    if objective not in OBJECTIVES:
        raise UsageError(f"unknown objective '{objective}'", field="--objective", hint="robust or lsq")
    eps = None
    if noise != "auto":
        vals, _ = values_fn(noise, "--noise")
        if len(vals) != 1 or not vals[0] > 0:
            raise UsageError("must be a positive length or 'auto'", field="--noise")
        eps = vals[0]
    if instances != "auto":
        try:
            n_inst = int(instances)
        except ValueError:
            raise UsageError("must be a positive integer or 'auto'", field="--instances") from None
        if n_inst < 1:
            raise UsageError("must be a positive integer or 'auto'", field="--instances")
    else:
        n_inst = "auto"
    program = load_model(model)
    sets_v, bounds_v = settings_fn(program, sets, bounds)
    region = roi_fn(roi)
    cloud = read_cloud(cloud_path, region)
    from genfit.exclude import explained
    excluded = []
    for ex in exclude:
        mask, summary = explained(cloud.points, ex)
        if mask.all():
            raise InputError(f"--exclude {ex} explains every point of the cloud: nothing is left to fit",
                             file=cloud_path)
        cloud = replace(cloud, points=np.ascontiguousarray(cloud.points[~mask]))
        excluded.append(summary)
    scan = ScanInfo.of(cloud.points)
    origin = choose_origin(cloud.points)
    problem = compile_problem(program, scan, sets_v, bounds_v, source_ref=model, origin=origin)
    cloud = cloud.recentred(origin)
    status, say = _progress()
    try:
        result = fit(problem, cloud, FitConfig(noise=eps, objective=objective, seed=seed, instances=n_inst,
                                               progress=say))
    finally:
        if status:
            status.stop()
    result.model = {"name": program.main.name, "source": model, "file": program.file,
                    "class": program.main.cls, "doc": program.main.doc,
                    "free_parameters": problem.spec.names(),
                    "fixed": {p.name: (p.fixed.tolist() if p.fixed is not None else p.default.tolist())
                              for p in problem.spec.params if not p.free}}
    result.settings.update({"set": sets_v, "bound": {k: [v[0], v[1]] for k, v in bounds_v.items()},
                            "roi": list(region) if region else None, "exclude": excluded, "plane_size": problem.meta["plane_size"]})
    result.timing["wall_s"] = time.perf_counter() - t0
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise UsageError("exists and is not a folder", field=f"-o {outdir}")
    if not no_step:
        from genfit.export.step import write_step
        write_step(result, outdir / "model.step", problem.meta["plane_size"])
    save_result(result, outdir / "result.json")  # last: its presence means the run completed
    if as_json:
        sys.stdout.write(json.dumps(result.to_dict(), indent=2) + "\n")
    else:
        _summary(result, outdir)


def _summary(result, outdir: Path) -> None:
    from rich.console import Console
    from rich.table import Table
    con = Console()
    o = result.objective
    con.print(f"[bold]{result.model['name']}[/] on {result.cloud['path']} ({result.cloud['points']} points): "
              f"{len(result.instances)} instance(s); noise {o['noise'] * 1000:.2f} mm ({o['noise_source'].split(' (')[0]}); "
              f"{result.timing['total_s']:.1f} s")
    for inst in result.instances:
        t = Table(title=f"{inst.id}: {inst.inliers} inliers, rms {inst.rms * 1000:.2f} mm, score {inst.score:.0f}")
        t.add_column("parameter")
        t.add_column("value", justify="right")
        t.add_column("std. error", justify="right")
        for k, v in inst.params.items():
            se = inst.stderr.get(k)
            fmt = (lambda x: "-" if x is None else f"{x:.6g}")
            if isinstance(v, list):
                t.add_row(k, ", ".join(fmt(x) for x in v), ", ".join(fmt(x) for x in se) if isinstance(se, list) else "")
            else:
                t.add_row(k, fmt(v), fmt(se) if not isinstance(se, list) else "")
        con.print(t)
    con.print(f"wrote {outdir / 'result.json'}" + ("" if not (outdir / "model.step").exists() else f", {outdir / 'model.step'}"))
