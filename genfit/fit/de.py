"""Differential evolution, best1bin with deferred updating, one whole generation per call of the
objective: scipy's `differential_evolution` strategy (dithered mutation, binomial crossover,
integer parameters rounded on a range widened by half a unit each side, out-of-bounds components
redrawn at random), without its per-member Python loop.

scipy draws each member's partners with a shuffle of the whole population, one call per member:
~1.2 ms of every 96-member generation, as long as the native kernel takes to score it
(compiler.native). Here the partners of all members are drawn at once.
"""
from __future__ import annotations

import warnings

import numpy as np
from scipy.optimize import differential_evolution


COLLAPSED = 1e-3  # a population within this share of every bound's range has converged


def evolve(func, lo, hi, init, gens: int, rng: np.random.Generator, integrality=None,
           mutation=(0.5, 1.0), recombination: float = 0.7,
           collapsed: float = COLLAPSED) -> tuple[np.ndarray, np.ndarray]:
    """Run `gens` generations from the population `init` (S, dim) within [lo, hi], fewer once
    every member lies within `collapsed` of every range of the others: its mutations are then as
    small, and the polish that follows a search refines faster (an annealed search's last stages
    start so: a third of a column row's generations had been spent there).

    func: (S, dim) -> (S,) energies. integrality: bool (dim,), integer components (rounded).
    Returns (population, energies), the population in parameter space, integers rounded."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    integ = np.zeros(len(lo), bool) if integrality is None else np.asarray(integrality, bool)
    # integers: each value of lo .. hi gets the same share of the unit interval
    a = np.where(integ, np.ceil(lo) - 0.5 + 1e-9, lo)
    b = np.where(integ, np.floor(hi) + 0.5 - 1e-9, hi)
    span = b - a
    fixed = span <= 0

    def scale(u):
        x = a + u * span
        x[:, integ] = np.round(x[:, integ])
        return np.where(fixed, lo, x)

    pop = np.clip((np.asarray(init, float) - a) / np.where(fixed, 1.0, span), 0.0, 1.0)
    pop[:, fixed] = 0.0
    S, dim = pop.shape
    energies = np.array(func(scale(pop)), float)  # a copy: func may return a read-only view
    rows = np.arange(S)
    for _ in range(gens):
        if float((pop.max(axis=0) - pop.min(axis=0)).max()) < collapsed:
            break
        best = pop[int(np.argmin(energies))]
        r1, r2 = _partners(S, rng)
        f = rng.uniform(*mutation) if isinstance(mutation, tuple) else float(mutation)
        mutant = best + f * (pop[r1] - pop[r2])
        cross = rng.random((S, dim)) < recombination
        cross[rows, rng.integers(dim, size=S)] = True   # at least one component from the mutant
        trial = np.where(cross, mutant, pop)
        out = (trial < 0) | (trial > 1)
        if out.any():
            trial[out] = rng.random(int(np.count_nonzero(out)))
        e = np.asarray(func(scale(trial)), float)
        keep = e <= energies
        pop[keep], energies[keep] = trial[keep], e[keep]
    return scale(pop), energies


def _partners(S: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Two partners for each member i, distinct from each other and from i (S >= 3)."""
    i = np.arange(S)
    r1 = (i + 1 + rng.integers(S - 1, size=S)) % S            # any member but i
    r2 = (i + 1 + rng.integers(S - 2, size=S)) % S            # any but i, then step over r1
    r2 = np.where((r2 - i) % S >= (r1 - i) % S, (r2 + 1) % S, r2)
    return r1, r2


def evolve_scipy(func, lo, hi, init, gens: int, rng: np.random.Generator, integrality=None,
                 mutation=(0.5, 1.0), recombination: float = 0.7) -> tuple[np.ndarray, np.ndarray]:
    """`evolve` by scipy's own implementation (same strategy and settings; another random stream).
    The template matcher (fit.match) keeps it: its generations cost far more than the partners'
    draw, and its results on the ridge depend on the stream (the pattern width `a` is barely
    held by the data: seeds 0-2 give e_surface 0.04 or 0.13-0.15 um with either implementation)."""
    integ = None if integrality is None or not np.any(integrality) else integrality
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = differential_evolution(
            lambda x: func(np.ascontiguousarray(x.T)), list(zip(lo, hi)), strategy="best1bin", maxiter=gens,
            popsize=1, tol=1e-8, mutation=mutation, recombination=recombination, seed=int(rng.integers(2**31)),
            polish=False, init=init, vectorized=True, updating="deferred", integrality=integ)
    return np.asarray(res.population), np.asarray(res.population_energies)
