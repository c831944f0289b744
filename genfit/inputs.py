"""The fit command's inputs checked and read before any fitting: the output folder (tried, not
made), a file's length unit (--cloud-unit, --mesh-unit), and the cloud cut to its region."""
from __future__ import annotations

import os
from pathlib import Path

from genfit.diagnostics import UsageError


def check_outdir(outdir: Path) -> None:
    """-o: a folder, or one that can be made, where a file can be written (tried with a temporary
    file in it or its nearest existing parent, removed at once: permission bits do not tell root's
    or a read-only file system's answer). Nothing is created here."""
    import tempfile
    if outdir.exists() and not outdir.is_dir():
        raise UsageError("exists and is not a folder", field=f"-o {outdir}")
    probe = outdir.absolute()
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise UsageError(f"cannot be made: {probe} is not a folder", field=f"-o {outdir}")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".genfit-probe-", dir=probe)
    except OSError as e:
        raise UsageError(f"cannot write in {probe}: {e.strerror or e}", field=f"-o {outdir}") from None
    os.close(fd)
    os.unlink(tmp)


IMPERIAL = {"in": 0.0254, "ft": 0.3048}  # file units only: `in` is a keyword of the model language


def length_unit(value: str, field: str) -> float:
    """A file's length unit (--mesh-unit, --cloud-unit: mm, cm, m, in, ft or a length such as
    2.54cm) checked, in metres."""
    from genfit.genmodel.units import LENGTH, UNITS, parse_quantity
    t = value.strip()
    hint = "e.g. mm, cm, m, in, ft or 2.54cm"
    if t in IMPERIAL:
        return IMPERIAL[t]
    try:
        v, dim = parse_quantity("1" + t if t in UNITS else t)
    except (ValueError, KeyError):
        raise UsageError(f"'{value}' is not a length", field=field, hint=hint) from None
    if dim != LENGTH or not v > 0:
        raise UsageError(f"'{value}' is not a positive length", field=field, hint=hint)
    return v


def read_region(cloud_path, region, roi_points, unit: float = 1.0):
    """The cloud in metres (unit: metres per unit of the file) cut to --roi (a box, metres) and
    --roi-points (a selection, see genfit.roi); returns the cloud and a record of the selection
    for result.json (None without one)."""
    from genfit.cloud import file_sha256, read_cloud
    if not roi_points:
        return read_cloud(cloud_path, region, unit=unit), None
    from genfit.roi import read_selection
    kind, values = read_selection(roi_points)
    if kind == "indices":
        cloud = read_cloud(cloud_path, region, select=values, unit=unit)
    else:  # the selected points themselves are the data
        cloud = read_cloud(roi_points, region, unit=unit)
    return cloud, {"file": str(roi_points), "sha256": file_sha256(Path(roi_points)), "kind": kind,
                   "points": int(len(cloud.points))}


def check_spread(points, path: str) -> None:
    """A cloud whose points lie at one place or along one line holds no surface to fit: an error
    about the cloud (a model's scan-relative ranges would be empty, and a fit underdetermined)."""
    import numpy as np
    from genfit.diagnostics import InputError
    if len(points) < 3:
        raise InputError(f"only {len(points)} point{'s' if len(points) != 1 else ''}: no surface to fit", file=path,
                         hint="check the file and --roi")
    pts = points if len(points) <= 100_000 else points[np.random.default_rng(0).choice(len(points), 100_000, False)]
    x = pts - pts.mean(axis=0)
    sv = np.linalg.svd(x.T @ x, compute_uv=False) ** 0.5
    if sv[0] <= 1e-12 * float(np.abs(points).max()):
        raise InputError(f"all {len(points)} points lie at one place: no surface to fit", file=path,
                         hint="check the file and --roi")
    if sv[1] <= 1e-9 * sv[0]:
        raise InputError(f"the {len(points)} points lie along one line: no surface to fit", file=path,
                         hint="check the file and --roi")
