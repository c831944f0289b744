"""The rules of a scene's extraction (fit.run.fit with --instances): when an instance is kept
(AUTO_RULE), when a search's result is doubtful and searched for again (RESTART_RULE), and the
narrower ranges a search again may take from the instances already found (SIBLING_RULE)."""
from __future__ import annotations

import math

import numpy as np

from genfit.fit.moves import weak_part
from genfit.fit.objective import box_volume
from genfit.fit.origins import active_of
from genfit.fit.pool import INLIER_SIGMAS, SHELL, Pool
from genfit.fit.support import part_support
from genfit.problem import FitProblem

REJECTED = "would be rejected"
NOTHING = "no more than chance would"
DOUBT_SHARE = 0.5    # a repeated part with under this share of its best sibling's inliers makes a result doubtful
SIBLING_BAND = 1.25  # a search again may narrow a size to [min / 1.25, max * 1.25] of the instances found
RESTART_RULE = ("a search's result is doubtful when --instances auto would reject it although it explains more points "
                "than chance would put there, or when a repeated part holds under half the inliers of the best of "
                "its name; it is searched for again (a new subsample, twice as large, and seed; at most twice, and not after two "
                "rejections in a row), and the result of lower objective is kept")
SIBLING_RULE = (f"once instances have been found, the first search again ranges each size (a free length whose "
                f"declaration does not read the scan: a radius, a rise) over [min / {SIBLING_BAND:g}, max x "
                f"{SIBLING_BAND:g}] of the instances' values, within its bounds (its polish ranges over the bounds): a "
                f"scene repeats its objects' sizes; an object of another size keeps the first search's result, "
                f"which has the lower objective. A "
                f"search that found no more than chance would is searched for again only so")
DUPLICATE_RULE = ("a candidate is the same object as an earlier instance when more of the points within its inlier "
                  "distance were that instance's inliers than are new; it is not reported, and its new inliers are "
                  "taken out")
AUTO_RULE = (f"an instance is kept while its inliers >= 2 c + 5 sqrt(c), both for c = chance (the points left, "
             f"spread evenly over their box, within the inlier distance of its surface) and for c = background "
             f"(the points 1 to {SHELL:g} inlier distances from its surface, / {SHELL - 1:g}: what the "
             f"surroundings put in a band of the inliers' width)")


def auto_rejects(n_in: int, chance: float, background: float) -> tuple[bool, bool]:
    """(by chance, by background): whether --instances auto rejects a candidate of n_in inliers
    for each of the two estimates of what it would collect anyway (AUTO_RULE)."""
    return n_in < 2 * chance + 5 * math.sqrt(chance), n_in < 2 * background + 5 * math.sqrt(background)


def chance_inliers(problem: FitProblem, theta, points: np.ndarray, t: float) -> float:
    """Inliers a candidate would collect from `points` spread evenly over their box: the density
    n / V times its shell of half-width t, 2 t A (A the surface area; an unbounded plane counts
    the box's V^(2/3)). --instances auto keeps an instance only with at least 2x that plus 5
    Poisson standard deviations."""
    vol = box_volume(points)
    area = problem.surface_area(theta)
    if area <= 0:
        area = vol ** (2 / 3)
    return len(points) / vol * 2 * t * area


def doubt(problem: FitProblem, run: dict, remaining: np.ndarray, pool: Pool, auto: bool,
          min_inliers: int) -> str | None:
    """Why fit_one's result may be one of the search's traps (see RESTART_RULE), or None: on the
    2M temple, a third of the searches for a short row ended in fat columns spanning the temple
    (rejected), a comb through the platform's middle or a row with columns off the real ones
    (which hold a few of the real columns' points: 0.1-0.2 of the one on its place)."""
    theta, thr = run["theta"], INLIER_SIGMAS * run["sigma"]
    near, background = pool.inliers(problem, theta, thr, background=auto)
    n_in = int(near.sum())
    if auto:
        chance = chance_inliers(problem, theta, remaining, thr)
        if n_in < min_inliers or any(auto_rejects(n_in, chance, background)):
            # below what chance gives, the search found nothing (the scan's last search, most often)
            return f"the candidate ({n_in} inliers) explains {NOTHING}" if n_in < max(min_inliers, chance) \
                else f"the candidate ({n_in} inliers) {REJECTED}"
    if problem.part_frames is not None and any("[" in lab for lab in problem.part_labels):
        sup = part_support(problem, theta, remaining[near], thr)
        weak = weak_part(problem.part_labels, active_of(problem, theta), sup, DOUBT_SHARE)
        if weak is not None:
            return f"its part {problem.part_labels[weak]} holds {int(sup[weak])} of {int(sup.max())} inliers"
    return None


def sibling_bounds(problem: FitProblem, found: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, dict] | None:
    """(lo, hi, {name: [lo, hi]} of the narrowed sizes) for a search again after the instances
    `found` (their theta), see SIBLING_RULE; None when there is nothing to narrow."""
    lo, hi = problem.spec.bounds()
    idx = problem.spec.sizes()
    if not found or not idx:
        return None
    names = problem.spec.names()
    nlo, nhi, narrowed = lo.copy(), hi.copy(), {}
    for i in idx:
        v = np.array([float(t[i]) for t in found])
        if not (v > 0).all():
            continue
        a, b = max(lo[i], v.min() / SIBLING_BAND), min(hi[i], v.max() * SIBLING_BAND)
        if a < b and (a > lo[i] or b < hi[i]):
            nlo[i], nhi[i] = a, b
            narrowed[names[i]] = [float(a), float(b)]
    return (nlo, nhi, narrowed) if narrowed else None
