"""`genfit fit` end to end: load, read, compile, fit, write result.json and model.step, summarise."""
from __future__ import annotations

import importlib
import json
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

from genfit.diagnostics import InputError, UsageError
from genfit.inputs import check_outdir, check_spread, length_unit, read_region
from genfit.result import save_result


def _progress():
    if not sys.stderr.isatty():
        return None, None
    from rich.console import Console
    status = Console(stderr=True).status("fitting ...")
    status.start()
    return status, (lambda msg: status.update(msg))


RANKING_RULE = ("score = F + (k/2) ln N: BIC with the robust objective F (all N points, at the common "
                "noise level) read as -ln L in nats; k free parameters; lowest first")


NOISE_MIN = 1e-7  # of the cloud's diagonal: float32's resolution of re-centred coordinates


def fit_command(models, cloud_path, outdir: Path, sets, bounds, noise, instances, roi, objective, seed,
                as_json, formats, settings_fn, roi_fn, values_fn, exclude=(), up=None, metric="data-to-model",
                roi_points=None, template_samples=595, mesh_unit="1mm", cloud_unit="m") -> None:
    """Fit one model, or several (model selection: each fitted, ranked by RANKING_RULE, the winner's
    result written with `ranking`). The CAD exporters get ready in a worker process from the start
    (export.worker): on a 200k-point row the fit ends before build123d's import does, and this
    process's start-up (jax's import, the model's compile) leaves a core idle. A bad input stops
    the worker at once."""
    from genfit.export.worker import Prepared
    with Prepared(formats).start() as prepared:  # first: the worker's imports overlap jax's below
        import math

        import numpy as np

        from genfit.cloud import choose_origin
        from genfit.noise import FLOOR as NOISE_FLOOR, METHOD as NOISE_METHOD, estimate_noise
        from genfit.fit.objective import OBJECTIVES
        from genfit.load import load_model

        t0 = time.perf_counter()
        models = [models] if isinstance(models, str) else list(models)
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
        from genfit.fit.match import METRICS
        if metric not in METRICS:
            raise UsageError(f"unknown metric '{metric}'", field="--metric", hint=" or ".join(METRICS))
        if len(models) > 1 and metric != "data-to-model":
            raise UsageError("models are compared on the data-to-model objective", field="--metric")
        if template_samples < 16:
            raise UsageError("must be at least 16", field="--template-samples")
        if len(models) > 1 and n_inst != 1:
            raise UsageError("comparing models fits one instance of each", field="--instances",
                             hint="leave --instances out, or fit the winner again with --instances")
        from genfit.frame import parse_up
        up_v = parse_up(up)
        check_outdir(Path(outdir))  # before the fit, not after it
        programs = [load_model(m, _mesh_unit(mesh_unit)) for m in models]
        given = [(sets, bounds)] if len(models) == 1 else _split_settings(programs, sets, bounds)
        region = roi_fn(roi)
        cloud, selection = read_region(cloud_path, region, roi_points, length_unit(cloud_unit, "--cloud-unit"))
        scan_points = cloud.points  # the whole region, for the deviation and the report
        from genfit.exclude import explained
        excluded = []
        for ex in exclude:
            mask, summary = explained(cloud.points, ex, cloud)
            if mask.all():
                raise InputError(f"--exclude {ex} explains every point of the cloud: nothing is left to fit",
                                 file=cloud_path)
            cloud = replace(cloud, points=np.ascontiguousarray(cloud.points[~mask]))
            excluded.append(summary)
        check_spread(cloud.points, cloud_path)
        level = None
        if up_v is not None:
            cloud, level = _level(cloud, up_v, seed)
        origin = choose_origin(cloud.points)
        if eps is not None:
            from genfit.cloud import bbox
            lo, hi = bbox(cloud.points)
            diag = float(np.linalg.norm(hi - lo))
            if eps > 0.1 * diag:  # a unit left out (5 for 5 mm), or the wrong cloud
                raise UsageError(f"{eps:g} m is more than a tenth of the cloud's extent ({diag:.4g} m diagonal)",
                                 field="--noise", hint="a value without a unit is in metres: 5mm, 2cm")
            if not eps >= NOISE_MIN * diag:  # below what the search's single-precision distances resolve
                raise UsageError(f"{eps:g} m is less than {NOISE_MIN:g} of the cloud's extent ({diag:.4g} m "
                                 "diagonal), below what the fit's single-precision distances resolve", field="--noise",
                                 hint=f"give the sensor's noise, or leave --noise out (a noise-free sample gets "
                                      f"{NOISE_FLOOR:g} of the diagonal)")
        noise_source = None
        if eps is None and len(models) > 1:  # one noise level for all candidates: their scores compare
            eps = estimate_noise(cloud.points - np.asarray(origin), np.random.default_rng(seed))
            noise_source = NOISE_METHOD
        fits = []
        for model, program, (s_m, b_m) in zip(models, programs, given):
            sets_v, bounds_v = settings_fn(program, s_m, b_m)
            result, problem = _fit_model(model, program, cloud, origin, sets_v, bounds_v, eps, noise_source, objective,
                                         seed, n_inst, metric, template_samples)
            result.settings.update({"set": sets_v, "bound": {k: [v[0], v[1]] for k, v in bounds_v.items()},
                                    "roi": list(region) if region else None, "roi_points": selection,
                                    "exclude": excluded,
                                    "plane_size": problem.meta["plane_size"]})
            if level is not None:
                _unlevel(result, level)
            fits.append((model, result, problem))
        if len(fits) > 1:
            n = len(cloud.points)
            rows = []
            for model, result, problem in fits:
                k = problem.spec.dim
                f = result.objective["value"]
                rows.append({"model": model, "name": result.model["name"], "score": f + 0.5 * k * math.log(n),
                             "objective": f, "parameters": k, "inliers": result.instances[0].inliers})
            order = sorted(range(len(rows)), key=lambda i: rows[i]["score"])
            model, result, problem = fits[order[0]]
            result.settings["ranking"] = {"rule": RANKING_RULE, "points": n}
            result.ranking = [rows[i] for i in order]
        else:
            model, result, problem = fits[0]
        result.timing["wall_s"] = time.perf_counter() - t0
        outdir = Path(outdir)
        written = []
        if formats:
            from genfit.export.run import export_result
            if not as_json:  # the summary's rich (~0.08 s) imported while the worker writes the CAD files
                threading.Thread(target=importlib.import_module, args=("rich.table",), daemon=True).start()
            written = export_result(result, formats, outdir, points=scan_points, prepared=prepared)
        save_result(result, outdir / "result.json")  # last: its presence means the run completed
        if as_json:
            sys.stdout.write(json.dumps(result.to_dict(), indent=2) + "\n")
        else:
            _summary(result, outdir, [p.name for p in written])


def _mesh_unit(value: str) -> float:
    return length_unit(value, "--mesh-unit")


def _level(cloud, up, seed):
    """The cloud rotated so that `up` ('auto': gravity from the scene) is +z (see genfit.frame)."""
    import numpy as np

    from genfit.noise import estimate_noise
    from genfit.frame import gravity, level_points, rotation_to_z
    pts = cloud.points
    info = {"given": [float(v) for v in up]} if not isinstance(up, str) else {}
    if isinstance(up, str):
        rng = np.random.default_rng(seed)
        centre = (pts.min(0) + pts.max(0)) / 2
        up, info = gravity(pts - centre, rng, estimate_noise(pts - centre, rng))
    R = rotation_to_z(up)
    about = (pts.min(0) + pts.max(0)) / 2
    level = {"up": [float(v) for v in up], "rotation": R.tolist(), "about": [float(v) for v in about], **info,
             "meaning": "the model was fitted in the levelled frame x' = R (x - about) + about, where its "
                        "parameters are; every part's primitive is in the input frame"}
    return replace(cloud, points=np.ascontiguousarray(level_points(pts, R, about))), level


def _unlevel(result, level) -> None:
    import numpy as np

    from genfit.frame import unlevel_primitive
    R, about = np.asarray(level["rotation"]), np.asarray(level["about"])
    for inst in result.instances:
        for part in inst.parts:
            part["primitive"] = unlevel_primitive(part["primitive"], R, about)
    result.settings["up"] = level


def _split_settings(programs, sets, bounds):
    """--set/--bound for several models: each goes to the models that declare the parameter; one
    that no model declares is an error."""
    from genfit.compiler.spec import promoted_params
    names = [{p.name for p in pr.main.params} | {n for n, _ in promoted_params(pr)} for pr in programs]
    out = []
    for opts, flag in ((sets, "--set"), (bounds, "--bound")):
        for o in opts or []:
            k = o.split("=", 1)[0].strip()
            if not any(k in ns for ns in names):
                raise UsageError(f"none of the models has a parameter '{k}'", field=f"{flag} {k}")
    for ns in names:
        out.append(([o for o in sets or [] if o.split("=", 1)[0].strip() in ns],
                    [o for o in bounds or [] if o.split("=", 1)[0].strip() in ns]))
    return out


def _fit_model(model, program, cloud, origin, sets_v, bounds_v, eps, noise_source, objective, seed, n_inst,
               metric="data-to-model", template_samples=595):
    from genfit.compiler.lower import compile_problem
    from genfit.fit.run import FitConfig, fit
    from genfit.problem import ScanInfo
    scan = ScanInfo.of(cloud.points)
    problem = compile_problem(program, scan, sets_v, bounds_v, source_ref=model, origin=origin)
    local = cloud.recentred(origin)
    status, say = _progress()
    try:
        result = fit(problem, local, FitConfig(noise=eps, noise_source=noise_source, objective=objective,
                                               seed=seed, instances=n_inst, progress=say, metric=metric,
                                               template_samples=template_samples))
    finally:
        if status:
            status.stop()
    result.model = {"name": program.main.name, "source": model, "file": program.file,
                    "class": program.main.cls, "doc": program.main.doc,
                    "free_parameters": problem.spec.names(),
                    "fixed": {p.name: (p.fixed.tolist() if p.fixed is not None else p.default.tolist())
                              for p in problem.spec.params if not p.free}}
    from genfit.fit.at_bounds import at_bounds
    warnings = at_bounds(problem.spec, result.instances)
    if warnings:
        result.status.setdefault("warnings", []).extend(warnings)
    return result, problem


def _summary(result, outdir: Path, written=()) -> None:
    from rich.console import Console
    from rich.table import Table
    con = Console()
    o = result.objective
    fixed = (result.model or {}).get("fixed", {})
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
            if k in fixed:  # --set or not a fit variable: no error of its own (result.json's 0)
                t.add_row(k, ", ".join(fmt(x) for x in v) if isinstance(v, list) else fmt(v), "set")
            elif isinstance(v, list):
                t.add_row(k, ", ".join(fmt(x) for x in v), ", ".join(fmt(x) for x in se) if isinstance(se, list) else "")
            else:
                t.add_row(k, fmt(v), fmt(se) if not isinstance(se, list) else "")
        con.print(t)
    for w in result.status.get("warnings", []):
        con.print(f"[yellow]warning:[/] {w}", highlight=False)
    if result.ranking:
        t = Table(title="models ranked by F + (k/2) ln N (BIC-like; lowest first)")
        for c in ("rank", "model", "score", "objective F", "k", "inliers"):
            t.add_column(c, justify="right" if c != "model" else "left")
        for i, r in enumerate(result.ranking):
            t.add_row(str(i + 1), r["model"], f"{r['score']:.1f}", f"{r['objective']:.1f}", str(r["parameters"]),
                      str(r["inliers"]))
        con.print(t)
    con.print(f"wrote {outdir / 'result.json'}" + "".join(f", {outdir / n}" for n in written))


def landscape_command(model, cloud_path, result_path, params, span, steps, out, metric=None, instance=0,
                      roi_points=None) -> list:
    """`genfit landscape`: the objective around a fitted optimum (see genfit.landscape)."""
    import numpy as np

    from genfit.cloud import choose_origin
    from genfit.compiler.lower import compile_problem
    from genfit.landscape import resolve_axis, stderr_of, theta_of, write_landscape
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    from genfit.result import load_result

    if not 1 <= len(params) <= 2:
        raise UsageError("give one --param (a curve) or two (a map)", field="--param")
    if steps < 3 or steps > 400:
        raise UsageError("must be 3 .. 400", field="--steps")
    if not span > 0:
        raise UsageError("must be positive", field="--span")
    res = load_result(result_path)
    if not 0 <= instance < len(res.instances):
        raise UsageError(f"result.json has {len(res.instances)} instance(s)", field="--instance")
    st = res.settings or {}
    sel = roi_points or (st.get("roi_points") or {}).get("file")
    cloud, _ = read_region(cloud_path, tuple(st["roi"]) if st.get("roi") else None, sel,
                           float(res.cloud.get("unit_m", 1.0)))
    if st.get("exclude"):
        from genfit.exclude import explained
        for ex in st["exclude"]:
            mask, _ = explained(cloud.points, ex["result"])
            cloud = replace(cloud, points=np.ascontiguousarray(cloud.points[~mask]))
    if st.get("up"):
        from genfit.frame import level_points
        lv = st["up"]
        cloud = replace(cloud, points=np.ascontiguousarray(
            level_points(cloud.points, np.asarray(lv["rotation"]), np.asarray(lv["about"]))))
    program = load_model(model)
    origin = choose_origin(cloud.points)
    bounds = {k: (list(np.atleast_1d(v[0])), list(np.atleast_1d(v[1]))) for k, v in (st.get("bound") or {}).items()}
    problem = compile_problem(program, ScanInfo.of(cloud.points), st.get("set") or {}, bounds,
                              source_ref=model, origin=origin)
    inst = res.instances[instance]
    theta = theta_of(problem.spec, inst.params)
    se = stderr_of(problem.spec, inst.stderr)
    axes = [resolve_axis(problem.spec, p) for p in params]
    pts = cloud.recentred(origin).points
    kind = metric or res.objective.get("type", "robust")
    lo, hi = problem.spec.bounds()
    if kind == "model-to-data":
        from genfit.fit.freeform import data_surface, make_model_to_data
        n_t = int(st.get("template_samples") or 595)
        diag = float(np.linalg.norm(pts.max(0) - pts.min(0)))
        m2d, rows = make_model_to_data(problem, n_t, diag, True), data_surface(pts)
        fn, ylabel = (lambda c: m2d.values(c, rows) * 1000.0), "model-to-data distance e (mm)"
    elif kind in ("robust", "data-to-model", "lsq"):
        from genfit.fit.objective import make_objective
        sigma = float(res.objective.get("sigma") or 0) or None
        if sigma is None:
            raise UsageError("result.json has no objective.sigma", field="--result")
        obj = make_objective(problem, "lsq" if kind == "lsq" else "robust")
        fn = lambda c: obj.values(c, pts, sigma ** 2)  # noqa: E731
        ylabel = "sum of squares (m^2)" if kind == "lsq" else f"robust objective F (sigma {sigma * 1000:.3g} mm)"
    else:
        raise UsageError(f"unknown metric '{kind}'", field="--metric", hint="data-to-model or model-to-data")
    from genfit.landscape import landscape
    data = landscape(fn, theta, axes, se, lo, hi, span, steps)
    data.update({"model": res.model.get("name"), "result": str(result_path), "metric": kind,
                 "span_stderr": span, "instance": inst.id})
    title = f"{inst.id}: {kind} around the fit ({len(pts)} points)"
    return write_landscape(data, Path(out), ylabel, title)
