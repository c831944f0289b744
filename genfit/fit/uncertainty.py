"""Standard errors from the curvature at the optimum: Gauss-Newton on the inlier distances."""
from __future__ import annotations

import numpy as np

from genfit.jaxcfg import jax
from genfit.problem import FitProblem


def standard_errors(problem: FitProblem, theta: np.ndarray, inliers: np.ndarray,
                    integrality: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """stderr (dim,) of theta: cov = s^2 (J^T J)^-1 with J = d(distance)/d(theta) over the inlier
    points and s^2 their mean squared distance (dof-corrected). Integers and parameters held at
    a bound get 0; directions the data do not determine get inf."""
    dim = len(theta)
    out = np.zeros(dim)
    free = ~integrality & (hi > lo)
    n = len(inliers)
    if not free.any() or n <= free.sum():
        out[free] = np.inf
        return out
    jac = jax.jit(jax.jacfwd(problem.distance, argnums=0))
    J = np.zeros((0, dim))
    d_all = []
    for i in range(0, n, 20000):
        chunk = inliers[i:i + 20000]
        J = np.vstack([J, np.asarray(jac(theta, chunk))])
        d_all.append(np.asarray(problem.distance(theta, chunk)))
    d = np.concatenate(d_all)
    J = J[:, free]
    k = int(free.sum())
    s2 = float(np.sum(d ** 2) / max(n - k, 1))
    JtJ = J.T @ J
    try:
        w, V = np.linalg.eigh(JtJ)
    except np.linalg.LinAlgError:
        out[free] = np.inf
        return out
    tiny = w.max() * 1e-12 if w.size and w.max() > 0 else 1.0
    inv_w = np.where(w > tiny, 1.0 / np.maximum(w, tiny), np.inf)
    var = np.einsum("ij,j,ij->i", V, np.where(np.isinf(inv_w), 0, inv_w), V) * s2
    undetermined = (np.abs(V[:, np.isinf(inv_w)]) > 1e-6).any(axis=1) if np.isinf(inv_w).any() else np.zeros(k, bool)
    se = np.sqrt(np.maximum(var, 0))
    se[undetermined] = np.inf
    out[free] = se
    return out
