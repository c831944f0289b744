"""Degenerate instances: a curved model that found only a piece of a larger plane.

Paper 1's objective rewards any surface that passes through many points. In a scene dominated
by one plane (a table, a floor, a wall) a cylinder or sphere lying tangent to that plane collects
a band of its points, and on real scans that band can outweigh the small object the user is
after: on PCL's table scene the best cylinder of radius <= 10 cm is a roller lying on the
(slightly warped) table, not the mug standing on it, at every noise level from 0.2 to 5 mm.

RANSAC implementations guard against such degenerate samples (QDEGSAC; PCL's tutorial takes the
table out before it looks for the cylinder). The test here: fit a plane robustly to the
instance's inliers and extend it over the whole cloud with its own scatter as tolerance. When
most of the inliers (`SHARE`) lie within that tolerance of a plane that holds many more points
than the instance (`LARGER`) and clearly more than chance would put in such a slab, the instance is a piece of that plane, provided the band is no thicker than
a surface can be (`THICK` inlier distances, and `SLAB` of the cloud's extent across it: a slab
1.4 m thick through a LiDAR sweep of a room is the room, and taking it out removes the object too;
a real warped table's band is ~4 inlier distances wide). The fitter then takes the
plane's points out and searches again (`fit.run.fit`), and result.json lists what it removed.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from genfit.fit.objective import box_volume

SHARE = 0.8     # this share of an instance's inliers on one plane: the instance is that plane
LARGER = 3.0    # ... when the plane, extended over the cloud, holds this many times the inliers
THICK = 10.0    # a band wider than this many inlier distances is no plane (a warped table's is ~4) ...
SLAB = 0.1      # ... nor one wider than this share of the cloud's extent across it: a room, a heap
CURVED = {"cylinder", "cone", "sphere", "torus"}
PLANE_RULE = (f"a candidate with curved parts and >= {SHARE:.0%} of its inliers within the scatter (3 robust sigmas) of "
              f"one plane holding >= {LARGER:g}x as many points is a piece of that plane: the plane's points are "
              f"taken out and the search repeated; a band wider than {THICK:g} inlier distances, or than {SLAB:.0%} of the "
              "cloud's extent across it, is no plane")


@dataclass
class PlanePiece:
    point: np.ndarray
    normal: np.ndarray
    tolerance: float      # m: the band taken out, 3 robust sigmas of the plane's own scatter
    band: np.ndarray      # bool over the points: within `tolerance` of the plane
    share: float          # the instance's inliers within the band

    def to_dict(self, offset) -> dict:
        return {"point": [float(v) for v in self.point + np.asarray(offset, float)],
                "normal": [float(v) for v in self.normal], "tolerance": self.tolerance,
                "points_removed": int(self.band.sum()), "inlier_share": self.share}


def has_curved_parts(parts: list[dict]) -> bool:
    return any(p["primitive"]["type"] in CURVED for p in parts)


def _lsq_plane(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centroid, unit normal) of the least-squares plane: the scatter matrix's eigenvector of the
    smallest eigenvalue (the last right singular vector of the centred points; 3 x 3 where an SVD
    of 55k points took 7 ms)."""
    c = x.mean(0)
    d = x - c
    _, v = np.linalg.eigh(d.T @ d)
    return c, v[:, 0]


def _dist(points: np.ndarray, c: np.ndarray, n: np.ndarray) -> np.ndarray:
    """|(p - c) . n| for every point, as one product (no (n, 3) temporary)."""
    return np.abs(points @ n - float(c @ n))


def _mad(r: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(r))) if len(r) else 0.0


DECIDE_POINTS = 200_000  # a larger cloud is judged on a uniform subsample of this size


@functools.lru_cache(maxsize=8)
def _decide_pick(n: int) -> np.ndarray:
    """The sorted subsample of DECIDE_POINTS of n points (a fixed draw: the same for every call
    on n points, so drawn once; 20-40 ms at 2M, ~6 calls per extraction)."""
    pick = np.sort(np.random.default_rng(0).choice(n, DECIDE_POINTS, replace=False, shuffle=False))
    pick.flags.writeable = False
    return pick


def plane_piece(points: np.ndarray, inliers: np.ndarray, threshold: float, rounds: int = 4) -> PlanePiece | None:
    """The plane the instance's inliers (bool mask over `points`) lie on, or None when they do not.

    threshold: the instance's inlier distance; it floors the band's tolerance. A cloud of more
    than DECIDE_POINTS is judged on a uniform subsample (every count in the rule scales alike);
    the band of an accepted plane then covers every point."""
    if len(points) > DECIDE_POINTS:
        pick = _decide_pick(len(points))
        piece = plane_piece(np.take(points, pick, axis=0), inliers[pick], threshold, rounds)
        if piece is None:
            return None
        band = _dist(points, piece.point, piece.normal) < piece.tolerance
        return PlanePiece(piece.point, piece.normal, piece.tolerance, band, piece.share)
    x = points[inliers]
    if len(x) < 10:
        return None
    keep = np.ones(len(x), bool)
    for _ in range(5):  # trimmed least squares: a strip of table plus a few stray mug points
        c, n = _lsq_plane(x[keep])
        r = _dist(x, c, n)
        keep = r < 3 * max(_mad(r[keep]), 1e-12)
        if keep.sum() < 3:
            return None
    tol = tol0 = max(3 * _mad(r[keep]), threshold)
    for k in range(rounds):  # extend over the cloud; the tolerance follows the plane's own scatter,
        h = _dist(points, c, n)  # up to twice the scatter seen on the instance's own inliers
        if k:
            c, n = _lsq_plane(np.compress(h < tol, points, axis=0))
            h = _dist(points, c, n)
        tol = min(max(3 * _mad(h[h < 3 * tol]), threshold), 2 * tol0)
    h = points @ n
    if tol > THICK * threshold or 2 * tol > SLAB * float(h.max() - h.min()):  # the scatter of no surface
        return None
    band = _dist(points, c, n) < tol
    share = float(band[inliers].mean())
    vol = box_volume(points)  # a slab of clutter is no plane: the band must beat what chance puts in it
    chance = len(points) / vol * 2 * tol * vol ** (2 / 3)
    if share < SHARE or band.sum() < max(LARGER * inliers.sum(), 2 * chance + 5 * np.sqrt(chance)):
        return None
    return PlanePiece(c, n, tol, band, share)
