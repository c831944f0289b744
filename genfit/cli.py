"""The `genfit` command line: one public call per subcommand (models, check, sample, fit, export,
denoise, mesh, regularize, compare)."""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import List, Optional

import typer

from genfit.diagnostics import GenfitError, UsageError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Fit generative models (.gm) to 3D scans and export semantic CAD.")


@app.callback()
def _options(no_cache: bool = typer.Option(False, "--no-cache",
                                           help="do not read or write the compiled-kernel cache "
                                                "(~/.cache/genfit/xla or $GENFIT_CACHE_DIR)")):
    if no_cache:
        os.environ["GENFIT_NO_CACHE"] = "1"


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
        raise typer.Exit(e.exit_code)
    except KeyboardInterrupt:
        _err("interrupted")
        raise typer.Exit(130)
    except MemoryError:
        _err("error: out of memory; try a smaller cloud or --roi")
        raise typer.Exit(1)


@app.command()
def models():
    """List the standard models, one line each."""
    def body():
        from genfit.load import load_model, stdlib_names
        for name in stdlib_names():
            m = load_model(f"stdlib:{name}").main
            free = ", ".join(p.name for p in m.params if p.free)
            typer.echo(f"stdlib:{name:<11} {m.name:<10} {m.doc}  [{free}]")
    _run(body)


@app.command()
def check(model: str = typer.Argument(..., help="a .gm file or stdlib:NAME")):
    """Parse and check a model; errors are printed as file:line:col."""
    def body():
        from genfit.load import load_model
        prog = load_model(model)
        m = prog.main
        typer.echo(f"{prog.file}: ok: model {m.name} ({m.cls or 'no class'}), "
                   f"{sum(p.free for p in m.params)} free / {len(m.params)} parameters")
    _run(body)


@app.command()
def sample(model: str = typer.Argument(...),
           set_: List[str] = typer.Option([], "--set", help="NAME=VALUE (units allowed: 30deg, 40cm)"),
           n: int = typer.Option(100000, "-n", help="number of points"),
           noise: float = typer.Option(0.0, "--noise", help="Gaussian noise along the normals, m"),
           outliers: float = typer.Option(0.0, "--outliers", help="fraction of uniform outliers"),
           seed: int = typer.Option(0, "--seed"),
           output: Path = typer.Option(..., "-o", help="output cloud (.ply, .xyz)")):
    """Write a synthetic scan of one model instance."""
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
        typer.echo(f"wrote {len(pts)} points to {output}")
    _run(body)


@app.command()
def fit(args: List[str] = typer.Argument(..., metavar="MODEL... CLOUD",
                                         help="one or more models (.gm files, stdlib:NAME, or a mesh file "
                                              "(STL/OBJ/PLY/OFF) as a rigid template), then the cloud "
                                              "(PLY, PCD, XYZ/PTS/CSV, LAS/LAZ or E57)"),
        outdir: Path = typer.Option(Path("out"), "-o", help="output folder"),
        set_: List[str] = typer.Option([], "--set", help="fix NAME=VALUE"),
        bound: List[str] = typer.Option([], "--bound", help="search NAME=LO..HI"),
        noise: str = typer.Option("auto", "--noise", help="noise level EPS (m) or auto"),
        instances: str = typer.Option("1", "--instances", help="N or auto"),
        roi: Optional[str] = typer.Option(None, "--roi", help="xmin,ymin,zmin,xmax,ymax,zmax"),
        objective: str = typer.Option("robust", "--objective", help="robust or lsq"),
        seed: int = typer.Option(0, "--seed"),
        as_json: bool = typer.Option(False, "--json", help="print result.json to stdout"),
        no_step: bool = typer.Option(False, "--no-step", help="skip model.step"),
        formats: str = typer.Option("step", "--formats",
                                    help="what to write besides result.json: step,gltf,ifc,jsonld,deviation,html "
                                         "or all (see genfit export)"),
        up: Optional[str] = typer.Option(None, "--up", help="the scan's vertical: auto (gravity from its dominant "
                                                          "plane) or X,Y,Z; default +z"),
        exclude: List[str] = typer.Option([], "--exclude",
                                          help="a result.json whose fitted parts' inliers are taken out first"),
        metric: str = typer.Option("data-to-model", "--metric",
                                   help="data-to-model (paper 1's robust objective) or model-to-data (paper 2: "
                                        "from the template's samples to the region)"),
        roi_points: Optional[str] = typer.Option(None, "--roi-points",
                                                 help="the region of interest: a file of point indices (one per "
                                                      "line, or .npy) or of the selected points"),
        template_samples: int = typer.Option(595, "--template-samples",
                                             help="model-to-data: samples on the template (paper 2: 595)"),
        mesh_unit: str = typer.Option("1mm", "--mesh-unit",
                                      help="a mesh file given as the model: the unit of its coordinates "
                                           "(STL has none; default 1mm)")):
    """Fit MODEL to CLOUD: writes OUTDIR/result.json and OUTDIR/model.step. With several models,
    each is fitted and they are ranked (result.json `ranking`); the winner's fit is written."""
    def body():
        from genfit.commands import fit_command
        if len(args) < 2:
            raise UsageError("expected MODEL... CLOUD: at least one model, then the cloud", field="fit")
        from genfit.export.run import parse_formats
        fmts = [f for f in parse_formats(formats) if not (no_step and f == "step")]
        fit_command(args[:-1], args[-1], outdir, set_, bound, noise, instances, roi, objective, seed, as_json,
                    fmts, _settings, _roi, _parse_values, exclude, up, metric=metric, roi_points=roi_points,
                    template_samples=template_samples, mesh_unit=mesh_unit)
    _run(body)


@app.command()
def landscape(args: List[str] = typer.Argument(..., metavar="MODEL CLOUD", help="the model and the cloud of the fit"),
              result: str = typer.Option(..., "--result", help="the fit's result.json"),
              param: List[str] = typer.Option(..., "--param", help="a free parameter (NAME or NAME[K]); twice for a map"),
              span: float = typer.Option(10.0, "--span", help="half-range in standard errors (or 5% of the bounds)"),
              steps: int = typer.Option(41, "--steps", help="samples per axis"),
              out: Path = typer.Option(Path("landscape.png"), "-o", help="the PNG (values go beside it as .json)"),
              metric: Optional[str] = typer.Option(None, "--metric", help="default: the fit's own"),
              instance: int = typer.Option(0, "--instance", help="which instance of result.json"),
              roi_points: Optional[str] = typer.Option(None, "--roi-points", help="default: the fit's own")):
    """Plot the objective around a fitted optimum against one parameter (a curve) or two (a map),
    like paper 2's sensitivity figures: how well the data determine each parameter."""
    def body():
        from genfit.commands import landscape_command
        if len(args) != 2:
            raise UsageError("expected MODEL CLOUD", field="landscape")
        for p in landscape_command(args[0], args[1], result, param, span, steps, out, metric, instance, roi_points):
            typer.echo(f"wrote {p}")
    _run(body)


@app.command()
def export(result: str = typer.Argument(..., help="a result.json"),
           to: str = typer.Option("step", "--to", help="formats, comma-separated: step,gltf,ifc,jsonld,deviation,html "
                                                      "or all"),
           outdir: Optional[Path] = typer.Option(None, "-o", help="output folder (default: beside result)"),
           cloud: Optional[str] = typer.Option(None, "--cloud", help="the scan, when it is no longer where result.json "
                                                                    "says (deviation, html)"),
           base_iri: Optional[str] = typer.Option(None, "--base-iri", help="IRI prefix of the JSON-LD resources"),
           ns: List[str] = typer.Option([], "--ns", help="PREFIX=IRI: a JSON-LD namespace (crm, crmdig, prov, genfit)")):
    """Export a fit result without fitting again: STEP (AP242, attributes as properties), glTF
    (.glb, attributes in node extras), IFC4, JSON-LD provenance (CIDOC-CRM, CRMdig, PROV-O), the
    scan's deviation from the model (PLY + JSON) and a self-contained HTML report."""
    def body():
        from genfit.export.run import export_result, parse_formats
        from genfit.result import load_result
        fmts = parse_formats(to)
        namespaces = {}
        for item in ns:
            k, sep, v = item.partition("=")
            if not sep or not k.strip() or not v.strip():
                raise UsageError("expected PREFIX=IRI", field=f"--ns {item}")
            namespaces[k.strip()] = v.strip()
        res = load_result(result)
        out = outdir or Path(result).parent
        for p in export_result(res, fmts, out, cloud=cloud, base_iri=base_iri, namespaces=namespaces):
            typer.echo(f"wrote {p}")
    _run(body)


@app.command()
def denoise(cloud: str = typer.Argument(..., help="a point cloud (any format genfit reads)"),
            output: Path = typer.Option(..., "-o", help="output cloud (.ply or .xyz)"),
            iterations: int = typer.Option(4, "--iterations", help="passes of the weighted median filter"),
            voxel: str = typer.Option("auto", "--voxel", help="averaging grid (m), 0 none, auto: 2 noise levels"),
            std_ratio: float = typer.Option(2.0, "--std-ratio", help="statistical outlier removal threshold"),
            report: Optional[Path] = typer.Option(None, "--report", help="write the figures as JSON")):
    """Paper 3's adaptive weighted median filter plus statistical outlier removal."""
    def body():
        from genfit.mesh.commands import denoise_command
        denoise_command(cloud, output, iterations, voxel, std_ratio, report)
    _run(body)


@app.command()
def mesh(cloud: str = typer.Argument(..., help="a (denoised) point cloud"),
         output: Path = typer.Option(..., "-o", help="output mesh (.ply, .obj, .stl)"),
         report: Optional[Path] = typer.Option(None, "--report", help="write the figures as JSON")):
    """Triangulate a cloud: local Delaunay triangulations on tangent planes, merged by consensus."""
    def body():
        from genfit.mesh.commands import mesh_command
        mesh_command(cloud, output, report)
    _run(body)


@app.command()
def regularize(mesh_file: str = typer.Argument(..., metavar="MESH", help="a triangle mesh (.ply, .obj, .stl)"),
               output: Path = typer.Option(..., "-o", help="output mesh"),
               model: Optional[str] = typer.Option(None, "--model", help="a result.json: project onto its parts"),
               cloud: Optional[str] = typer.Option(None, "--cloud", help="the scan the mesh was made from: "
                                                   "refit the planes on its points (unbiased by the denoising)"),
               delta1: Optional[float] = typer.Option(None, "--delta1", help="coplanarity angle in degrees "
                                                      "(default: measured from the facets)"),
               delta2: Optional[float] = typer.Option(None, "--delta2", help="coplanarity offset in m "
                                                      "(default: 3x the vertices' roughness)"),
               report: Optional[Path] = typer.Option(None, "--report", help="planes, lines and thresholds as JSON")):
    """Paper 3: planes from the facets, vertices onto them, the surface cut along the 3-D lines."""
    def body():
        from genfit.mesh.commands import regularize_command
        regularize_command(mesh_file, output, model, report, cloud, delta1, delta2)
    _run(body)


@app.command()
def compare(mesh_file: str = typer.Argument(..., metavar="MESH", help="the mesh to judge"),
            reference: str = typer.Option(..., "--reference", help="the true geometry as a mesh"),
            outdir: Path = typer.Option(Path("compare"), "-o", help="output folder"),
            samples: int = typer.Option(200_000, "--samples", help="points sampled on MESH")):
    """Paper 3's evaluation: accuracy and flatness on planes and on edges; per-vertex deviation."""
    def body():
        from genfit.mesh.commands import compare_command
        compare_command(mesh_file, reference, outdir, samples)
    _run(body)


def main():
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    try:
        app()
    except SystemExit:
        raise
    except Exception as e:  # a bug of ours, not bad input: say so, briefly
        if os.environ.get("GENFIT_DEBUG"):
            raise
        _err(f"genfit: internal error: {type(e).__name__}: {e}\n"
             "    please report it; GENFIT_DEBUG=1 shows the traceback")
        sys.exit(4)
