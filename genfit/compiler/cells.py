"""The global search's points sorted into a plane grid of cells, for the kernels' `culled` sums
(compiler.kernelgen): a candidate visits only the cells that its parts' boxes, grown by the
distance beyond which a point's term is exactly 1, cover.

A generation scores ~100 candidates on the same subsample ~40 times per sigma stage, and a
candidate (a row of columns, a flight of steps) lies near a small part of the scan: at the 2M
temple's first sigma (0.4 m) a row's boxes cover about a fifth of its plan, at 0.05 m a
twentieth. The grid spans the points' two widest axes (a scene's plan), with about CELL_POINTS
points per cell; along each row of cells the points are contiguous, so the cells a box covers
are a few runs that the kernel sums in place, as a whole scan's.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CELL_POINTS = 8      # points per cell on average (over the box's plan, occupied or not)
MAX_CELLS = 4096     # per grid: the scan of a candidate's cell stamps stays far below its points' cost
MIN_POINTS = 2048    # smaller point sets are scanned whole


@dataclass(frozen=True)
class Cells:
    """points sorted by cell (x, y, z columns of dtype `ft`, the kernels' `soa`) and the grid:
    cell (i, j) of axes (ax0, ax1) holds the points starts[j nx + i] <= k < starts[j nx + i + 1]."""

    soa: tuple
    starts: np.ndarray
    ax0: int
    ax1: int
    g0: float
    g1: float
    icell: float
    nx: int
    ny: int

    @classmethod
    def of(cls, points: np.ndarray, ft) -> Cells:
        p = np.asarray(points, float)
        lo, hi = p.min(axis=0), p.max(axis=0)
        ext = np.maximum(hi - lo, 1e-9)
        ax0, ax1 = (int(a) for a in np.sort(np.argsort(ext)[::-1][:2]))
        cells = int(np.clip(len(p) // CELL_POINTS, 1, MAX_CELLS))
        size = float(np.sqrt(ext[ax0] * ext[ax1] / cells))
        nx = int(np.clip(np.ceil(ext[ax0] / size), 1, MAX_CELLS))
        ny = int(np.clip(np.ceil(ext[ax1] / size), 1, max(1, MAX_CELLS // nx)))
        size = max(size, float(ext[ax0]) / nx, float(ext[ax1]) / ny) * (1 + 1e-9)
        i = np.minimum(((p[:, ax0] - lo[ax0]) / size).astype(np.int64), nx - 1)
        j = np.minimum(((p[:, ax1] - lo[ax1]) / size).astype(np.int64), ny - 1)
        key = j * nx + i
        order = np.argsort(key, kind="stable")
        starts = np.zeros(nx * ny + 1, np.int64)
        np.cumsum(np.bincount(key, minlength=nx * ny), out=starts[1:])
        q = np.asarray(p[order], ft)
        soa = tuple(np.ascontiguousarray(q[:, k]) for k in range(3))
        return cls(soa, starts, ax0, ax1, float(lo[ax0]), float(lo[ax1]), 1.0 / size, nx, ny)

    def bind(self, culled, cut: float):
        """culled as a kernel of compiler.shares.run_shares' signature (tab, c0, c1, x, y, z, i0, i1,
        inv, out): the sums of candidates c0 .. c1 over every point, with points farther than
        cut from every part's box left out (they count 1 each); i0, i1 are ignored."""
        args = (self.starts, self.ax0, self.ax1, self.g0, self.g1, self.icell, self.nx, self.ny, float(cut))

        def kern(tab, c0, c1, x, y, z, i0, i1, inv, out):
            culled(tab, c0, c1, x, y, z, *args, inv, out)
        return kern
