"""Meshes in and out (PLY, OBJ, STL via trimesh), atomically, with errors that name the file."""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from genfit.diagnostics import InputError, UsageError
from genfit.result import write_atomic

MESH_FORMATS = (".ply", ".obj", ".stl")


def read_mesh(path: str):
    import trimesh
    p = Path(path)
    if p.is_dir():
        raise InputError("is a directory, not a mesh", file=path)
    if not p.exists():
        raise InputError("no such file", file=path)
    if p.suffix.lower() not in MESH_FORMATS:
        raise InputError(f"unknown mesh format '{p.suffix}'", file=path, hint="PLY, OBJ or STL")
    if p.stat().st_size == 0:
        raise InputError("file is empty", file=path)
    try:
        m = trimesh.load(str(p), force="mesh", process=False)
    except Exception as e:
        raise InputError(f"not a readable mesh ({type(e).__name__}: {str(e)[:80]})", file=path) from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
        raise InputError("holds no triangles (a point cloud? run genfit mesh on it first)", file=path)
    if not np.isfinite(m.vertices).all():
        raise InputError("has NaN or infinite vertex coordinates", file=path)
    return m


def write_mesh(path: Path, vertices, faces, vertex_scalars: dict | None = None) -> Path:
    """PLY (binary; vertex_scalars become vertex properties), OBJ or STL."""
    import trimesh
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_FORMATS:
        raise UsageError(f"cannot write '{suffix}' meshes", field=str(path), hint="use .ply, .obj or .stl")
    if suffix == ".ply" and vertex_scalars:
        from plyfile import PlyData, PlyElement
        v = np.empty(len(vertices), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")] +
                     [(k, "f4") for k in vertex_scalars])
        for i, c in enumerate("xyz"):
            v[c] = vertices[:, i]
        for k, a in vertex_scalars.items():
            v[k] = a
        f = np.empty(len(faces), dtype=[("vertex_indices", "i4", (3,))])
        f["vertex_indices"] = faces
        buf = io.BytesIO()
        PlyData([PlyElement.describe(v, "vertex"), PlyElement.describe(f, "face")], text=False).write(buf)
        write_atomic(path, buf.getvalue())
        return path
    data = trimesh.Trimesh(vertices, faces, process=False).export(file_type=suffix[1:])
    write_atomic(path, data if isinstance(data, bytes) else data.encode())
    return path
