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

SHARE = 0.8     # this share of an instance's inliers on one plane (or on up to 3): the instance is a piece of it
LARGER = 3.0    # ... when the plane, extended over the cloud, holds this many times the inliers
THICK = 10.0    # a band wider than this many inlier distances is no plane (a warped table's is ~4) ...
SLAB = 0.1      # ... nor one wider than this share of the cloud's extent across it: a room, a heap
CURVED = {"cylinder", "cone", "sphere", "torus"}
PLANE_RULE = (f"a candidate with curved parts and >= {SHARE:.0%} of its inliers within the scatter (3 robust sigmas) of "
              f"one plane holding >= {LARGER:g}x as many points, or of up to 3 such planes together, is a piece of them: "
              f"the planes' points are "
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
    c, n, tol = _extend(points, c, n, max(3 * _mad(r[keep]), threshold), threshold, rounds)
    if _too_thick(points, n, tol, threshold):
        return None
    band = _dist(points, c, n) < tol
    share = float(band[inliers].mean())
    if share < SHARE or not _holds_more(points, band, tol, int(inliers.sum())):
        return None
    return PlanePiece(c, n, tol, band, share)


def _extend(points, c, n, tol0: float, threshold: float, rounds: int):
    """(centroid, normal, tolerance) of the plane (c, n) extended over the cloud: refitted to the
    points within its tolerance, which follows the plane's own scatter up to twice tol0 (the
    scatter seen on the instance's own inliers)."""
    tol = tol0
    for k in range(rounds):
        h = _dist(points, c, n)
        if k:
            c, n = _lsq_plane(np.compress(h < tol, points, axis=0))
            h = _dist(points, c, n)
        tol = min(max(3 * _mad(h[h < 3 * tol]), threshold), 2 * tol0)
    return c, n, tol


def _too_thick(points, n, tol: float, threshold: float) -> bool:
    h = points @ n
    return tol > THICK * threshold or 2 * tol > SLAB * float(h.max() - h.min())  # the scatter of no surface


def _holds_more(points, band, tol: float, n_inliers: int) -> bool:
    """Whether the band holds LARGER x the instance's inliers on it, and clearly more than chance
    would put in such a slab (a slab of clutter is no plane)."""
    vol = box_volume(points)
    chance = len(points) / vol * 2 * tol * vol ** (2 / 3)
    return bool(band.sum() >= max(LARGER * n_inliers, 2 * chance + 5 * np.sqrt(chance)))


def ransac_plane(x: np.ndarray, threshold: float, rng, normals: np.ndarray | None = None, cos: float = 0.9,
                 draws: int = 200):
    """(point, unit normal) of the best of `draws` planes through 3 of the points: the one most of
    them lie within `threshold` of (and, given their normals (m, 3), agree with to `cos`); None
    when no draw gives a plane."""
    i = rng.integers(len(x), size=(draws, 3))
    n = np.cross(x[i[:, 1]] - x[i[:, 0]], x[i[:, 2]] - x[i[:, 0]])
    ok = np.linalg.norm(n, axis=1) > 1e-12
    n = n[ok] / np.linalg.norm(n[ok], axis=1, keepdims=True)
    if not len(n):
        return None
    p0 = x[i[ok, 0]]
    few = rng.choice(len(x), size=min(len(x), 2000), replace=False)
    hit = np.abs(x[few] @ n.T - np.einsum("ij,ij->i", p0, n)) < threshold
    if normals is not None:
        hit &= np.abs(normals[few] @ n.T) > cos
    b = int(np.argmax(hit.sum(0)))
    return p0[b], n[b]


def plane_pieces(points: np.ndarray, inliers: np.ndarray, threshold: float, rng=None, most: int = 3,
                 rounds: int = 4) -> list[PlanePiece] | None:
    """The planes the instance's inliers lie on: the one of plane_piece, or, where no one plane
    holds SHARE of them, up to `most` planes that together do, each of them LARGER times its share
    of the inliers (a large sphere wedged into a room's corner touches the floor and two walls).
    None when the inliers are not pieces of planes."""
    one = plane_piece(points, inliers, threshold, rounds)
    if one is not None:
        return [one]
    rng = rng if rng is not None else np.random.default_rng(0)
    full = points
    if len(points) > DECIDE_POINTS:
        pick = _decide_pick(len(points))
        points, inliers = np.take(points, pick, axis=0), inliers[pick]
    n_in = int(inliers.sum())
    if n_in < 10:
        return None
    left, covered, found = inliers.copy(), np.zeros(len(points), bool), []
    for _ in range(most):
        if left.sum() < 10:
            break
        x = points[left]
        plane = ransac_plane(x, threshold, rng)
        if plane is None:
            break
        near = np.abs((x - plane[0]) @ plane[1]) < threshold
        if near.sum() < 3:
            break
        c, n = _lsq_plane(x[near])
        r = _dist(x, c, n)
        if (r < threshold).sum() < (SHARE / most if not found else 0.1) * n_in:
            break  # too little of the inliers on it for `most` planes to hold SHARE (a column's strip)
        c, n, tol = _extend(points, c, n, max(3 * _mad(r[r < threshold]), threshold), threshold, rounds)
        band = _dist(points, c, n) < tol
        on = int((band & inliers).sum())
        if _too_thick(points, n, tol, threshold) or on < 0.1 * n_in or not _holds_more(points, band, tol, on):
            break
        found.append((c, n, tol, on))
        covered |= band & inliers
        left = inliers & ~covered
    share = float(covered.sum()) / n_in
    if len(found) < 2 or share < SHARE:
        return None
    return [PlanePiece(c, n, tol, _dist(full, c, n) < tol, on / n_in) for c, n, tol, on in found]
