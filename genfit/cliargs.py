"""The command line's arguments: each command's options and positionals (ARGS), declared for the
standard library's argparse, and the two-stage parse genfit.cli runs (its own options and the
command's name, then the command's arguments). Options may come before, between or after the
positional arguments, as `--opt value` or `--opt=value`; a value that starts with '-'
(`--roi -10,-10,0,10,10,1.5`) is a value."""
from __future__ import annotations

import argparse
from pathlib import Path

def _path(text: str) -> Path:
    """A path option's value; an empty one would name the current folder."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path")
    return Path(text)


# Each subcommand's arguments: (flags or name, add_argument's keywords). A name is positional.
_LIST = dict(action="append", default=[])
ARGS = {
    "models": [],
    "check": [("model", dict(metavar="MODEL", help="a .gm file or stdlib:NAME"))],
    "sample": [("model", dict(metavar="MODEL")),
               (("--set",), dict(_LIST, metavar="NAME=VALUE", help="units allowed: 30deg, 40cm")),
               (("-n",), dict(type=int, default=100000, help="number of points")),
               (("--noise",), dict(type=float, default=0.0, help="Gaussian noise along the normals, m")),
               (("--outliers",), dict(type=float, default=0.0, help="fraction of uniform outliers")),
               (("--seed",), dict(type=int, default=0)),
               (("-o",), dict(dest="output", type=_path, required=True, help="output cloud (.ply, .xyz)"))],
    "fit": [("args", dict(nargs="+", metavar="MODEL... CLOUD",
                          help="one or more models (.gm files, stdlib:NAME, or a mesh file (STL/OBJ/PLY/OFF) as a "
                               "rigid template), then the cloud (PLY, PCD, XYZ/PTS/CSV, LAS/LAZ or E57)")),
            (("-o",), dict(dest="outdir", type=_path, default=Path("out"), help="output folder")),
            (("--set",), dict(_LIST, metavar="NAME=VALUE", help="fix a parameter")),
            (("--bound",), dict(_LIST, metavar="NAME=LO..HI", help="search a parameter within these bounds")),
            (("--noise",), dict(default="auto", help="noise level EPS (m) or auto")),
            (("--instances",), dict(default="1", help="N or auto")),
            (("--roi",), dict(default=None, help="xmin,ymin,zmin,xmax,ymax,zmax")),
            (("--objective",), dict(default="robust", help="robust or lsq")),
            (("--seed",), dict(type=int, default=0)),
            (("--json",), dict(action="store_true", help="print result.json to stdout")),
            (("--no-step",), dict(action="store_true", help="skip model.step")),
            (("--formats",), dict(default="step", help="what to write besides result.json: "
                                  "step,gltf,ifc,jsonld,deviation,html or all (see genfit export)")),
            (("--up",), dict(default=None, help="the scan's vertical: auto (gravity from its dominant plane) or "
                             "X,Y,Z; default +z")),
            (("--exclude",), dict(_LIST, metavar="RESULT", help="a result.json whose fitted parts' inliers are taken out first")),
            (("--metric",), dict(default="data-to-model", help="data-to-model (paper 1's robust objective) or "
                                 "model-to-data (paper 2: from the template's samples to the region)")),
            (("--roi-points",), dict(default=None, help="the region of interest: a file of point indices (one per "
                                     "line, or .npy) or of the selected points")),
            (("--template-samples",), dict(type=int, default=595,
                                           help="model-to-data: samples on the template (paper 2: 595)")),
            (("--cloud-unit",), dict(default="m", metavar="UNIT", help="the unit of the cloud's coordinates: m, cm, mm, in, ft or "
                                     "a length (2.54cm); the cloud is scaled to metres, and every value in and "
                                     "out is in metres")),
            (("--mesh-unit",), dict(default="1mm", metavar="UNIT", help="a mesh file given as the model: the unit of its "
                                    "coordinates (STL has none; default 1mm)"))],
    "landscape": [("args", dict(nargs="+", metavar="MODEL CLOUD", help="the model and the cloud of the fit")),
                  (("--result",), dict(required=True, help="the fit's result.json")),
                  (("--param",), dict(action="append", required=True, metavar="NAME",
                                      help="a free parameter (NAME or NAME[K]); twice for a map")),
                  (("--span",), dict(type=float, default=10.0,
                                     help="half-range in standard errors (or 5% of the bounds)")),
                  (("--steps",), dict(type=int, default=41, help="samples per axis")),
                  (("-o",), dict(dest="out", type=_path, default=Path("landscape.png"),
                                 help="the PNG (values go beside it as .json)")),
                  (("--metric",), dict(default=None, help="default: the fit's own")),
                  (("--instance",), dict(type=int, default=0, help="which instance of result.json")),
                  (("--roi-points",), dict(default=None, help="default: the fit's own"))],
    "export": [("result", dict(metavar="RESULT", help="a result.json")),
               (("--to",), dict(default="step", help="formats, comma-separated: step,gltf,ifc,jsonld,deviation,html "
                                "or all")),
               (("-o",), dict(dest="outdir", type=_path, default=None, help="output folder (default: beside result)")),
               (("--cloud",), dict(default=None, help="the scan, when it is no longer where result.json says "
                                   "(deviation, html)")),
               (("--base-iri",), dict(default=None, help="IRI prefix of the JSON-LD resources")),
               (("--ns",), dict(_LIST, metavar="PREFIX=IRI", help="a JSON-LD namespace (crm, crmdig, prov, genfit)"))],
    "denoise": [("cloud", dict(metavar="CLOUD", help="a point cloud (any format genfit reads)")),
                (("-o",), dict(dest="output", type=_path, required=True, help="output cloud (.ply or .xyz)")),
                (("--iterations",), dict(type=int, default=4, help="passes of the weighted median filter")),
                (("--voxel",), dict(default="auto", help="averaging grid (m), 0 none, auto: 2 noise levels")),
                (("--std-ratio",), dict(type=float, default=2.0, help="statistical outlier removal threshold")),
                (("--report",), dict(type=Path, default=None, help="write the figures as JSON"))],
    "mesh": [("cloud", dict(metavar="CLOUD", help="a (denoised) point cloud")),
             (("-o",), dict(dest="output", type=_path, required=True, help="output mesh (.ply, .obj, .stl)")),
             (("--report",), dict(type=Path, default=None, help="write the figures as JSON"))],
    "regularize": [("mesh", dict(metavar="MESH", help="a triangle mesh (.ply, .obj, .stl)")),
                   (("-o",), dict(dest="output", type=_path, required=True, help="output mesh")),
                   (("--model",), dict(default=None, help="a result.json: project onto its parts")),
                   (("--cloud",), dict(default=None, help="the scan the mesh was made from: refit the planes on its "
                                       "points (unbiased by the denoising)")),
                   (("--delta1",), dict(type=float, default=None, help="coplanarity angle in degrees "
                                        "(default: measured from the facets)")),
                   (("--delta2",), dict(type=float, default=None, help="coplanarity offset in m "
                                        "(default: 3x the vertices' roughness)")),
                   (("--report",), dict(type=Path, default=None, help="planes, lines and thresholds as JSON"))],
    "compare": [("mesh", dict(metavar="MESH", help="the mesh to judge")),
                (("--reference",), dict(required=True, help="the true geometry as a mesh")),
                (("-o",), dict(dest="outdir", type=_path, default=Path("compare"), help="output folder")),
                (("--samples",), dict(type=int, default=200_000, help="points sampled on MESH"))],
}
SUMMARY = {"models": "list the standard models", "check": "parse and check a model",
            "sample": "write a synthetic scan of a model instance",
            "fit": "fit models to a cloud: every instance, stderr, CAD files",
            "landscape": "plot the objective around a fitted optimum",
            "export": "STEP, glTF, IFC, JSON-LD, deviation, HTML from a result.json",
            "denoise": "paper 3's adaptive weighted median filter", "mesh": "triangulate a cloud",
            "regularize": "planes and 3-D lines onto a mesh (paper 3)",
            "compare": "a mesh's accuracy against a reference mesh"}


def top_parser(commands) -> argparse.ArgumentParser:
    """genfit's own options and the command's name (one of `commands`); the rest goes to
    command_parser's parser."""
    listing = "\n".join(f"  {n:<11} {SUMMARY[n]}" for n in commands)
    p = argparse.ArgumentParser(prog="genfit", description="Fit generative models (.gm) to 3D scans and export "
                                "semantic CAD.", usage="genfit [--no-cache] COMMAND [ARGS]...",
                                epilog=f"commands:\n{listing}\n\n'genfit COMMAND --help' for a command's arguments",
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--no-cache", action="store_true",
                   help="do not read or write the compiled-kernel cache (~/.cache/genfit or $GENFIT_CACHE_DIR)")
    p.add_argument("command", nargs="?", choices=list(commands), metavar="COMMAND", help="one of the commands below")
    p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    return p


class _Defaults(argparse.HelpFormatter):
    """Each option's help with its default, where it has one worth saying."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.option_strings and action.default not in (None, [], False, argparse.SUPPRESS):
            text += f" [default: {action.default}]"
        return text.replace("%", "%%")


def command_parser(name: str, doc: str) -> argparse.ArgumentParser:
    """The parser of one command's arguments (ARGS[name]); doc: its description."""
    usage = {"fit": "genfit fit MODEL... CLOUD [options]", "landscape": "genfit landscape MODEL CLOUD [options]"}
    p = argparse.ArgumentParser(prog=f"genfit {name}", description=" ".join(doc.split()), usage=usage.get(name),
                                formatter_class=_Defaults)
    for flags, kw in ARGS[name]:
        if isinstance(flags, str):
            p.add_argument(flags, **kw)
        else:
            p.add_argument(*flags, **kw)
    return p


def joined(name: str, argv: list[str]) -> list[str]:
    """`--opt VALUE` as `--opt=VALUE` where the option takes a value that starts with '-' (a
    region's negative corner), which argparse would take for an option."""
    options = [(flags, kw) for flags, kw in ARGS[name] if not isinstance(flags, str)]
    takes = {f for flags, kw in options if kw.get("action") != "store_true" for f in flags}
    known = {f for flags, _ in options for f in flags} | {"-h", "--help"}
    out, i = [], 0
    while i < len(argv):
        t = argv[i]
        if t in takes and i + 1 < len(argv) and argv[i + 1].startswith("-") and argv[i + 1] not in known:
            out.append(f"{t}={argv[i + 1]}")
            i += 2
            continue
        out.append(t)
        i += 1
    return out
