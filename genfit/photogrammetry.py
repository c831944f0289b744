"""Sparse clouds of structure-from-motion tools: COLMAP `points3D.txt` / `points3D.bin` and
Bundler `bundle.out`. (Dense PLY from COLMAP or OpenMVS is plain PLY: genfit.cloud reads it.)

COLMAP text: `POINT3D_ID X Y Z R G B ERROR TRACK[]` per line, `#` comments; ids need not be
contiguous. COLMAP binary: uint64 count, then per point uint64 id, 3 float64, 3 uint8, float64
error, uint64 track length and that many (uint32 image, uint32 point2D) pairs.
Bundler v0.3: header `# Bundle file v0.3`, `num_cameras num_points`, 5 lines per camera, then
per point three lines: position, colour, view list.
"""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from genfit.diagnostics import InputError


def is_colmap(path: Path) -> bool:
    return path.name.lower() in ("points3d.txt", "points3d.bin")


def is_bundler(path: Path) -> bool:
    return path.suffix.lower() == ".out"


def read_colmap_text(path: Path) -> np.ndarray:
    rows = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, 1):
            s = line.split()
            if not s or s[0].startswith("#"):
                continue
            try:
                rows.append([float(s[1]), float(s[2]), float(s[3])])
            except (IndexError, ValueError):
                raise InputError(f"line {lineno}: expected 'POINT3D_ID X Y Z R G B ERROR TRACK...', got "
                                 f"{line.strip()[:40]!r}", file=str(path)) from None
    if not rows:
        raise InputError("no points in this COLMAP points3D.txt", file=str(path))
    return np.asarray(rows, np.float64)


def read_colmap_binary(path: Path) -> np.ndarray:
    data = path.read_bytes()
    try:
        (n,) = struct.unpack_from("<Q", data, 0)
        off, out = 8, np.empty((n, 3))
        for i in range(n):
            _, x, y, z = struct.unpack_from("<Qddd", data, off)
            off += 8 + 24 + 3 + 8
            (track,) = struct.unpack_from("<Q", data, off)
            off += 8 + 8 * track
            out[i] = (x, y, z)
    except struct.error:
        raise InputError("truncated COLMAP points3D.bin", file=str(path)) from None
    if off != len(data):
        raise InputError(f"COLMAP points3D.bin has {len(data) - off} bytes after its {n} points", file=str(path))
    return out


def read_bundler(path: Path) -> np.ndarray:
    lines = [ln for ln in path.read_text(encoding="utf-8", errors="replace").splitlines()]
    body = [ln for ln in lines if not ln.startswith("#")]
    try:
        n_cam, n_pts = (int(v) for v in body[0].split()[:2])
        k = 1 + 5 * n_cam
        out = np.empty((n_pts, 3))
        for i in range(n_pts):
            out[i] = [float(v) for v in body[k + 3 * i].split()[:3]]
    except (IndexError, ValueError):
        raise InputError("not a Bundler v0.3 bundle.out (header 'num_cameras num_points', 5 lines per camera, "
                         "3 per point)", file=str(path)) from None
    return out


def read_sfm(path: Path) -> np.ndarray:
    if path.name.lower() == "points3d.bin":
        return read_colmap_binary(path)
    if path.name.lower() == "points3d.txt":
        return read_colmap_text(path)
    return read_bundler(path)
