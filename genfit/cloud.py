"""Read and validate point clouds (PLY, PCD, XYZ/PTS/CSV/TXT, LAS/LAZ, E57); ROI; noise estimate.

Points are float64 in the file's own coordinates. Non-finite rows are dropped and counted.
Every failure is an InputError naming the file.
"""
from __future__ import annotations

import hashlib
import os
import weakref
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from genfit.diagnostics import InputError

FORMATS = {".ply": "ply", ".pcd": "pcd", ".xyz": "text", ".pts": "text", ".csv": "text", ".txt": "text",
           ".asc": "text", ".las": "las", ".laz": "las", ".e57": "e57"}


@dataclass
class Cloud:
    """points : (n, 3) float64, metres, in the file's coordinates times `unit` (metres per unit of
    the file: --cloud-unit) minus `offset` (zero unless `recentred`)."""

    points: np.ndarray
    path: str
    sha256: str
    n_read: int
    n_dropped: int
    n_roi_removed: int = 0
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    meta: dict = field(default_factory=dict)
    unit: float = 1.0

    def info(self) -> dict:
        return {"path": self.path, "sha256": self.sha256, "points": int(len(self.points)),
                "points_read": self.n_read, "non_finite_dropped": self.n_dropped,
                "outside_roi": self.n_roi_removed, "offset": list(self.offset), "unit_m": self.unit}

    def recentred(self, origin) -> "Cloud":
        """The same cloud with `origin` (file coordinates) subtracted; `offset` records it. Where
        that moves nothing (a cloud within RECENTRE_BEYOND of its origin), a read-only view of
        the same points: no copy (2M points: 48 MB, ~0.1 s)."""
        origin = np.asarray(origin, float)
        shift = origin - np.asarray(self.offset, float)
        if np.any(shift):
            pts = self.points - shift
        else:
            pts = self.points.view()
            pts.flags.writeable = False
        return Cloud(pts, self.path, self.sha256, self.n_read, self.n_dropped, self.n_roi_removed,
                     tuple(float(v) for v in origin), dict(self.meta), self.unit)


RECENTRE_BEYOND = 1000.0  # m: farther than this from the origin, a cloud is fitted about its own centre


_BOXES: dict[int, tuple] = {}  # id of a frozen array -> (its weak reference, lo, hi)


def bbox(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) of (n, d) points. numpy's min over axis 0 of an (n, 3) array runs a strided loop
    (2M points: 0.15 s for both), a column at a time 0.025 s; a C-ordered array seen as rows of
    16 points (n / 16, 16 d) reduces 48 contiguous columns at once, 0.015 s.

    The box of a frozen array (read-only, owning its data, so nothing can change it: fit.pool's
    points left) is computed once: an extraction asks for it ~6 times per instance (the search's
    scan box, the chance and plane tests' volumes), 20-30 ms each at 2M points."""
    frozen = isinstance(points, np.ndarray) and not points.flags.writeable and points.base is None
    if frozen:
        hit = _BOXES.get(id(points))
        if hit is not None and hit[0]() is points:
            return hit[1].copy(), hit[2].copy()
    lo, hi = _bbox(points)
    if frozen:
        key = id(points)
        _BOXES[key] = (weakref.ref(points, lambda _, key=key: _BOXES.pop(key, None)), lo.copy(), hi.copy())
    return lo, hi


def _bbox(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n, k = points.shape
    if points.flags.c_contiguous and n >= 64:
        m = n - n % 16
        bulk = points[:m].reshape(-1, 16 * k)
        lo = bulk.min(axis=0).reshape(16, k).min(axis=0)
        hi = bulk.max(axis=0).reshape(16, k).max(axis=0)
        if m < n:
            lo, hi = np.minimum(lo, points[m:].min(axis=0)), np.maximum(hi, points[m:].max(axis=0))
        return lo, hi
    lo = np.array([points[:, i].min() for i in range(k)])
    hi = np.array([points[:, i].max() for i in range(k)])
    return lo, hi


def choose_origin(points: np.ndarray) -> tuple[float, float, float]:
    """Where to re-centre: the box centre rounded to whole metres when the cloud lies more than
    RECENTRE_BEYOND from the origin (georeferenced scans: UTM easting/northing), else the origin.
    In float32 a 5e6 m coordinate resolves only 0.5 m; about the centre it resolves microns."""
    if len(points) == 0:
        return (0.0, 0.0, 0.0)
    c = sum(bbox(points)) / 2
    if float(np.abs(c).max()) <= RECENTRE_BEYOND:
        return (0.0, 0.0, 0.0)
    return tuple(float(v) for v in np.round(c))


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _read_ply(path: Path) -> np.ndarray:
    from plyfile import PlyData
    try:
        ply = PlyData.read(str(path))
    except Exception as e:  # plyfile raises many kinds on bad input
        raise InputError(f"not a readable PLY file ({_short(e)})", file=str(path)) from None
    names = [el.name for el in ply.elements]
    if "vertex" not in names:
        raise InputError(f"PLY file has no 'vertex' element (elements: {', '.join(names) or 'none'})",
                         file=str(path))
    v = ply["vertex"].data
    missing = [c for c in "xyz" if c not in (v.dtype.names or ())]
    if missing:
        raise InputError(f"PLY vertices lack {', '.join(missing)}", file=str(path))
    return np.stack([np.asarray(v[c], np.float64) for c in "xyz"], axis=1)


def _read_pcd(path: Path) -> np.ndarray:
    try:
        from pypcd4 import PointCloud
        pc = PointCloud.from_path(str(path))
        fields = list(pc.fields)
        if not all(c in fields for c in "xyz"):
            raise InputError(f"PCD fields {fields} lack x, y or z", file=str(path))
        return np.asarray(pc.numpy(("x", "y", "z")), np.float64)
    except InputError:
        raise
    except Exception as e:
        raise InputError(f"not a readable PCD file ({_short(e)})", file=str(path)) from None


def _read_text(path: Path) -> np.ndarray:
    rows, bad = [], 0
    with open(path, "r", encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, 1):
            s = line.replace(",", " ").replace(";", " ").split()
            if not s:
                continue
            try:
                vals = [float(x) for x in s[:3]]
            except ValueError:
                if rows:  # a header is fine, junk after data is not
                    raise InputError(f"line {lineno}: expected numbers x y z, got {line.strip()[:40]!r}",
                                     file=str(path)) from None
                bad += 1
                if bad > 20:
                    break
                continue
            if len(vals) < 3:
                if len(s) == 1 and not rows:  # .pts point count
                    continue
                raise InputError(f"line {lineno}: expected 3 coordinates, got {len(vals)}", file=str(path))
            rows.append(vals)
    if not rows:
        raise InputError("no x y z rows found", file=str(path))
    return np.asarray(rows, np.float64)


def _read_las(path: Path) -> np.ndarray:
    try:
        import laspy
        las = laspy.read(str(path))
        return np.stack([np.asarray(las.x, np.float64), np.asarray(las.y, np.float64),
                         np.asarray(las.z, np.float64)], axis=1)
    except Exception as e:
        raise InputError(f"not a readable LAS/LAZ file ({_short(e)})", file=str(path)) from None


def _read_e57(path: Path) -> np.ndarray:
    try:
        import pye57
        e = pye57.E57(str(path))
        chunks = []
        for i in range(e.scan_count):
            d = e.read_scan(i, ignore_missing_fields=True, transform=True)
            chunks.append(np.stack([d["cartesianX"], d["cartesianY"], d["cartesianZ"]], 1).astype(np.float64))
        return np.concatenate(chunks) if chunks else np.zeros((0, 3))
    except Exception as e:
        raise InputError(f"not a readable E57 file ({_short(e)})", file=str(path)) from None


_READERS = {"ply": _read_ply, "pcd": _read_pcd, "text": _read_text, "las": _read_las, "e57": _read_e57}


def _short(e: Exception) -> str:
    s = str(e).strip().splitlines()
    return (s[0][:160] if s else type(e).__name__)


def read_cloud(path: str, roi: tuple[float, ...] | None = None, select: np.ndarray | None = None,
               unit: float = 1.0) -> Cloud:
    """Read a cloud file; keep the points of `select` (indices in the file's order) if given; drop
    non-finite rows; scale to metres by `unit` (metres per unit of the file); keep points inside
    roi (xmin,ymin,zmin,xmax,ymax,zmax, metres)."""
    p = Path(path)
    if p.is_dir():
        raise InputError("is a directory, not a point cloud", file=path)
    if not p.exists():
        raise InputError("no such file", file=path)
    if not os.access(p, os.R_OK):
        raise InputError("permission denied", file=path)
    if p.stat().st_size == 0:
        raise InputError("file is empty", file=path)
    from genfit.photogrammetry import is_bundler, is_colmap, read_sfm
    kind = "sfm" if is_colmap(p) or is_bundler(p) else FORMATS.get(p.suffix.lower())
    if kind is None:
        raise InputError(f"unknown cloud format '{p.suffix}'", file=path,
                         hint="supported: " + ", ".join(sorted(FORMATS)) + ", COLMAP points3D.txt/.bin, Bundler .out")
    # the sha256 in a thread while the file is parsed (hashlib releases the GIL; 48 MB: ~0.07 s)
    from concurrent.futures import ThreadPoolExecutor
    hasher = ThreadPoolExecutor(1)
    digest = hasher.submit(file_sha256, p)
    hasher.shutdown(wait=False)
    pts = read_sfm(p) if kind == "sfm" else _READERS[kind](p)
    if select is not None:
        if len(select) and int(np.max(select)) >= len(pts):
            raise InputError(f"the selection's point index {int(np.max(select))} is beyond the cloud's "
                             f"{len(pts)} points", file=path, hint="indices count from 0 in the file's order")
        pts = pts[np.unique(select)]
    n_read = len(pts)
    # a finite sum has no NaN or infinity in it (2M points: 5 ms, where the test of every value
    # and the copy took 0.1 s); else, or on overflow, every row is tested
    with np.errstate(over="ignore", invalid="ignore"):  # an overflowing sum is not the user's concern
        total = np.sum(pts)
    finite = np.ones(n_read, bool) if np.isfinite(total) else np.isfinite(pts).all(axis=1)
    if not finite.all():
        pts = pts[finite]
    if len(pts) == 0:
        what = f"all {n_read} points are NaN or infinite" if n_read else "the file holds no points"
        raise InputError(f"no usable points: {what}", file=path)
    if unit != 1.0:
        pts = pts * unit
        with np.errstate(over="ignore", invalid="ignore"):
            if not np.isfinite(np.sum(pts)):
                raise InputError(f"the coordinates times the unit ({unit:g} m) are beyond floating point",
                                 file=path, hint="check --cloud-unit")
    n_roi = 0
    if roi is not None:
        lo, hi = np.asarray(roi[:3], float), np.asarray(roi[3:], float)
        inside = np.all((pts >= lo) & (pts <= hi), axis=1)
        if not inside.any():
            span = ",".join(f"{v:g}" for v in np.concatenate([pts.min(0), pts.max(0)]))
            raise InputError(f"no points inside --roi {','.join(f'{v:g}' for v in roi)} "
                             f"(the cloud spans {span})", file=path)
        n_roi = int((~inside).sum())
        pts = pts[inside]
    return Cloud(np.ascontiguousarray(pts), str(path), digest.result(), n_read, int(n_read - np.count_nonzero(finite)),
                 n_roi, unit=float(unit))


def cell_keys(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(key per point, cells per axis) of the cubic cells of side h over the box lo..hi. The key
    is combined in float64 where it is exact (fewer than 2^52 cells), 2.5x faster at 2M points
    than in int64 (one temporary instead of five)."""
    dims = np.floor((hi - lo) / h).astype(np.int64) + 1
    q = np.subtract(points, lo)
    q /= h
    np.floor(q, out=q)
    if float(np.prod(dims.astype(float))) < 2.0 ** 52:
        return ((q[:, 0] * float(dims[1]) + q[:, 1]) * float(dims[2]) + q[:, 2]).astype(np.int64), dims
    ijk = q.astype(np.int64)
    return (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2], dims


def first_cell_size(lo: np.ndarray, hi: np.ndarray, n: int, per_cell: int) -> float:
    """The cell side that would put per_cell of n points in each cell if they filled the box
    evenly (each side at least 1e-3 of the longest); callers refine it by the occupancy it gives."""
    ext = hi - lo
    return max(float(np.cbrt(np.prod(np.maximum(ext, 1e-3 * ext.max() + 1e-12)) * per_cell / max(n, 1))), 1e-9)


BITMAP_CELLS = 1 << 27  # boxes of up to this many cells are tested with a bitmap, larger ones by sorting


def in_cells(keys: np.ndarray, chosen: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """Whether each key is among `chosen`: a bitmap of every cell of the box when it is small
    enough (one pass; a 40 m temple at 0.25 m cells is 1M cells), else np.isin (a sort)."""
    total = int(np.prod(dims.astype(float)))
    if total > BITMAP_CELLS:
        return np.isin(keys, chosen)
    seen = np.zeros(total, bool)
    seen[chosen] = True
    return seen[keys]


def occupied_cells(keys: np.ndarray, dims: np.ndarray) -> int:
    """How many distinct cells the keys name (a bitmap pass when the box is small enough)."""
    if not len(keys):
        return 0
    total = int(np.prod(dims.astype(float)))
    if total <= BITMAP_CELLS:
        seen = np.zeros(total, bool)
        seen[keys] = True
        return int(np.count_nonzero(seen))
    return int(len(np.unique(keys)))


def neighbour_keys(ijk: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """Keys (as cell_keys combines them) of the 3 x 3 x 3 cells around each cell ijk (k, 3) that
    lie inside a box of dims cells (repeats included)."""
    off = np.stack(np.meshgrid(*[np.arange(-1, 2)] * 3, indexing="ij"), -1).reshape(-1, 3)
    nb = (ijk[:, None, :] + off[None]).reshape(-1, 3)
    nb = nb[((nb >= 0) & (nb < dims)).all(1)]
    return (nb[:, 0] * dims[1] + nb[:, 1]) * dims[2] + nb[:, 2]
