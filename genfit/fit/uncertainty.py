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

import functools

import numpy as np

from genfit.fit.objective import block_sums, distances, native_of
from genfit.jaxcfg import jax, jnp
from genfit.problem import FitProblem

CUT = 4.0  # points beyond CUT sigma carry exp(-16) of the weight: left out
INLIER = 2.5  # the least-squares fallback's inliers: within INLIER sigma


def standard_errors(problem: FitProblem, theta: np.ndarray, points: np.ndarray, sigma: float,
                    integrality: np.ndarray, lo: np.ndarray, hi: np.ndarray, d=None) -> np.ndarray:
    """stderr (dim,) of theta from the points near the model (see module doc). Integers and
    parameters held at a bound get 0; directions the data do not determine get inf. d: the
    points' distances, where the caller has them."""
    dim = len(theta)
    out = np.zeros(dim)
    free = ~integrality & (hi > lo)
    d_all = distances(problem, theta, points) if d is None else d
    keep = d_all < CUT * sigma
    near = points[keep]
    k = int(free.sum())
    if not free.any() or len(near) <= k:
        out[free] = np.inf
        return out
    basis = np.eye(dim)[free]
    nat = native_of(problem)
    ug = nat.sq_gradients(theta, near, basis) if nat is not None else None
    if ug is not None:  # the native kernel's distances and central differences (as Objective.curvature)
        sums = _moment_sums(*ug, float(sigma) ** 2, (INLIER * sigma) ** 2)
    else:
        f = _moments(problem.sqdistance)
        th = jnp.asarray(theta, float)
        # a few fixed block sizes: one compilation per model (objective.blocks)
        sums = block_sums(lambda blk, w: f(th, blk, w, jnp.asarray(basis), float(sigma) ** 2, (INLIER * sigma) ** 2),
                          near)
    out[free] = errors_from_moments(*sums, k)
    return out


@functools.lru_cache(maxsize=32)
def _moments(sq):
    """The jitted sums of `errors_from_moments` for the squared distance `sq` of one problem: the
    Jacobian J_i = grad d_i from J2_i = grad d_i^2 = 2 d_i J_i, one forward pass per free
    parameter, each reduced as it comes (no (n, k) Jacobian is held: 1.5 s -> ~0.1 s for the 2M
    temple's row)."""
    def f(theta, points, w, basis, s2, t2):
        u = sq(theta, points)
        cols = [jax.jvp(lambda t: sq(t, points), (theta,), (b,))[1] for b in basis]
        ch, cb, cl, inl = _weights(u, s2, t2, jnp)
        inl = inl * w

        def gram(c):
            return jnp.stack([jnp.stack([jnp.sum(w * c * a * b) for b in cols]) for a in cols])
        return gram(ch), gram(cb), gram(cl), jnp.sum(inl * u), jnp.sum(inl)
    return jax.jit(f)


def _weights(u, s2: float, t2: float, xp):
    """Per point, from its squared distance u: the weights of J2 J2^T (J2 = grad u) in the sums
    H, B and L of `errors_from_moments`, and its inlier flag; xp: numpy or jax.numpy."""
    inv = 1.0 / (4 * xp.maximum(u, 1e-30))                  # J J^T = J2 J2^T / (4 d^2)
    e = xp.exp(-u / s2)
    dpsi = 2 / s2 * (1 - 2 * u / s2) * e                    # rho''(d)
    psi2 = (2 / s2 * e) ** 2 * u                            # rho'(d)^2 = (2 d / s2 e)^2
    inl = xp.where(u < t2, 1.0, 0.0)
    return inv * dpsi, inv * psi2, inv * inl, inl


def _moment_sums(u: np.ndarray, G: np.ndarray, s2: float, t2: float):
    """`_moments`' sums from the squared distances u (n,) and their gradients G (k, n)."""
    ch, cb, cl, inl = _weights(u, s2, t2, np)
    return (G * ch) @ G.T, (G * cb) @ G.T, (G * cl) @ G.T, float(np.sum(inl * u)), float(np.sum(inl))


def sandwich_errors(J: np.ndarray, d: np.ndarray, sigma: float) -> np.ndarray:
    """stderr of the free parameters from the Jacobian J (n, k) of the distances d (n,) of the
    points within CUT sigma (see the module doc); inf where the data do not determine them."""
    s2 = sigma * sigma
    e = np.exp(-d * d / s2)
    psi = 2 * d / s2 * e                      # rho'(d)
    dpsi = 2 / s2 * (1 - 2 * d * d / s2) * e  # rho''(d)
    inl = d < INLIER * sigma
    Ji = J[inl]
    return errors_from_moments((J * dpsi[:, None]).T @ J, (J * (psi * psi)[:, None]).T @ J, Ji.T @ Ji,
                               float(np.sum(d[inl] ** 2)), float(inl.sum()), J.shape[1])


def errors_from_moments(H, B, L, ss: float, n_inl: float, k: int) -> np.ndarray:
    """The sandwich H^-1 B H^-1's standard errors (H = sum rho'' J J^T, B = sum rho'^2 J J^T);
    where H is not positive definite, least squares on the inliers, s^2 L^-1 with L = sum over
    the inliers of J J^T and s^2 = ss / (n_inl - k) (their dof-corrected mean squared distance)."""
    cov = _sandwich(H, B)
    if cov is None:
        cov = _pinv_psd(L)
        if cov is not None:
            cov = cov * (ss / max(n_inl - k, 1))
    if cov is None:
        return np.full(k, np.inf)
    se = np.sqrt(np.maximum(np.diag(cov), 0))
    se[~np.isfinite(np.diag(cov))] = np.inf
    return se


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
