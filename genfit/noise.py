"""The noise level of a cloud (m, along the surface normal), for the fitter and the mesh pipeline.

The thickness of a point's neighbourhood (its smallest principal standard deviation) is the
noise only at the right scale. Too small a neighbourhood misleads in two ways: where a cloud is
sampled much finer than its noise (dense photogrammetry) it is a blob as wide as it is thick;
where points are dense along lines and sparse across them (the rings of a spinning LiDAR, the
depth steps of an RGB-D camera) it is a ribbon, thin across the lines whatever the noise. So the
thickness is measured at growing scales (16, 32, 64 nearest points, then 64 nearest points of
ever sparser random subsamples, i.e. ever wider neighbourhoods) and read at the first scale whose
neighbourhoods are at least WIDE times wider than thick and whose thickness no longer grows at the
next scale (GROWTH). Curvature also grows with the scale, so where no scale is stable the scale
whose thickness grows least is taken. A cloud with no measurable thickness (a noise-free CAD
sample) gets a floor of FLOOR of its diagonal.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from genfit.cloud import bbox, cell_keys, first_cell_size, in_cells, neighbour_keys, occupied_cells

LOCAL_NOISE_POINTS = 500_000  # above this, the small scales' neighbourhoods are searched in blocks
WIDE = 4.0        # a neighbourhood this many times wider (second principal deviation) than thick
GROWTH = 1.25     # ... whose thickness grows by less than this at the next scale, measures the noise
FLOOR = 1e-5      # of the scan diagonal: the noise of a cloud with no measurable thickness
BASE_K = (16, 32, 64)
MIN_POOL = 400    # a subsample smaller than this is no scale
BLOCK_NEIGHBOURS = 150_000  # a block pool thinned to at least this many points still serves a scale
# median robust spread about the quadric of a k-point neighbourhood of a plane with Gaussian noise s,
# as a fraction of s, once the neighbourhood is WIDE (measured on synthetic planes)
_BIAS = {16: 0.755, 32: 0.89, 64: 0.952}
METHOD = (f"estimated: median thickness of point neighbourhoods at the first scale (16 nearest points and wider) "
          f"that is {WIDE:g}x wider than thick and stable at the next")


@dataclass(frozen=True)
class Scale:
    neighbours: int       # the effective neighbourhood size (points of the full cloud)
    thickness: float      # m: median smallest principal deviation, bias-corrected
    width: float          # m: median second principal deviation

    @property
    def wide(self) -> bool:
        return self.width >= WIDE * self.thickness


def _residual_spread(nb: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """Robust spread (m) of each neighbourhood (m, k, 3), centred, about a quadric height field
    over its principal plane (vec: (m, 3, 3) eigenvectors, smallest first): a quadric takes out
    the surface's curvature, and a refit without the points beyond 3 spreads takes out clutter,
    both of which grow with the scale and would read as noise."""
    loc = np.einsum("mki,mij->mkj", nb, vec)
    u, v, w = loc[..., 2], loc[..., 1], loc[..., 0]
    a = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=-1)  # (m, k, 6)
    weight = np.ones_like(w)
    for _ in range(2):
        aw = a * weight[..., None]
        ata = np.einsum("mki,mkj->mij", aw, a) + 1e-12 * np.eye(6)
        coef = np.linalg.solve(ata, np.einsum("mki,mk->mi", aw, w)[..., None])[..., 0]
        r = w - np.einsum("mki,mi->mk", a, coef)
        spread = 1.4826 * np.median(np.abs(r), axis=1)
        weight = (np.abs(r) <= 3 * spread[:, None] + 1e-300).astype(float)
    return spread


def _scale(pool: np.ndarray, queries: np.ndarray, k: int, neighbours: int, idx: np.ndarray | None = None) -> Scale:
    """The scale of the k nearest points of `pool` around each query (idx: their indices, nearest
    first, when already known)."""
    if idx is None:
        from scipy.spatial import cKDTree
        _, idx = cKDTree(pool, balanced_tree=False, compact_nodes=False).query(queries, k=k)  # 2x faster to build
    nb = pool[idx[:, :k]]
    nb = nb - nb.mean(axis=1, keepdims=True)
    ev, vec = np.linalg.eigh(np.einsum("mki,mkj->mij", nb, nb) / k)
    thick = _residual_spread(nb, vec)
    return Scale(neighbours, float(np.median(thick)) / _BIAS[k], float(np.median(np.sqrt(np.maximum(ev[:, 1], 0)))))


def scales(points: np.ndarray, rng: np.random.Generator, m: int = 2000, blocks=None):
    """The scales in growing order, computed as they are asked for. blocks: (rng, m) -> (pool,
    queries), the small scales' neighbourhoods from cells the caller already has
    (fit.grid.CellGrid.noise_blocks) for clouds above LOCAL_NOISE_POINTS."""
    n = len(points)
    if n > LOCAL_NOISE_POINTS:
        pool, q = blocks(rng, m) if blocks is not None else _blocks(points, rng, m)
    else:
        pool, q = points, points[rng.choice(n, size=min(m, n), replace=False)]
    from scipy.spatial import cKDTree
    ks = [k for k in BASE_K if k < len(pool)]
    if not ks:
        return
    _, idx = cKDTree(pool, balanced_tree=False, compact_nodes=False).query(q, k=ks[-1])  # one query for the three
    for k in ks:
        yield _scale(pool, q, k, k, idx)
    if len(ks) < len(BASE_K):
        return
    factor = 2
    while n // factor >= MIN_POOL:
        if len(pool) < n and len(pool) // factor >= BLOCK_NEIGHBOURS:
            # blocks: their 3 x 3 x 3 cells of ~64 points still hold a sparser pool's 64 nearest
            sub = pool[rng.choice(len(pool), size=len(pool) // factor, replace=False)]
            yield _scale(sub, q, 64, 64 * factor)
        else:
            sub = points[rng.choice(n, size=n // factor, replace=False)]
            yield _scale(sub, sub[rng.choice(len(sub), size=min(m, len(sub)), replace=False)], 64, 64 * factor)
        factor *= 2
        if 64 * factor > n:
            return


def noise_scale(points: np.ndarray, rng: np.random.Generator, m: int = 2000, blocks=None) -> Scale | None:
    """The scale the noise is read at (see the module's docstring), or None when the cloud has
    too few points for any scale. Its `neighbours` also size neighbourhoods wide enough for
    normals (fit.hypotheses)."""
    seen = []
    for s in scales(points, rng, m, blocks):
        seen.append(s)
        if len(seen) >= 2 and seen[-2].wide and s.thickness <= GROWTH * seen[-2].thickness:
            return seen[-2]
    wide = [i for i, s in enumerate(seen) if s.wide]
    if not wide:
        return seen[-1] if seen else None
    growth = [seen[i + 1].thickness / max(seen[i].thickness, 1e-300) if i + 1 < len(seen) else np.inf for i in wide]
    return seen[wide[int(np.argmin(growth))]]


def estimate_noise(points: np.ndarray, rng: np.random.Generator, m: int = 2000, blocks=None) -> float:
    """Noise level (m) along the surface normal: see the module's docstring. 0 when the cloud has
    too few points for any scale."""
    return noise_of(noise_scale(points, rng, m, blocks), points)


def noise_of(scale: Scale | None, points: np.ndarray) -> float:
    """The noise level a scale of `points` reads (noise_scale), floored; 0 for no scale."""
    if scale is None:
        return 0.0
    lo, hi = bbox(points)
    return max(scale.thickness, FLOOR * float(np.linalg.norm(hi - lo)))


def _blocks(points: np.ndarray, rng: np.random.Generator, m: int, seeds: int = 100,
            per_cell: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """(the points of 3 x 3 x 3 cells around `seeds` random points' cells, m queries from those
    centre cells). Cells hold about `per_cell` points where there are points (the side from the
    box, then once from the occupancy it gives, as on a surface), so a query's 64 nearest lie
    within about one side of it: the neighbourhoods of the whole cloud from a tree of ~15% of
    its points."""
    n = len(points)
    lo, hi = bbox(points)
    h = first_cell_size(lo, hi, n, per_cell)
    keys, dims = cell_keys(points, lo, hi, h)
    h *= float(np.sqrt(per_cell * occupied_cells(keys, dims) / n))
    keys, dims = cell_keys(points, lo, hi, h)
    centre = keys[rng.choice(n, size=seeds, replace=False)]
    ijk = np.stack([centre // (dims[1] * dims[2]), centre // dims[2] % dims[1], centre % dims[2]], axis=1)
    in_block = in_cells(keys, neighbour_keys(ijk, dims), dims)
    pool = points[in_block]
    cand = np.flatnonzero(in_cells(keys[in_block], centre, dims))
    return pool, pool[rng.choice(cand, size=min(m, len(cand)), replace=False)]
