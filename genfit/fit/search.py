"""Global search without initial values: differential evolution over the bounded domain (integer
parameters included), annealing sigma from coarse to fine and carrying the population along."""
from __future__ import annotations

import warnings

import numpy as np
from scipy.optimize import differential_evolution

from genfit.fit.objective import Objective


def anneal_search(obj: Objective, points: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                  integrality: np.ndarray, sigmas: list[float], rng: np.random.Generator,
                  popsize: int = 15, gens_per_stage: int = 40, chunk: int = 64,
                  on_stage=None, feasible=None) -> tuple[np.ndarray, np.ndarray]:
    """Run DE at each sigma in turn, the next stage starting from the last population.

    Returns the final population (S, dim), sorted best first, and its energies (S,).
    """
    dim = len(lo)
    span = np.where(hi > lo, hi - lo, 1.0)
    n_pop = max(popsize * dim, 20)
    pop = _feasible_init(n_pop, lo, span, integrality, rng, feasible)
    energies = None

    for k, sigma in enumerate(sigmas):
        s2 = float(sigma) ** 2

        def func(x):  # x: (dim, S) from scipy's vectorized mode
            xs = np.ascontiguousarray(x.T)
            out = np.empty(len(xs))
            for i in range(0, len(xs), chunk):
                out[i:i + chunk] = np.asarray(obj.batch(xs[i:i + chunk], points, s2))
            return out

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = differential_evolution(
                func, list(zip(lo, hi)), strategy="best1bin", maxiter=gens_per_stage, popsize=popsize,
                tol=1e-8, mutation=(0.5, 1.0), recombination=0.7, seed=int(rng.integers(2**31)),
                polish=False, init=np.clip(pop, lo, hi), vectorized=True, updating="deferred",
                integrality=integrality if integrality.any() else None)
        pop, energies = np.asarray(res.population), np.asarray(res.population_energies)
        if on_stage:
            on_stage(k, sigma, float(res.fun))
    order = np.argsort(energies)
    return pop[order], energies[order]


def _feasible_init(n_pop, lo, span, integrality, rng, feasible, tries: int = 50) -> np.ndarray:
    """Uniform random members of the domain; where the model has `require` constraints, drawn
    among the candidates that satisfy them (rejection sampling), so the search starts feasible."""
    def draw(m):
        x = lo + rng.random((m, len(lo))) * span
        x[:, integrality] = np.round(x[:, integrality])
        return x
    if feasible is None:
        return draw(n_pop)
    keep = np.zeros((0, len(lo)))
    for _ in range(tries):
        x = draw(20 * n_pop)
        keep = np.vstack([keep, x[np.asarray(feasible(x))]])
        if len(keep) >= n_pop:
            return keep[:n_pop]
    return np.vstack([keep, draw(n_pop - len(keep))])  # constraints rarely hold: fill up at random


def distinct(pop: np.ndarray, energies: np.ndarray, lo: np.ndarray, hi: np.ndarray, k: int,
             min_sep: float = 0.02) -> list[np.ndarray]:
    """Up to k members of a sorted population that differ by more than min_sep of the bounds."""
    span = np.where(hi > lo, hi - lo, 1.0)
    out: list[np.ndarray] = []
    for x in pop:
        if all(np.max(np.abs((x - y) / span)) > min_sep for y in out):
            out.append(x)
        if len(out) == k:
            break
    return out
