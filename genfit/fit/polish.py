"""Gradient polish (L-BFGS-B with JAX gradients) of the continuous parameters; integers held."""
from __future__ import annotations

import numpy as np

from genfit.fit.objective import Objective


def polish(obj: Objective, theta: np.ndarray, points: np.ndarray, s2: float, lo: np.ndarray,
           hi: np.ndarray, integrality: np.ndarray, maxiter: int = 100,
           rho: float = 0.0) -> tuple[np.ndarray, float]:
    """Minimise the objective over the continuous components of theta, from theta."""
    free = ~integrality & (hi > lo)
    if not free.any():
        return theta, float(obj.value(theta, points, s2, rho))
    base = np.array(theta, float)
    scale = np.where(hi > lo, hi - lo, 1.0)[free]

    def fg(u):
        x = base.copy()
        x[free] = lo[free] + u * scale
        v, g = obj.value_and_grad(x, points, s2, rho, free=free)
        g = np.asarray(g)[free] * scale
        return float(v), np.where(np.isfinite(g), g, 0.0)

    from scipy.optimize import minimize  # imported in fit.warm's thread while a long search runs
    u0 = np.clip((base[free] - lo[free]) / scale, 0, 1)
    res = minimize(fg, u0, jac=True, method="L-BFGS-B", bounds=[(0.0, 1.0)] * int(free.sum()),
                   options={"maxiter": maxiter, "ftol": 1e-12, "gtol": 1e-10})
    out = base.copy()
    out[free] = lo[free] + res.x * scale
    return out, float(res.fun)


SMALL_STEPS = 3  # newton stops after this many steps in a row that gain less than its tol


def newton(obj: Objective, theta: np.ndarray, points: np.ndarray, s2: float, lo: np.ndarray,
           hi: np.ndarray, integrality: np.ndarray, rho: float = 0.0, max_iter: int = 30,
           tol: float = 1e-6, reach: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Levenberg-Marquardt on the robust objective's Gauss-Newton Hessian (Objective.curvature),
    for a start already near the optimum: the last polish on every point near the model, where
    one L-BFGS step costs one forward pass per parameter too but L-BFGS needs 20-100 of them from
    a start without curvature, and this 3-6. A step is taken only if the objective (float64) goes
    down; it stops when a step gains less than `tol` (each point weighs at most 1: a shift of
    0.01 standard errors gains ~5e-5). Falls back to `polish` where the start violates a
    `require` or the objective has no curvature (least squares). reach (dim,): the most one step
    may move each component (`step_reach`); a longer step is scaled down whole."""
    free = ~integrality & (hi > lo)
    if obj._curv is None or not free.any():
        return polish(obj, theta, points, s2, lo, hi, integrality, rho=rho)
    x = np.array(theta, float)
    basis = np.eye(len(x))[free]
    f0 = float(obj.value(x, points, s2, rho))
    lam, small = 1e-4, 0
    for _ in range(max_iter):
        g, H, viol = obj.curvature(x, points, s2, basis, rho)
        if viol > 0 or not (np.isfinite(g).all() and np.isfinite(H).all()):
            return polish(obj, x, points, s2, lo, hi, integrality, rho=rho)
        dg = np.maximum(np.abs(np.diag(H)), 1e-300)
        gained, damped = None, lam
        for _ in range(12):
            try:
                step = np.linalg.solve(H + lam * np.diag(dg), -g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            if reach is not None:
                step = step / max(1.0, float(np.max(np.abs(step) / reach[free])))
            xn = x.copy()
            xn[free] = np.clip(x[free] + step, lo[free], hi[free])
            fn = float(obj.value(xn, points, s2, rho))
            if fn < f0:
                gained, damped, x, f0 = f0 - fn, lam, xn, fn
                lam = max(lam / 10, 1e-9)
                break
            lam *= 10
        # converged: no step lowers F, or a nearly undamped (Newton) step gains less than tol, or
        # SMALL_STEPS damped ones in a row do (a parameter the objective does not see, such as a
        # horizontal plane's azimuth, keeps the damping high: 27 iterations of no gain on the 2M
        # temple's platform, 0.6 s)
        small = small + 1 if gained is not None and gained < tol else 0
        if gained is None or (gained < tol and damped <= 1e-2) or small >= SMALL_STEPS:
            break
    return x, f0


REACH_SIGMAS = 2.0  # a polishing step moves no surface by more than this many noise levels


def step_reach(problem, sigma: float) -> np.ndarray:
    """The most one Newton step may move each component of theta: REACH_SIGMAS sigma for lengths
    (positions and sizes), unbounded for the rest. A polish at the noise level is a local one:
    the few points just past an extent's edge hold it so weakly (a stair's width: ~3 points)
    that an undamped Gauss-Newton step jumps it by centimetres to wherever stray points happen
    to pay for more area (fit.final). Angles are left free: capped at that over the points'
    radius (their lever), the 2M temple's platform took 1.4 s to polish instead of 0.7 s."""
    lengths = ("length", "vec2", "vec3")
    return np.concatenate([np.full(p.size, REACH_SIGMAS * sigma if p.type in lengths else np.inf)
                           for p in problem.spec.free]) if problem.spec.free else np.zeros(0)
