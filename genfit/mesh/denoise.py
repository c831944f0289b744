"""Paper 3's adaptive weighted median filter, carried from image windows to point neighbourhoods,
plus statistical outlier removal.

1. Statistical outlier removal drops points whose mean distance to their K_SOR neighbours is more
   than `std_ratio` standard deviations above the cloud's mean of that distance.
2. Scale. The filter needs neighbourhoods wider than the noise (else a neighbourhood is a blob
   with no normal). Dense photogrammetry is often sampled far finer than its noise (1M points,
   0.8 mm apart, 6 mm noise), so the noise is measured across scales (`genfit.noise`) and the
   cloud is averaged on a voxel grid VOXEL_NOISES noise levels wide (`voxel_average`; sparse
   voxels, i.e. clutter, are dropped).
3. The filter (`weighted_median_pass`, `iterations` passes) moves each voxel centroid c: its
   window is its k nearest points of the cleaned cloud, k grown until the window is 3 noise
   levels wide (paper 3 grows its window until it decides); the normal n comes from a wider
   window (NORMAL_K points of a sparser pool); each window point q has the offset
   f(q) = n . (q - mean) (paper 3's grey value); c is suspect when |f(c) - median f| exceeds
   one standard error of that median (paper 3's spread / 3 would leave every centre within 2 mm
   of a 6 mm noise in place), and a suspect moves along n to g = sum w f / sum w with
   w = 1 / (1 + ((f - mean f) / s)^2) (eq. 11-12; s the window's spread makes paper 3's
   grey-level weights dimensionless). Each pass halves the offset of a far centre (a k-nearest
   window leans towards its own side of the surface), hence several passes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from genfit.diagnostics import InputError

MIN_POINTS = 33         # fewer points cannot make one filter window
K_SOR = 16


@dataclass
class DenoiseReport:
    points_in: int
    outliers_removed: int
    suspects_corrected: int
    noise_before: float
    noise_after: float
    iterations: int
    points_out: int
    voxel: float

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def statistical_outliers(points: np.ndarray, k: int = K_SOR, std_ratio: float = 2.0) -> np.ndarray:
    """Bool mask of outliers: mean k-NN distance > mean + std_ratio * std over the cloud."""
    tree = cKDTree(points)
    d, _ = tree.query(points, k + 1, workers=-1)
    m = d[:, 1:].mean(1)
    return m > m.mean() + std_ratio * m.std()


def noise_level(points: np.ndarray, rng=None) -> float:
    """Noise along the surface normal (m): genfit.noise.estimate_noise, the fitter's own estimate."""
    from genfit.noise import estimate_noise
    return estimate_noise(points, rng if rng is not None else np.random.default_rng(0))


SPARSE = 0.1  # a voxel holding under 1/10 of what a typical point's voxel holds is clutter


def voxel_average(points: np.ndarray, size: float) -> tuple[np.ndarray, int]:
    """Centroid of the points in each voxel of a grid of `size` (m), sparse voxels dropped:
    a stray point has a voxel to itself, a surface fills its voxels. Returns (centroids, number
    of points in the voxels dropped)."""
    key = np.floor((points - points.min(0)) / size).astype(np.int64)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    out = np.zeros((len(cnt), 3))
    for i in range(3):
        out[:, i] = np.bincount(inv, points[:, i], len(cnt)) / cnt
    order = np.sort(cnt)
    typical = order[np.searchsorted(np.cumsum(order), order.sum() / 2)]  # the count a typical point sees
    keep = cnt >= (max(3, SPARSE * typical) if typical >= 30 else SPARSE * typical)  # sparse clouds keep singles
    return out[keep], int(cnt[~keep].sum())


def _local_frames(points: np.ndarray, idx: np.ndarray):
    """Centroids (n, 3) and normals (n, 3) of the neighbourhoods idx (n, k)."""
    nb = points[idx]
    c = nb.mean(1)
    x = nb - c[:, None, :]
    cov = np.einsum("nki,nkj->nij", x, x)
    _, vec = np.linalg.eigh(cov)
    return c, vec[:, :, 0]


def weighted_median_pass(centres: np.ndarray, pool: np.ndarray, tree: cKDTree, sigma: float,
                         ks=(32, 64, 128, 256), chunk: int = 20_000, normal_pool=None) -> tuple[np.ndarray, int]:
    """One pass of the filter at `centres`, with neighbourhoods drawn from `pool` (the cleaned
    cloud or a subsample of it). The window grows through ks until it is 3 sigma wide (paper 3
    grows its window until it decides); a centre is suspect when |f(c) - median f| > d, d = one
    standard error of the window's median (1.2533 rms(f - mean f) / sqrt(k)), and a suspect
    moves along n to g = sum w f (eq. 11-12).
    Returns (new centres, number moved)."""
    out = centres.copy()
    moved = 0
    ks = [k for k in ks if k <= len(pool)] or [len(pool)]
    npool, ntree = normal_pool if normal_pool is not None else (pool, tree)
    kn = min(NORMAL_K, len(npool))
    for a in range(0, len(centres), chunk):
        c0 = centres[a:a + chunk]
        dist, idx = tree.query(c0, max(ks), workers=-1)
        _, nidx = ntree.query(c0, kn, workers=-1)
        _, nrm_all = _local_frames(npool, nidx)
        # the window: the smallest k whose radius reaches 3 sigma (else the largest)
        wide = dist[:, np.array(ks) - 1] >= 3 * sigma
        kpos = np.where(wide.any(1), np.argmax(wide, 1), len(ks) - 1)
        for j, k in enumerate(ks):
            rows = np.nonzero(kpos == j)[0]
            if not len(rows):
                continue
            sub = idx[rows, :k]
            c, nrm = pool[sub].mean(1), nrm_all[rows]
            f = np.einsum("nki,ni->nk", pool[sub] - c[:, None, :], nrm)
            fc = np.einsum("ni,ni->n", c0[rows] - c, nrm)
            med, mean = np.median(f, 1), f.mean(1)
            s = np.maximum(np.sqrt(np.mean((f - mean[:, None]) ** 2, 1)), 1e-12)
            # eq. 10's threshold, d = spread / 3, would leave every centre within 2 mm of a 6 mm
            # noise where it is; here d is one standard error of the window's median instead, so
            # a centre stays only where the window cannot tell it from the surface
            suspect = np.abs(fc - med) > SE_FACTOR * 1.2533 * s / np.sqrt(k)
            w = 1.0 / (1.0 + ((f - mean[:, None]) / s[:, None]) ** 2)          # eq. 12
            g = np.sum(w * f, 1) / np.sum(w, 1)                                # eq. 11
            r = rows[suspect]
            out[a + r] = c0[r] + (g[suspect] - fc[suspect])[:, None] * nrm[suspect]
            moved += int(suspect.sum())
    return out, moved


VOXEL_NOISES = 2.0  # the averaging grid is 2 noise levels wide: vertices then stand ~4x the noise apart
SE_FACTOR = 1.0  # a centre within 1 standard error of its window's median stays where it is
POOL = 400_000  # neighbourhoods are drawn from at most this many points of the cleaned cloud
# Normals need wider windows than offsets: a window 3 noise levels wide is nearly as thick as it is
# wide, and its covariance has no clear smallest axis. They come from NORMAL_K neighbours among
# NORMAL_POOL points, about 6 noise levels wide at the density of a typical scan.
NORMAL_POOL, NORMAL_K = 100_000, 256


def denoise(points: np.ndarray, iterations: int = 4, std_ratio: float = 2.0, voxel: float | None = None,
            rng=None, path: str = "") -> tuple[np.ndarray, DenoiseReport]:
    """Statistical outlier removal, averaging on a voxel grid at the noise scale (`voxel`, m;
    None: VOXEL_NOISES x `noise_level` of the cleaned cloud; 0: none), then `iterations` passes of the adaptive
    weighted median filter."""
    if len(points) < MIN_POINTS:
        raise InputError(f"only {len(points)} points: the filter needs at least {MIN_POINTS}", file=path)
    rng = rng or np.random.default_rng(0)
    bad = statistical_outliers(points, K_SOR, std_ratio)
    pts = clean = points[~bad]
    before = noise_level(pts, rng)
    size = VOXEL_NOISES * before if voxel is None else voxel
    sparse = 0
    if size and size > 0:
        pts, sparse = voxel_average(pts, size)
    if len(pts) < MIN_POINTS:
        raise InputError(f"only {len(pts)} points left after averaging on a {size * 1000:.1f} mm grid", file=path,
                         hint="pass a smaller --voxel")
    pool = clean if len(clean) <= POOL else clean[rng.choice(len(clean), POOL, replace=False)]
    tree = cKDTree(pool)
    npool = pool if len(pool) <= NORMAL_POOL else pool[rng.choice(len(pool), NORMAL_POOL, replace=False)]
    nt = (npool, cKDTree(npool))
    fixed = 0
    for _ in range(iterations):
        pts, k = weighted_median_pass(pts, pool, tree, before, normal_pool=nt)
        fixed += k
    after = noise_level(pts, rng)
    return pts, DenoiseReport(len(points), int(bad.sum()) + sparse, fixed, before, after, iterations, len(pts), size or 0.0)
