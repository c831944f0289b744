"""Grid culling (paper 1's hashed grid): the cloud bucketed once into cubic cells, so that a pass
over "the points near the model" visits only the cells that can hold one.

A distance to a surface is 1-Lipschitz, so a cell whose centre lies farther than `cut + r` from
the model (r the cell's half-diagonal) holds no point within `cut`: the model is measured at the
centres of blocks of SUPER^3 cells, then at the occupied cells' centres in the blocks kept, the
points of the remaining cells are gathered and measured exactly, and every point of a culled
cell lies beyond `cut`. For paper 1's objective such a point contributes
1 - exp(-d^2/sigma^2) >= 1 - exp(-cut^2/sigma^2), i.e. 1 to within exp(-36) at cut = 6 sigma:
culled and full-scan values agree far within 1e-6 relative (tests/test_grid.py).

Points can be taken out (an instance's inliers, `remove`) without rebuilding the grid.

The robust objective needs no gathering at all (`ranges`, fit.objective.culled_value): the kept
cells are runs of the cell-sorted points, which the native kernel sums in place; a removed point
sits at FAR in those arrays, where its term is exactly 1 like a culled point's.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from genfit.cloud import bbox, cell_keys, first_cell_size, neighbour_keys, occupied_cells

FAR = 1e9              # where a removed point sits in the kernels' copies of the sorted points (m)
SUPER = 4              # cells per side of the blocks the model is tested against first ...
BLOCKS_FROM = 8_192    # ... in grids of more cells (~500k points and up). A culled evaluation of the 2M
                       # temple's row, grown from one row's part of the scene (10k cells) to all of it (31k):
                       # 0.98-1.17x in two levels (5 runs), 0.99-1.46x testing every cell (7 runs), ~2 ms either way
POINTS_PER_CELL = 64   # the cell size aims at this many points per occupied cell
MIN_CULL_POINTS = 50_000  # smaller clouds are scanned whole: the cells would cost more than they save


COUNTING_CELLS = 1 << 22  # boxes of up to this many cells are sorted by counting (the counts' array: 32 MB)
RADIX_CELLS = 1 << 16     # ... and of up to this many (keys of 16 bits) by numpy's radix argsort


def _bucket_py(points, keys, first):
    """(order, points[order]) of the counting sort of keys, first[c] the first place of cell c
    (the points of a cell in their cloud order); compiled by numba (_bucket)."""
    n = len(keys)
    at = first.copy()
    order = np.empty(n, np.int64)
    out = np.empty((n, 3))
    for i in range(n):
        c = keys[i]
        p = at[c]
        at[c] = p + 1
        order[p] = i
        out[p, 0] = points[i, 0]
        out[p, 1] = points[i, 1]
        out[p, 2] = points[i, 2]
    return order, out


@functools.cache
def _bucket_kernel():
    """_bucket_py compiled (numba's disk cache), numba imported when a grid is first built: a fit
    without a grid does not wait for its import (~0.4 s) before the kernels' loading thread."""
    from numba import njit
    return njit(cache=True, nogil=True)(_bucket_py)


def _bucket(points, keys, first):
    return _bucket_kernel()(points, keys, first)


@dataclass
class Near:
    """The points within `cut` of a model: their coordinates, their distances, their indices into
    the cloud, and how many of the cloud's (alive) points lie beyond."""

    points: np.ndarray
    d: np.ndarray
    index: np.ndarray
    n_far: int


class CellGrid:
    """points (n, 3) sorted into cells of side h (chosen so that occupied cells hold about
    POINTS_PER_CELL points each, unless given)."""

    def __init__(self, points: np.ndarray, h: float | None = None):
        given = h is not None
        self.points = np.asarray(points, float)
        n = len(self.points)
        self.lo, self.points_hi = bbox(self.points) if n else (np.zeros(3), np.ones(3))
        if not given:  # a first guess from the box; then refined by the occupancy it gives
            h = first_cell_size(self.lo, self.points_hi, n, POINTS_PER_CELL)
        for attempt in range(3):  # the occupancy of a size is counted without sorting; one sort at the end
            keys, dims = self._keys(h)
            per = n / max(occupied_cells(keys, dims), 1)
            if given or attempt == 2 or 0.5 < per / POINTS_PER_CELL < 2:
                break
            h *= float(np.sqrt(POINTS_PER_CELL / per))  # surface scans: points per cell grow as h^2
        total = float(np.prod(dims.astype(float)))
        if n and total <= COUNTING_CELLS:  # a counting sort: one pass (the 2M temple: 0.05 s, not 0.85)
            sizes = np.bincount(keys, minlength=int(total))
            occupied = np.flatnonzero(sizes)
            first = np.cumsum(sizes) - sizes
            if total <= RADIX_CELLS:  # the same order (stable: a cell's points in cloud order) without numba,
                # whose first load in a fresh process (~1.2 s, holding its compiler's lock) the numba
                # counting sort would wait for; the 2M temple's 32k cells: 0.25 s, the GIL released
                order = np.argsort(keys.astype(np.uint16), kind="stable")
                self.sorted = np.take(self.points, order, axis=0)
            else:
                order, self.sorted = _bucket(self.points, keys, first)
            starts = first[occupied]
        else:
            order = np.argsort(keys)  # within a cell the order does not matter
            self.sorted = self.points[order]
            k = keys[order]
            starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]]) if n else np.zeros(0, int)
        self.h = float(h)
        self.order = order                      # sorted position -> index into the cloud
        self.starts = starts
        self.counts = np.diff(np.r_[starts, n])
        ijk = np.floor((self.sorted[starts] - self.lo) / self.h)
        self.centres = self.lo + (ijk + 0.5) * self.h
        self.radius = self.h * np.sqrt(3) / 2   # half-diagonal of a cell
        self.alive = np.ones(n, bool)           # by sorted position
        self.n_alive = n
        self._inv = None                        # cloud index -> sorted position, when first needed
        self._soa: dict[bool, tuple] = {}       # float64 / float32 x, y, z of the sorted points

    def _keys(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        return cell_keys(self.points, self.lo, self.points_hi, h)

    @property
    def n_cells(self) -> int:
        return len(self.starts)

    def remove(self, index: np.ndarray) -> None:
        """Take the cloud's points `index` (indices into `points`) out of every later pass."""
        if self._inv is None:
            self._inv = np.empty(len(self.order), np.int64)
            self._inv[self.order] = np.arange(len(self.order))
        pos = self._inv[np.asarray(index, np.int64)]
        self.n_alive -= int(self.alive[pos].sum())
        self.alive[pos] = False
        for cols in self._soa.values():
            for c in cols:
                c[pos] = FAR

    def soa(self, double: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The sorted points as contiguous x, y, z columns (float64 or float32) for the native
        kernels, removed points at FAR; made when first asked for."""
        if double not in self._soa:
            ft = np.float64 if double else np.float32
            cols = tuple(np.ascontiguousarray(self.sorted[:, k], ft) for k in range(3))
            for c in cols:
                c[~self.alive] = FAR
            self._soa[double] = cols
        return self._soa[double]

    def ranges(self, distance, cut: float) -> tuple[np.ndarray, np.ndarray, int]:
        """(r0, r1, m): the runs r0[r] <= position < r1[r] of sorted points in the cells
        kept_cells(distance, cut) (consecutive kept cells make one run), and m, the points they
        hold, removed ones too."""
        keep = self.kept_cells(distance, cut)
        if len(keep) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), 0
        brk = np.flatnonzero(np.diff(keep) != 1)
        first, last = keep[np.r_[0, brk + 1]], keep[np.r_[brk, len(keep) - 1]]
        r0, r1 = self.starts[first], self.starts[last] + self.counts[last]
        return r0, r1, int(np.sum(r1 - r0))

    @functools.cached_property
    def _blocks(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(cell indices block by block, each block's first place in them and its count, its
        centre) of the blocks of SUPER^3 cells that kept_cells tests first (the 2M temple: ~1,000
        blocks for 31,000 cells)."""
        sijk = np.floor((self.centres - self.lo) / (SUPER * self.h)).astype(np.int64)
        sdims = sijk.max(axis=0) + 1
        skey = (sijk[:, 0] * sdims[1] + sijk[:, 1]) * sdims[2] + sijk[:, 2]
        cells = np.argsort(skey, kind="stable")
        sk = skey[cells]
        starts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
        centres = self.lo + (sijk[cells[starts]] + 0.5) * (SUPER * self.h)
        return cells, starts, np.diff(np.r_[starts, len(sk)]), centres

    def kept_cells(self, distance, cut: float) -> np.ndarray:
        """The cells (ascending indices) that may hold a point within `cut` of the model whose
        distance function is `distance(points (m, 3)) -> (m,)`: those whose centre lies within
        cut + their half-diagonal (above BLOCKS_FROM cells, among the blocks whose centre lies
        within cut + theirs)."""
        if self.n_cells == 0:
            return np.zeros(0, np.int64)
        if self.n_cells <= BLOCKS_FROM:
            return np.flatnonzero(distance(self.centres) <= cut + self.radius)
        order, starts, counts, centres = self._blocks
        kb = np.flatnonzero(distance(centres) <= cut + SUPER * self.radius)
        if len(kb) == 0:
            return np.zeros(0, np.int64)
        c = counts[kb]
        cells = order[np.repeat(starts[kb] - np.cumsum(c) + c, c) + np.arange(int(c.sum()))]
        return np.sort(cells[distance(self.centres[cells]) <= cut + self.radius])

    def noise_blocks(self, rng: np.random.Generator, m: int, seeds: int = 100) -> tuple[np.ndarray, np.ndarray]:
        """(the points of the 3 x 3 x 3 cells around `seeds` random points' cells, m queries from
        those centre cells): cloud.estimate_noise's blocks from these cells (POINTS_PER_CELL, as
        there), with every point alive."""
        n = len(self.sorted)
        pos = np.sort(rng.choice(n, size=min(seeds, n), replace=False))
        centre = np.searchsorted(self.starts, pos, side="right") - 1
        ijk = np.floor((self.centres - self.lo) / self.h).astype(np.int64)
        dims = ijk.max(axis=0) + 1
        key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]  # ascending: the cells' order
        nk = neighbour_keys(ijk[centre], dims)
        at = np.minimum(np.searchsorted(key, nk), len(key) - 1)
        cells = np.unique(at[key[at] == nk])
        pool = self.sorted[self.candidates(cells)]
        cand = self.candidates(np.unique(centre))
        return pool, self.sorted[rng.choice(cand, size=min(m, len(cand)), replace=False)]

    def candidates(self, keep: np.ndarray) -> np.ndarray:
        """Sorted positions of the alive points in the cells `keep` (kept_cells)."""
        if len(keep) == 0:
            return np.zeros(0, np.int64)
        c = self.counts[keep]
        first = np.repeat(self.starts[keep] - np.cumsum(c) + c, c)
        pos = first + np.arange(int(c.sum()))
        return pos[self.alive[pos]]

    def near(self, distance, cut: float) -> Near:
        """The alive points within `cut` of the model whose unsigned distance function is
        `distance(points (m, 3)) -> (m,)` (numpy, any m: pool.dist_fn); it is called on the cells'
        centres, then on the points of the cells kept."""
        pos = self.candidates(self.kept_cells(distance, cut))
        pts = self.sorted[pos]
        d = distance(pts)
        ok = d < cut
        return Near(pts[ok], d[ok], self.order[pos[ok]], self.n_alive - int(ok.sum()))
