"""Support of the parts of one instance: a repeated part at a row's end with hardly any data of its
own is taken off (`prune`), whatever the objective says of it."""
from __future__ import annotations

import numpy as np

from genfit.fit.objective import over_blocks
from genfit.fit.moves import IntegerMoves, weak_end, without_part
from genfit.fit.origins import active_of
from genfit.fit.polish import newton
from genfit.problem import FitProblem

SUPPORT_POINTS = 16384  # part support is judged on at most this many of the near points: one block
                        # (objective.BLOCKS) exactly; 20,000 had been padded to 32,768 (0.6 s of the
                        # 2M temple's extraction)


def part_support(problem: FitProblem, theta, points: np.ndarray, t: float) -> np.ndarray:
    """Inliers (within t) of each part, each point counted for its nearest part; on a fixed
    random subsample of SUPPORT_POINTS when there are more (one compiled size, and the shares
    are what the rule compares)."""
    if len(points) == 0:  # nothing near the model (a --set size far from the data's)
        return np.zeros(len(problem.part_labels), int)
    if len(points) > SUPPORT_POINTS:
        points = points[np.random.default_rng(0).choice(len(points), SUPPORT_POINTS, replace=False)]
    d2 = over_blocks(lambda q: problem.part_sqdistance(theta, q).T, points)  # (n, n_parts)
    k = np.argmin(d2, axis=1)
    ok = d2[np.arange(len(k)), k] < t * t
    return np.bincount(k[ok], minlength=d2.shape[1])


def prune(problem: FitProblem, obj, moves: IntegerMoves, theta, near: np.ndarray, sigma: float, t: float,
          lo, hi, integ, max_parts: int = 3, rho: float = 0.0,
          reach=None) -> tuple[np.ndarray, list[str]]:
    """Repeated parts at a row's end with hardly any data of their own (under moves.WEAK of their
    siblings' median inliers within t, the inlier distance) are taken off and the rest polished
    again at sigma (with the area prior's density rho). The objective can prefer them: an open
    tube standing at a platform's edge collects the platform's and the roof's points along its two
    rims (~100-200 at 2M points) and costs only the area prior."""
    pruned: list[str] = []
    if not moves.ok or len(near) == 0:
        return theta, pruned
    tol = 1e-3 * float(np.linalg.norm(near.max(0) - near.min(0)))
    for _ in range(max_parts):
        sup = part_support(problem, theta, near, t)
        active = active_of(problem, theta)
        weak = weak_end(problem.part_labels, active, sup)
        if weak is None:
            break
        cand = without_part(moves, theta, weak, tol)
        if cand is None:
            break
        pruned.append(problem.part_labels[weak])
        theta, _ = newton(obj, cand, near, sigma ** 2, lo, hi, integ, rho=rho, reach=reach)
    return theta, pruned
