"""The last polish of one instance, on every point near the model at the noise level: the area
prior's density taken from the clutter around the model, extents the data do not support trimmed,
and a row's unsupported end parts taken off (fit.support)."""
from __future__ import annotations

import math

import numpy as np

from genfit.fit.grid import CellGrid
from genfit.fit.objective import Objective, shell_density
from genfit.fit.polish import REACH_SIGMAS, newton, polish, step_reach
from genfit.fit.pool import INLIER_SIGMAS, dist_fn
from genfit.fit.support import prune
from genfit.problem import FitProblem

FINAL_PRIOR = 0.1     # the least share of the scan's mean density kept as the last polish's area prior
CLUTTER_MARGIN = 3.0  # ... and that density at least this many times the clutter around the model
CLUTTER_SHELL = (2.0, 6.0)  # where the clutter is counted: inlier distances from the model
TRIM_ITERS = 40       # the trimming polish's L-BFGS iterations


def final_polish(problem: FitProblem, obj: Objective, moves, theta, points: np.ndarray, psub: np.ndarray,
                 grid: CellGrid | None, sigma_f: float, rho_all: float, lo, hi, integ,
                 history: list) -> np.ndarray:
    """theta polished on the points within 6 sigma_f of the model (of the scan's mean density
    rho_all); `psub`: the polish subsample, on which the trimming polish runs; steps go into
    `history`."""
    near, d_near, clutter = around(problem, theta, points, grid, sigma_f)
    if len(near) == 0:
        return theta
    s2, t = sigma_f ** 2, INLIER_SIGMAS * sigma_f
    # the area prior: paper 1's whole mean density pulls on the surface area at a constant rate
    # and biases radii by about one standard error at 50k points (benchmarks/uncertainty.py); a
    # prior below the clutter's density makes surface running on over clutter a gain. At 1.5x the
    # clutter an extent past its data still gained often enough: the clutter a strip beyond a
    # stair's edge collects pays for it with odds of ~1 in 3 where its expectation is 2-3 points,
    # and a converged polish followed them: 3 of 12 short flights came out 4-5 cm too wide. At 3x
    # none of 50 flights did, and the row's radii stay within one standard error (mean z -0.2).
    rho = min(rho_all, max(FINAL_PRIOR * rho_all, CLUTTER_MARGIN * clutter))
    reach = step_reach(problem, sigma_f)
    trimmed = _trimmed(problem, obj, theta, near, int(np.count_nonzero(d_near < t)), psub, len(psub) / len(points),
                       sigma_f, rho, clutter, lo, hi, integ, reach)
    if trimmed is not None:
        theta, gave_up = trimmed
        history.append({"stage": "trimmed", "area_m2": gave_up})
    else:
        theta, _ = newton(obj, theta, near, s2, lo, hi, integ, rho=rho, reach=reach)
    if moves.ok:  # repeated parts: a row's ends without data of their own come off (fit.support)
        theta, pruned = prune(problem, obj, moves, theta, near, sigma_f, t, lo, hi, integ, rho=rho, reach=reach)
        if pruned:
            history.append({"stage": "pruned", "parts": pruned})
    return theta


def around(problem: FitProblem, theta, points, grid: CellGrid | None,
           sigma_f: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(the points within 6 sigma_f of the model at theta, their distances, the clutter's density
    around it: points per m^3 CLUTTER_SHELL inlier distances out, objective.shell_density)."""
    t = INLIER_SIGMAS * sigma_f
    inner, outer = CLUTTER_SHELL[0] * t, CLUTTER_SHELL[1] * t
    reach = max(outer, 6 * sigma_f)
    if grid is not None:
        nr = grid.near(dist_fn(problem, theta), reach)
        pts, d = nr.points, nr.d
    else:
        d = dist_fn(problem, theta)(points)
        pts, d = points[d < reach], d[d < reach]
    keep = d < 6 * sigma_f
    return pts[keep], d[keep], shell_density(d, problem.surface_area(theta), inner, outer)


def _trimmed(problem, obj, theta, near, n_near_in, psub, frac, sigma_f, rho, clutter, lo, hi, integ, reach):
    """(theta trimmed and relaxed, the area it gave up) or None where that is not better supported;
    n_near_in: theta's inliers among `near`.

    An extent the data do not bound (a tread's width beyond its last points) sits wherever the
    search left it: the few clutter points it gathers there outweigh any prior weak enough to
    leave radii unbiased (two flights with 20% outliers: treads 60-330 mm too wide, 5 points in a
    strip where the clutter puts 1.6). A polish under a strong prior pulls every such extent back
    to the data's edge, where the steep side of the landscape holds it; relaxed at the normal
    prior, the radii come back. The relaxing is local, within one noise level of the trimmed
    extents (`reach` over polish.REACH_SIGMAS): unbounded, it regrew a flight's width into the
    clutter it had been trimmed from (~10 points in a strip where the clutter puts 2: F at 3x the
    clutter's density prefers it), and the test below never saw the trim (the short flights of
    tests/test_uncertainty.py: 4 cm too wide in 1 of 6). The trim is kept where
    the inliers it loses are what clutter would put on the area given up.

    The strong prior's density is the geometric mean of the clutter's and of the surface's own
    (its inliers per m^2 over sqrt(pi) sigma, what a surface gains per m^3 of prior): an edge
    moves in while what lies beyond it is nearer the clutter's density than the surface's (on
    the stairs a factor ~45 from either). psub is a `frac` share of the points."""
    area = problem.surface_area(theta)
    if area <= 0:
        return None
    s2, t = sigma_f ** 2, INLIER_SIGMAS * sigma_f
    d = dist_fn(problem, theta)(psub)
    sub, n_in = psub[d < 6 * sigma_f], int(np.count_nonzero(d < t))
    if n_in == 0:
        return None
    strong_rho = math.sqrt(frac * clutter * n_in / (area * math.sqrt(math.pi) * sigma_f))
    strong, _ = polish(obj, theta, sub, s2, lo, hi, integ, maxiter=TRIM_ITERS, rho=max(strong_rho, frac * rho))
    if not area - problem.surface_area(strong) > 1e-3 * area:
        return None  # nothing to trim: the plain polish follows
    step = reach / REACH_SIGMAS
    rlo, rhi = np.maximum(lo, strong - step), np.minimum(hi, strong + step)
    relaxed, _ = polish(obj, strong, near, s2, rlo, rhi, integ, maxiter=TRIM_ITERS, rho=rho)
    relaxed, _ = newton(obj, relaxed, near, s2, rlo, rhi, integ, rho=rho, reach=reach)
    gave_up = area - problem.surface_area(relaxed)
    if gave_up <= 0:
        return None
    e = clutter * 2 * t * gave_up
    lost = n_near_in - int(np.count_nonzero(dist_fn(problem, relaxed)(near) < t))
    return (relaxed, gave_up) if lost <= 2 * e + 5 * math.sqrt(e) else None
