"""export_result(result, formats, outdir): every requested format from one result.json.

Files: model.step, model.glb, model.ifc, deviation.ply + deviation.json, report.html and, last
(it lists the others with their hashes), model.jsonld. The deviation and the report need the
scan: read again from result.json's cloud path (or `cloud`), with the fit's --roi.
"""
from __future__ import annotations

from pathlib import Path

from genfit.diagnostics import InputError, UsageError
from genfit.result import FitResult

FORMATS = ("step", "gltf", "ifc", "jsonld", "deviation", "html")


def parse_formats(text: str, field: str = "--to") -> list[str]:
    """The formats of a comma-separated list (or all); field: the option that gave it, for errors."""
    out = [f.strip().lower() for f in text.split(",") if f.strip()]
    if out == ["all"]:
        return list(FORMATS)
    for f in out:
        if f not in FORMATS:
            raise UsageError(f"unknown format '{f}'", field=field, hint="available: " + ", ".join(FORMATS) + " (or all)")
    if not out:
        raise UsageError("no format given", field=field, hint="available: " + ", ".join(FORMATS) + " (or all)")
    return out


def _scan_points(result: FitResult, cloud: str | None):
    import numpy as np

    from genfit.cloud import read_cloud
    path = cloud or result.cloud.get("path")
    if not path or not Path(path).exists():
        raise InputError("the scan this result was fitted to is not there; the deviation and the report need it",
                         file=str(path), hint="pass it with --cloud PATH")
    roi = result.settings.get("roi")
    c = read_cloud(str(path), tuple(roi) if roi else None, unit=float(result.cloud.get("unit_m", 1.0)))
    want = result.cloud.get("sha256")
    if want and c.sha256 != want:
        raise InputError(f"is not the scan of this result (sha256 {c.sha256[:12]}... against {want[:12]}...)",
                         file=str(path), hint="pass the scan that was fitted with --cloud PATH")
    return np.asarray(c.points)


def export_result(result: FitResult, formats, outdir: Path, cloud: str | None = None,
                  base_iri: str | None = None, namespaces: dict | None = None, points=None,
                  prepared=None) -> list[Path]:
    """Write the formats into outdir; returns the paths written. `points`: the scan's points in
    its own coordinates, when the caller has them (genfit fit --formats). `prepared`: an
    export.worker.Prepared that writes the CAD formats (else, or if it cannot, they are written here)."""
    outdir = Path(outdir)
    plane_size = result.settings.get("plane_size", 2.0)
    written: list[Path] = []
    formats = list(formats)
    cad: dict[str, Path] = (prepared.export(result, outdir, plane_size) if prepared is not None else None) or {}
    formats = [f for f in formats if f not in cad]
    if "step" in formats:
        from genfit.export.step import write_step
        cad["step"] = write_step(result, outdir / "model.step", plane_size)
    if "gltf" in formats:
        from genfit.export.gltf import write_gltf
        cad["gltf"] = write_gltf(result, outdir / "model.glb", plane_size)
    if "ifc" in formats:
        from genfit.export.ifc import write_ifc
        cad["ifc"] = write_ifc(result, outdir / "model.ifc", plane_size)
    written += cad.values()
    if "deviation" in formats or "html" in formats:
        from genfit.export.deviation import signed_deviation, write_deviation
        pts = points if points is not None else _scan_points(result, cloud)
        dev, which = signed_deviation([p for inst in result.instances for p in inst.parts], pts)
        if "deviation" in formats:
            written += write_deviation(result, pts, dev, which, outdir)
        if "html" in formats:
            from genfit.export.report import write_report
            written.append(write_report(result, pts, dev, outdir / "report.html", plane_size))
    if "jsonld" in formats:
        from genfit.export.jsonld import write_jsonld
        written.append(write_jsonld(result, outdir / "model.jsonld", cad, base_iri, namespaces))
    return written
