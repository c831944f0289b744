"""The `genfit` command line: one public call per subcommand (models, check, sample, fit, landscape,
export, denoise, mesh, regularize, compare), parsed by the standard library's argparse: 2 ms,
where typer 0.29 took ~0.3 s of every command (its import, and pydantic's at the parse) before
any work (the arguments are declared in genfit.cliargs)."""
from __future__ import annotations

import os
import sys
from pathlib import Path

from genfit.cliargs import command_parser, joined, top_parser
from genfit.diagnostics import GenfitError, UsageError


class _Exit(Exception):
    def __init__(self, code: int):
        self.code = code


def _echo(msg: str) -> None:
    sys.stdout.write(msg + "\n")


def _err(msg: str) -> None:
    sys.stderr.write(msg.rstrip("\n") + "\n")


def _parse_values(text: str, field: str) -> tuple[list[float], tuple | None]:
    from genfit.genmodel.units import parse_quantity
    if text.strip().lower() in ("true", "false"):
        return [1.0 if text.strip().lower() == "true" else 0.0], None
    vals, dims = [], set()
    for part in text.split(","):
        try:
            v, d = parse_quantity(part)
        except ValueError:
            raise UsageError(f"'{part}' is not a number (units allowed: mm, cm, m, deg, rad)", field=field) from None
        if v != v or v in (float("inf"), float("-inf")):
            raise UsageError(f"'{part}' is not a finite number", field=field)
        vals.append(v)
        if d is not None:
            dims.add(d)
    return vals, (dims.pop() if len(dims) == 1 else None)


def _check_unit(program, name: str, dim, field: str) -> None:
    from genfit.genmodel.units import TYPE_DIMS, dim_name
    p = program.main.param(name)
    if p is None or dim is None:
        return
    want = TYPE_DIMS.get(p.type)
    if want is not None and tuple(dim) != tuple(want):
        raise UsageError(f"unit mismatch: '{name}' is {p.type} ({dim_name(want)}), the value is {dim_name(dim)}",
                         field=field)


def _settings(program, sets: list[str], bounds: list[str]):
    out_s, out_b = {}, {}
    for s in sets or []:
        if "=" not in s:
            raise UsageError("expected NAME=VALUE", field=f"--set {s}")
        k, v = s.split("=", 1)
        vals, dim = _parse_values(v, f"--set {k}")
        _check_unit(program, k.strip(), dim, f"--set {k}")
        out_s[k.strip()] = vals
    for b in bounds or []:
        if "=" not in b or ".." not in b:
            raise UsageError("expected NAME=LO..HI", field=f"--bound {b}")
        k, v = b.split("=", 1)
        lo, hi = v.split("..", 1)
        lv, ld = _parse_values(lo, f"--bound {k}")
        hv, hd = _parse_values(hi, f"--bound {k}")
        _check_unit(program, k.strip(), ld or hd, f"--bound {k}")
        out_b[k.strip()] = (lv, hv)
    return out_s, out_b


def _roi(text: str | None):
    if text is None:
        return None
    vals, _ = _parse_values(text, "--roi")
    if len(vals) != 6:
        raise UsageError("expected xmin,ymin,zmin,xmax,ymax,zmax", field="--roi")
    if any(a >= b for a, b in zip(vals[:3], vals[3:])):
        raise UsageError("each min must be below its max", field="--roi")
    return tuple(vals)


def _run(fn):
    """Run a subcommand body: GenfitErrors become one clean message and their exit code."""
    try:
        fn()
    except GenfitError as e:
        _err(e.render())
        raise _Exit(e.exit_code)
    except KeyboardInterrupt:
        _err("interrupted")
        raise _Exit(130)
    except MemoryError:
        _err("error: out of memory; try a smaller cloud or --roi")
        raise _Exit(1)
    except OSError as e:  # the file system refused a read or write no reader or writer turned into an InputError
        _err(f"{e.filename}: error: {e.strerror or e}" if e.filename else f"error: {e}")
        raise _Exit(1)


def models(a):
    """List the standard models, one line each."""
    def body():
        from genfit.load import load_model, stdlib_names
        for name in stdlib_names():
            m = load_model(f"stdlib:{name}").main
            free = ", ".join(p.name for p in m.params if p.free)
            _echo(f"stdlib:{name:<11} {m.name:<10} {m.doc}  [{free}]")
    _run(body)


def check(a):
    """Parse and check a model; errors are printed as file:line:col."""
    def body():
        from genfit.load import load_model
        prog = load_model(a.model)
        m = prog.main
        _echo(f"{prog.file}: ok: model {m.name} ({m.cls or 'no class'}), "
              f"{sum(p.free for p in m.params)} free / {len(m.params)} parameters")
    _run(body)


def _seed(seed: int) -> None:
    if seed < 0:  # numpy's generators take none below 0
        raise UsageError("must be a non-negative integer", field="--seed")


def sample(a):
    """Write a synthetic scan of one model instance."""
    model, set_, n, noise, outliers, seed, output = a.model, a.set, a.n, a.noise, a.outliers, a.seed, a.output

    def body():
        import numpy as np
        from genfit.compiler.lower import compile_problem
        from genfit.compiler.sample import synthetic_scan
        from genfit.load import load_model
        from genfit.writers import write_cloud
        if n <= 0:
            raise UsageError("must be positive", field="-n")
        if not 0 <= outliers < 1:
            raise UsageError("must be in [0, 1)", field="--outliers")
        if noise < 0:
            raise UsageError("must be >= 0", field="--noise")
        _seed(seed)
        prog = load_model(model)
        sets, _ = _settings(prog, set_, [])
        from genfit.diagnostics import ModelError
        from genfit.problem import ScanInfo
        try:
            pb = compile_problem(prog, None, sets=sets, source_ref=model)
        except ModelError as e:
            if "no scan" not in e.message:
                raise
            # the model refers to scan.* (e.g. plane offsets): sample in the box -1 .. 1 m
            pb = compile_problem(prog, ScanInfo((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)), sets=sets, source_ref=model)
        missing = [p.name for p in pb.spec.free]
        if missing:
            raise UsageError("sampling needs a value for every parameter", field=", ".join(missing),
                             hint=" ".join(f"--set {m}=..." for m in missing))
        try:
            pts = synthetic_scan(pb.parts(np.zeros(0)), n, noise, outliers, np.random.default_rng(seed),
                                 pb.meta["plane_size"])
        except ValueError as e:
            raise UsageError(str(e), field="--set")
        write_cloud(output, pts)
        _echo(f"wrote {len(pts)} points to {output}")
    _run(body)


def fit(a):
    """Fit MODEL to CLOUD: writes OUTDIR/result.json and OUTDIR/model.step. With several models,
    each is fitted and they are ranked (result.json `ranking`); the winner's fit is written."""
    def body():
        from genfit.commands import fit_command
        args = a.args
        if len(args) < 2:
            raise UsageError("expected MODEL... CLOUD: at least one model, then the cloud", field="fit")
        _seed(a.seed)
        from genfit.export.run import parse_formats
        fmts = [f for f in parse_formats(a.formats, "--formats") if not (a.no_step and f == "step")]
        fit_command(args[:-1], args[-1], a.outdir, a.set, a.bound, a.noise, a.instances, a.roi, a.objective, a.seed,
                    a.json, fmts, _settings, _roi, _parse_values, a.exclude, a.up, metric=a.metric,
                    roi_points=a.roi_points, template_samples=a.template_samples, mesh_unit=a.mesh_unit,
                    cloud_unit=a.cloud_unit)
    _run(body)


def landscape(a):
    """Plot the objective around a fitted optimum against one parameter (a curve) or two (a map),
    like paper 2's sensitivity figures: how well the data determine each parameter."""
    def body():
        from genfit.commands import landscape_command
        if len(a.args) != 2:
            raise UsageError("expected MODEL CLOUD", field="landscape")
        for p in landscape_command(a.args[0], a.args[1], a.result, a.param, a.span, a.steps, a.out, a.metric,
                                   a.instance, a.roi_points):
            _echo(f"wrote {p}")
    _run(body)


def export(a):
    """Export a fit result without fitting again: STEP (AP242, attributes as properties), glTF
    (.glb, attributes in node extras), IFC4, JSON-LD provenance (CIDOC-CRM, CRMdig, PROV-O), the
    scan's deviation from the model (PLY + JSON) and a self-contained HTML report."""
    def body():
        from genfit.export.run import export_result, parse_formats
        from genfit.result import load_result
        fmts = parse_formats(a.to)
        namespaces = {}
        for item in a.ns:
            k, sep, v = item.partition("=")
            if not sep or not k.strip() or not v.strip():
                raise UsageError("expected PREFIX=IRI", field=f"--ns {item}")
            namespaces[k.strip()] = v.strip()
        res = load_result(a.result)
        out = a.outdir or Path(a.result).parent
        for p in export_result(res, fmts, out, cloud=a.cloud, base_iri=a.base_iri, namespaces=namespaces):
            _echo(f"wrote {p}")
    _run(body)


def denoise(a):
    """Paper 3's adaptive weighted median filter plus statistical outlier removal."""
    def body():
        from genfit.mesh.commands import denoise_command
        denoise_command(a.cloud, a.output, a.iterations, a.voxel, a.std_ratio, a.report)
    _run(body)


def mesh(a):
    """Triangulate a cloud: local Delaunay triangulations on tangent planes, merged by consensus."""
    def body():
        from genfit.mesh.commands import mesh_command
        mesh_command(a.cloud, a.output, a.report)
    _run(body)


def regularize(a):
    """Paper 3: planes from the facets, vertices onto them, the surface cut along the 3-D lines."""
    def body():
        from genfit.mesh.commands import regularize_command
        regularize_command(a.mesh, a.output, a.model, a.report, a.cloud, a.delta1, a.delta2)
    _run(body)


def compare(a):
    """Paper 3's evaluation: accuracy and flatness on planes and on edges; per-vertex deviation."""
    def body():
        from genfit.mesh.commands import compare_command
        compare_command(a.mesh, a.reference, a.outdir, a.samples)
    _run(body)


_COMMANDS = {f.__name__: f for f in (models, check, sample, fit, landscape, export, denoise, mesh, regularize,
                                     compare)}


def main(argv: list[str] | None = None):
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    argv = sys.argv[1:] if argv is None else list(argv)
    top = top_parser(_COMMANDS)
    ns = top.parse_args(argv)
    if ns.command is None:
        top.print_help()
        sys.exit(0 if not argv else 2)
    if ns.no_cache:
        os.environ["GENFIT_NO_CACHE"] = "1"
    cmd = _COMMANDS[ns.command]
    p = command_parser(ns.command, cmd.__doc__ or "")
    args = p.parse_intermixed_args(joined(ns.command, ns.rest))
    try:
        cmd(args)
    except _Exit as e:
        sys.exit(e.code)
    except SystemExit:
        raise
    except Exception as e:  # a bug of ours, not bad input: say so, briefly
        if os.environ.get("GENFIT_DEBUG"):
            raise
        _err(f"genfit: internal error: {type(e).__name__}: {e}\n"
             "    please report it; GENFIT_DEBUG=1 shows the traceback")
        sys.exit(4)
