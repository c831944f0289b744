"""Paper 1's objective F = sum_i 1 - exp(-d_i^2 / sigma^2), and least squares for comparison."""
from __future__ import annotations

import math

import numpy as np
from dataclasses import dataclass
from typing import Callable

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
    """value(theta, points, s2), batch(thetas (S, dim), points, s2) -> (S,),
    value_and_grad(theta, points, s2); points are padded to `padded_size` with zero weight."""

    kind: str
    _value: Callable
    _batch: Callable
    _vg: Callable

    def value(self, theta, points, s2):
        p, w = _pad(points)
        return self._value(theta, p, s2, w)

    def values(self, thetas, points, s2):
        """Objective of each row of thetas: one jitted call per candidate, which on CPU beats a
        vmapped batch (measured: 64 candidates x 10k points, 34 ms against 53 ms)."""
        p, w = _pad(points)
        p, w = jnp.asarray(p), jnp.asarray(w)
        return np.array([float(self._value(t, p, s2, w)) for t in np.asarray(thetas, float)])

    def batch(self, thetas, points, s2):
        p, w = _pad(points)
        thetas = np.asarray(thetas, float)
        k = len(thetas)
        m = -(-k // 8) * 8  # a few batch shapes only
        if m > k:
            thetas = np.concatenate([thetas, np.repeat(thetas[:1], m - k, axis=0)])
        return self._batch(thetas, p, s2, w)[:k]

    def value_and_grad(self, theta, points, s2):
        p, w = _pad(points)
        return self._vg(theta, p, s2, w)


def make_objective(problem: FitProblem, kind: str = "robust") -> Objective:
    sq = problem.sqdistance
    viol = problem.violation or (lambda theta: 0.0)

    if kind == "robust":
        def f(theta, points, s2, w):
            # a violated `require` is worse than explaining no point at all
            v = viol(theta)
            n = jnp.sum(w)
            return jnp.sum(w * -jnp.expm1(-sq(theta, points) / s2)) + jnp.where(v > 0, n * (1 + v), 0.0)
    elif kind == "lsq":
        def f(theta, points, s2, w):
            v = viol(theta)
            return jnp.sum(w * sq(theta, points)) * (1 + jnp.where(v > 0, 1e3 * (1 + v), 0.0))
    else:
        raise ValueError(kind)
    return Objective(kind, jax.jit(f), jax.jit(jax.vmap(f, in_axes=(0, None, None, None))),
                     jax.jit(jax.value_and_grad(f)))
