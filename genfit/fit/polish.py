"""Gradient polish (L-BFGS-B with JAX gradients) of the continuous parameters; integers held."""
from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from genfit.fit.objective import Objective


def polish(obj: Objective, theta: np.ndarray, points: np.ndarray, s2: float, lo: np.ndarray,
           hi: np.ndarray, integrality: np.ndarray, maxiter: int = 100, rho: float = 0.0,
           size: int = 0) -> tuple[np.ndarray, float]:
    """Minimise the objective over the continuous components of theta, from theta."""
    free = ~integrality & (hi > lo)
    if not free.any():
        return theta, float(obj.value(theta, points, s2, rho, size))
    base = np.array(theta, float)
    scale = np.where(hi > lo, hi - lo, 1.0)[free]

    def fg(u):
        x = base.copy()
        x[free] = lo[free] + u * scale
        v, g = obj.value_and_grad(x, points, s2, rho, size)
        g = np.asarray(g)[free] * scale
        return float(v), np.where(np.isfinite(g), g, 0.0)

    u0 = np.clip((base[free] - lo[free]) / scale, 0, 1)
    res = minimize(fg, u0, jac=True, method="L-BFGS-B", bounds=[(0.0, 1.0)] * int(free.sum()),
                   options={"maxiter": maxiter, "ftol": 1e-12, "gtol": 1e-10})
    out = base.copy()
    out[free] = lo[free] + res.x * scale
    return out, float(res.fun)
