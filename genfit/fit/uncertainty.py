"""Standard errors at the optimum: the sandwich (M-estimator) covariance of the robust objective.

For F = sum_i rho(d_i), rho(d) = 1 - exp(-d^2/sigma^2), the estimate's asymptotic covariance is
H^-1 B H^-1 (Huber, Robust Statistics, ch. 6) with J_i = d d_i / d theta,
    H = sum_i rho''(d_i) J_i J_i^T   (Gauss-Newton: the curvature of d itself left out)
    B = sum_i rho'(d_i)^2 J_i J_i^T.
Points far from the surface have rho' ~ 0 and drop out, points near it are weighed as the fit
weighed them, and the noise level needs no separate estimate. Where H is not positive definite
(an optimum the objective barely holds), we fall back to least squares on the inliers,
s^2 (J^T J)^-1 with s^2 their dof-corrected mean squared distance.
"""
from __future__ import annotations

import numpy as np

from genfit.jaxcfg import jax
from genfit.problem import FitProblem

CUT = 4.0  # points beyond CUT sigma carry exp(-16) of the weight: left out


def standard_errors(problem: FitProblem, theta: np.ndarray, points: np.ndarray, sigma: float,
                    integrality: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """stderr (dim,) of theta from the points near the model (see module doc). Integers and
    parameters held at a bound get 0; directions the data do not determine get inf."""
    dim = len(theta)
    out = np.zeros(dim)
    free = ~integrality & (hi > lo)
    d_all = _rows(lambda q: problem.distance(theta, q), points)
    keep = d_all < CUT * sigma
    near, d = points[keep], d_all[keep]
    k = int(free.sum())
    if not free.any() or len(near) <= k:
        out[free] = np.inf
        return out
    jac = jax.jit(jax.jacfwd(problem.distance, argnums=0))
    J = np.vstack([_rows(lambda q: jac(theta, q), near[i:i + 20000])
                   for i in range(0, len(near), 20000)])[:, free]
    out[free] = sandwich_errors(J, d, sigma)
    return out


def sandwich_errors(J: np.ndarray, d: np.ndarray, sigma: float) -> np.ndarray:
    """stderr of the free parameters from the Jacobian J (n, k) of the distances d (n,) of the
    points within CUT sigma (see the module doc); inf where the data do not determine them."""
    k = J.shape[1]
    s2 = sigma * sigma
    e = np.exp(-d * d / s2)
    psi = 2 * d / s2 * e                      # rho'(d)
    dpsi = 2 / s2 * (1 - 2 * d * d / s2) * e  # rho''(d)
    H = (J * dpsi[:, None]).T @ J
    B = (J * (psi * psi)[:, None]).T @ J
    cov = _sandwich(H, B)
    if cov is None:
        inl = d < 2.5 * sigma
        Ji = J[inl]
        s2_ls = float(np.sum(d[inl] ** 2) / max(int(inl.sum()) - k, 1))
        cov = _pinv_psd(Ji.T @ Ji)
        if cov is not None:
            cov = cov * s2_ls
    if cov is None:
        return np.full(k, np.inf)
    se = np.sqrt(np.maximum(np.diag(cov), 0))
    se[~np.isfinite(np.diag(cov))] = np.inf
    return se


def _rows(f, pts: np.ndarray, step: int = 256) -> np.ndarray:
    """f over the rows of pts, padded to a multiple of `step` (repeating the first), so clouds and
    regions of similar size share one compiled program; the padding's rows are dropped."""
    n = len(pts)
    m = step * -(-n // step)
    padded = np.concatenate([pts, np.repeat(pts[:1], m - n, axis=0)]) if m > n else pts
    return np.asarray(f(padded))[:n]


def _sandwich(H, B):
    try:
        w, V = np.linalg.eigh(H)
    except np.linalg.LinAlgError:
        return None
    if not w.size or w.min() <= 1e-12 * max(w.max(), 1e-300):
        return None
    Hi = (V / w) @ V.T
    return Hi @ B @ Hi


def _pinv_psd(M):
    """Inverse of a PSD matrix with undetermined directions set to inf variance."""
    try:
        w, V = np.linalg.eigh(M)
    except np.linalg.LinAlgError:
        return None
    tiny = w.max() * 1e-12 if w.size and w.max() > 0 else 1.0
    inv = np.where(w > tiny, 1.0 / np.maximum(w, tiny), 0.0)
    cov = (V * inv) @ V.T
    bad = (np.abs(V[:, w <= tiny]) > 1e-6).any(axis=1) if (w <= tiny).any() else np.zeros(len(w), bool)
    cov[bad, :] = np.inf
    cov[:, bad] = np.inf
    return cov
