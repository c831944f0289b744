"""Write point clouds (binary PLY via plyfile, or XYZ text), atomically."""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from genfit.diagnostics import UsageError
from genfit.result import write_atomic


def write_cloud(path: Path, points: np.ndarray, scalars: dict[str, np.ndarray] | None = None) -> None:
    """points : (n, 3) float, written as float64 so georeferenced magnitudes survive."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".ply":
        from plyfile import PlyData, PlyElement
        fields = [("x", "f8"), ("y", "f8"), ("z", "f8")] + [(k, "f4") for k in (scalars or {})]
        arr = np.empty(len(points), dtype=fields)
        for i, c in enumerate("xyz"):
            arr[c] = points[:, i]
        for k, v in (scalars or {}).items():
            arr[k] = v
        buf = io.BytesIO()
        PlyData([PlyElement.describe(arr, "vertex")], text=False).write(buf)
        write_atomic(path, buf.getvalue())
    elif suffix in (".xyz", ".txt", ".pts", ".csv"):
        buf = io.StringIO()
        np.savetxt(buf, points, fmt="%.9g", delimiter="," if suffix == ".csv" else " ")
        write_atomic(path, buf.getvalue().encode())
    else:
        raise UsageError(f"cannot write '{suffix}' clouds", field=str(path), hint="use .ply or .xyz")
