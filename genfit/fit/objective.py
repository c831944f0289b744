"""Paper 1's objective F = sum_i 1 - exp(-d_i^2 / sigma^2), and least squares for comparison."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from genfit.jaxcfg import jax, jnp
from genfit.problem import FitProblem

OBJECTIVES = ("robust", "lsq")


def sigma_for_noise(eps: float) -> float:
    """sigma with psi(eps) = 1/2: a point at the noise distance weighs half (paper 1)."""
    return eps / math.sqrt(math.log(2.0))


@dataclass
class Objective:
    """value(theta, points, s2), batch(thetas (S, dim), points, s2) -> (S,), grad(theta, points, s2)."""

    kind: str
    value: Callable
    batch: Callable
    value_and_grad: Callable


def make_objective(problem: FitProblem, kind: str = "robust") -> Objective:
    sq = problem.sqdistance
    viol = problem.violation or (lambda theta: 0.0)

    if kind == "robust":
        def f(theta, points, s2):
            # a violated `require` is worse than explaining no point at all
            v = viol(theta)
            return jnp.sum(-jnp.expm1(-sq(theta, points) / s2)) + jnp.where(v > 0, points.shape[0] * (1 + v), 0.0)
    elif kind == "lsq":
        def f(theta, points, s2):
            v = viol(theta)
            return jnp.sum(sq(theta, points)) * (1 + jnp.where(v > 0, 1e3 * (1 + v), 0.0))
    else:
        raise ValueError(kind)
    return Objective(kind, jax.jit(f), jax.jit(jax.vmap(f, in_axes=(0, None, None))),
                     jax.jit(jax.value_and_grad(f)))
