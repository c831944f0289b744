"""genfit denoise / mesh / regularize / compare: read, run one step of the pipeline, write, report."""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from genfit.diagnostics import UsageError
from genfit.result import write_atomic


def _say(msg: str) -> None:
    from rich.console import Console
    Console(stderr=True).print(msg)


def _report(path: Path | None, data: dict) -> None:
    if path:
        write_atomic(Path(path), (json.dumps(data, indent=2) + "\n").encode())


def denoise_command(cloud: str, output: Path, iterations: int, voxel: str, std_ratio: float,
                    report: Path | None) -> None:
    from genfit.cloud import read_cloud
    from genfit.mesh.denoise import denoise
    from genfit.writers import write_cloud
    if iterations < 0:
        raise UsageError("must be >= 0", field="--iterations")
    if not std_ratio > 0:
        raise UsageError("must be > 0", field="--std-ratio")
    vox = None
    if voxel != "auto":
        try:
            vox = float(voxel)
        except ValueError:
            raise UsageError("must be a length in m, 0 (no averaging) or auto", field="--voxel") from None
        if vox < 0:
            raise UsageError("must be >= 0", field="--voxel")
    c = read_cloud(cloud)
    t = time.perf_counter()
    pts, rep = denoise(c.points, iterations=iterations, std_ratio=std_ratio, voxel=vox, path=cloud)
    write_cloud(output, pts)
    d = {**rep.to_dict(), "seconds": time.perf_counter() - t, "input": cloud, "output": str(output)}
    _report(report, d)
    _say(f"noise {rep.noise_before * 1000:.2f} mm before, {rep.noise_after * 1000:.2f} mm after "
         f"(thickness of neighbourhoods 4x wider than thick); {rep.outliers_removed} outliers removed, "
         f"{rep.points_out} points written to {output} ({d['seconds']:.1f} s)")


def mesh_command(cloud: str, output: Path, report: Path | None) -> None:
    from genfit.cloud import read_cloud
    from genfit.mesh.io import write_mesh
    from genfit.mesh.triangulate import mesh_cloud
    c = read_cloud(cloud)
    t = time.perf_counter()
    m = mesh_cloud(c.points, path=cloud)
    write_mesh(output, m.vertices, m.faces)
    edges = m.edges_sorted
    _, cnt = np.unique(edges, axis=0, return_counts=True)
    d = {"vertices": int(len(m.vertices)), "faces": int(len(m.faces)), "border_edges": int((cnt == 1).sum()),
         "non_manifold_edges": int((cnt > 2).sum()), "winding_consistent": bool(m.is_winding_consistent),
         "seconds": time.perf_counter() - t}
    _report(report, d)
    _say(f"{d['faces']} triangles on {d['vertices']} vertices, {d['non_manifold_edges']} non-manifold edges, "
         f"{d['border_edges']} border edges; wrote {output} ({d['seconds']:.1f} s)")


def regularize_command(mesh: str, output: Path, model: str | None, report: Path | None,
                       cloud: str | None = None, delta1: float | None = None, delta2: float | None = None) -> None:
    from genfit.mesh.io import read_mesh, write_mesh
    from genfit.mesh.regularize import regularize
    if delta1 is not None and not 0 < delta1 < 90:
        raise UsageError("must be an angle in degrees between 0 and 90", field="--delta1")
    if delta2 is not None and not delta2 > 0:
        raise UsageError("must be a length in m, > 0", field="--delta2")
    m = read_mesh(mesh)
    pts = None
    if cloud:
        from genfit.cloud import read_cloud
        pts = read_cloud(cloud).points
    t = time.perf_counter()
    r = regularize(m.vertices, m.faces, cloud=pts, delta1_deg=delta1, delta2=delta2)
    extra = {}
    if model:
        from genfit.mesh.model import project_on_model
        from genfit.result import load_result
        r.vertices, extra = project_on_model(r.vertices, load_result(model))
    write_mesh(output, r.vertices, r.faces)
    d = {**r.report(), "model": extra or None, "seconds": time.perf_counter() - t}
    _report(report, d)
    th = r.thresholds
    _say(f"{len(r.planes)} planes (delta1 {th['delta1_deg']:.1f} deg, delta2 {th['delta2_m'] * 1000:.2f} mm), "
         f"{len(r.lines)} lines (beta {th['beta_m'] * 1000:.2f} mm); {r.moved['projected']} vertices projected, "
         f"{r.moved['line_vertices']} new vertices on the lines, {r.moved['corner_vertices']} at corners; "
         f"wrote {output} ({d['seconds']:.1f} s)")


def compare_command(mesh: str, reference: str, outdir: Path, samples: int) -> None:
    from rich.console import Console
    from rich.table import Table

    from genfit.mesh.compare import compare, vertex_deviation
    from genfit.mesh.io import read_mesh, write_mesh
    if samples < 1000:
        raise UsageError("must be at least 1000", field="--samples")
    m, ref = read_mesh(mesh), read_mesh(reference)
    res = compare(m, ref, samples=samples)
    res.update({"mesh": mesh, "reference": reference})
    outdir = Path(outdir)
    _report(outdir / "compare.json", res)
    write_mesh(outdir / "deviation.ply", m.vertices, m.faces, {"deviation": vertex_deviation(m, ref)})
    t = Table(title=f"{Path(mesh).name} against {Path(reference).name}")
    for c in ("features", "samples", "accuracy (mean |d|)", "flatness (std d)"):
        t.add_column(c, justify="right" if c != "features" else "left")
    pl, ed = res["planes"], res["edges"]
    t.add_row("planes", str(pl["samples"]), f"{pl['accuracy_m'] * 1000:.3f} mm", f"{pl['flatness_m'] * 1000:.3f} mm")
    if ed:
        t.add_row("edges", str(ed["samples"]), f"{ed['accuracy_m'] * 1000:.3f} mm", f"{ed['flatness_m'] * 1000:.3f} mm")
    Console().print(t)
    Console().print(f"wrote {outdir / 'compare.json'}, {outdir / 'deviation.ply'}")

