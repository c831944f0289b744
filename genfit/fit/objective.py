"""Paper 1's objective F = sum_i 1 - exp(-d_i^2 / sigma^2), and least squares for comparison."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from genfit.jaxcfg import jax, jnp
from genfit.problem import FitProblem

OBJECTIVES = ("robust", "lsq")


def sigma_for_noise(eps: float) -> float:
    """sigma with psi(eps) = 1/2: a point at the noise distance weighs half (paper 1)."""
    return eps / math.sqrt(math.log(2.0))


def padded_size(n: int) -> int:
    """Sizes jitted functions are compiled for: a ladder of 2^(k/4) (at most 19% padding), so the
    changing near-sets of the polish reuse a handful of compilations instead of one each (~1 s)."""
    if n <= 1024:
        return 1024
    return int(math.ceil(2 ** (math.ceil(4 * math.log2(n)) / 4)))


def _pad(points):
    points = np.asarray(points, float)
    n = len(points)
    m = padded_size(n)
    w = np.zeros(m)
    w[:n] = 1.0
    if m > n:
        fill = points[:1] if n else np.zeros((1, 3))
        points = np.concatenate([points, np.repeat(fill, m - n, axis=0)])
    return points, w


@dataclass
class Objective:
    """value(theta, points, s2, rho), values(thetas (S, dim), points, s2, rho) -> (S,),
    value_and_grad(theta, points, s2, rho); rho: background density of the area prior (see
    make_objective). Points are padded to `padded_size` with zero weight."""

    kind: str
    _value: Callable
    _vg: Callable

    def value(self, theta, points, s2, rho=0.0):
        p, w = _pad(points)
        return self._value(theta, p, s2, w, rho)

    def values(self, thetas, points, s2, rho=0.0):
        """Objective of each row of thetas: one jitted call per candidate, which on CPU beats a
        vmapped batch (measured: 64 candidates x 10k points, 34 ms against 53 ms)."""
        p, w = _pad(points)
        p, w = jnp.asarray(p), jnp.asarray(w)
        return np.array([float(self._value(t, p, s2, w, rho)) for t in np.asarray(thetas, float)])

    def value_and_grad(self, theta, points, s2, rho=0.0):
        p, w = _pad(points)
        return self._vg(theta, p, s2, w, rho)


def background_density(points: np.ndarray, n_represented: int) -> float:
    """Points per m^3 if `n_represented` points filled the cloud's box evenly (each side at least
    1% of the diagonal, so a flat scan still has a volume)."""
    ext = points.max(0) - points.min(0)
    ext = np.maximum(ext, 0.01 * float(np.linalg.norm(ext)) + 1e-12)
    return float(n_represented / np.prod(ext))


def make_objective(problem: FitProblem, kind: str = "robust") -> Objective:
    """Robust: F = sum_i 1 - exp(-d_i^2/sigma^2) + rho sqrt(pi) sigma A(theta).

    The second term is the area prior: A is the model's surface area and rho a background density
    of points per m^3 (the scan's mean, `background_density`). Points spread at density rho
    would put rho sqrt(pi) sigma A into the first sum's savings near any surface, so the prior
    exactly cancels what a surface gains from clutter: open tubes, frusta and stair treads no
    longer grow into empty space to collect stray points (paper 1: "a taller column always
    collects more points"), while a real surface, far denser than the scan's mean, is unaffected.
    """
    sq = problem.sqdistance
    viol = problem.violation or (lambda theta: 0.0)
    area = problem.area or (lambda theta: 0.0)

    if kind == "robust":
        def f(theta, points, s2, w, rho):
            # a violated `require` is worse than explaining no point at all
            v = viol(theta)
            n = jnp.sum(w)
            prior = rho * math.sqrt(math.pi) * jnp.sqrt(s2) * area(theta)
            return jnp.sum(w * -jnp.expm1(-sq(theta, points) / s2)) + prior + jnp.where(v > 0, n * (1 + v), 0.0)
    elif kind == "lsq":
        def f(theta, points, s2, w, rho):
            v = viol(theta)
            return jnp.sum(w * sq(theta, points)) * (1 + jnp.where(v > 0, 1e3 * (1 + v), 0.0))
    else:
        raise ValueError(kind)
    value, grad = jax.jit(f), jax.jit(jax.grad(f))
    # not jax.value_and_grad: on XLA CPU its fused program returned NaN gradients for some point
    # counts (a stairway, 27,555 padded points) where jit(grad) is finite; one more forward pass
    return Objective(kind, value, lambda *a: (value(*a), grad(*a)))
