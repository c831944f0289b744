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
    return evolve_many(func, [(lo, hi, init)], gens, rng, integrality, mutation, recombination, collapsed)[0]


def evolve_many(func, groups, gens: int, rng: np.random.Generator, integrality=None,
                mutation=(0.5, 1.0), recombination: float = 0.7,
                collapsed: float = COLLAPSED) -> list[tuple[np.ndarray, np.ndarray]]:
    """`evolve` for several populations side by side, groups = [(lo, hi, init), ...]: each
    evolves as it would alone (its own best, partners and bounds; it stops once collapsed), and
    one call of func scores the trials of all that still run. An annealed search's strata
    (fit.search) so share each generation's fixed costs (the part table's call, the threads'
    hand-over, this loop; ~1 ms a call on the 2M temple): one call per generation, not four.
    Returns [(population, energies)] in the order of groups."""
    integ = None if integrality is None else np.asarray(integrality, bool)
    A, SPAN, FIX, LO, U, sizes = [], [], [], [], [], []
    for lo, hi, init in groups:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        ig = np.zeros(len(lo), bool) if integ is None else integ
        # integers: each value of lo .. hi gets the same share of the unit interval
        a = np.where(ig, np.ceil(lo) - 0.5 + 1e-9, lo)
        b = np.where(ig, np.floor(hi) + 0.5 - 1e-9, hi)
        span = b - a
        fixed = span <= 0
        init = np.asarray(init, float)
        u = np.clip((init - a) / np.where(fixed, 1.0, span), 0.0, 1.0)
        u[:, fixed] = 0.0
        for lst, v in ((A, a), (SPAN, span), (FIX, fixed), (LO, lo)):
            lst.append(np.broadcast_to(v, init.shape))
        U.append(u)
        sizes.append(len(init))
    a, span, fixed, lo = (np.concatenate(v) for v in (A, SPAN, FIX, LO))
    pop = np.concatenate(U)
    ig = np.zeros(pop.shape[1], bool) if integ is None else integ
    bounds = np.cumsum([0] + sizes)
    S, dim = pop.shape

    icols = np.flatnonzero(ig)
    any_fixed = bool(fixed.any())

    def scale(u, rows=slice(None)):
        x = a[rows] + u * span[rows]
        if len(icols):
            x[:, icols] = np.round(x[:, icols])
        return np.where(fixed[rows], lo[rows], x) if any_fixed else x

    energies = np.array(func(scale(pop)), float)  # a copy: func may return a read-only view
    G, m = len(groups), sizes[0]
    steps = _group_steps if all(k == m for k in sizes) else _group_steps_apart  # the strata: equal sizes
    live = np.ones(G, bool)
    at = np.arange(S)
    rows = None  # the members of the groups still running; None: all of them
    for _ in range(gens):
        drawn = steps(pop, energies, bounds, rng, live, collapsed)
        if drawn is None:
            break
        best, r1, r2 = drawn
        if not live.all():
            rows = np.concatenate([np.arange(bounds[g], bounds[g + 1]) for g in range(G) if live[g]])
        f = rng.uniform(*mutation) if isinstance(mutation, tuple) else float(mutation)
        mutant = best + f * (pop[r1] - pop[r2])
        cross = rng.random((S, dim)) < recombination
        cross[at, rng.integers(dim, size=S)] = True   # at least one component from the mutant
        trial = np.where(cross, mutant, pop)
        out = (trial < 0) | (trial > 1)
        if out.any():
            trial[out] = rng.random(int(np.count_nonzero(out)))
        if rows is None:
            e = np.asarray(func(scale(trial)), float)
            keep = e <= energies
            pop[keep], energies[keep] = trial[keep], e[keep]
        else:
            e = np.asarray(func(scale(trial[rows], rows)), float)
            keep = e <= energies[rows]
            pop[rows[keep]], energies[rows[keep]] = trial[rows[keep]], e[keep]
    x = scale(pop)
    return [(x[bounds[g]:bounds[g + 1]], energies[bounds[g]:bounds[g + 1]]) for g in range(len(groups))]


def _group_steps(pop, energies, bounds, rng, live, collapsed):
    """A generation's start for groups of one size, as arrays over all groups at once: `live`
    cleared for the groups that collapsed (every range within `collapsed` of the unit cube);
    None when none is left, else (each member's group's best, its two partners), the partners
    drawn group after group as _partners draws them: the same as _group_steps_apart's to the bit."""
    G, m, dim = len(bounds) - 1, bounds[1], pop.shape[1]
    sp = pop.reshape(G, m, dim)
    live &= (sp.max(axis=1) - sp.min(axis=1)).max(axis=1) >= collapsed
    if not live.any():
        return None
    best = np.repeat(pop[energies.reshape(G, m).argmin(axis=1) + bounds[:-1]], m, axis=0)
    draws = [(rng.integers(m - 1, size=m), rng.integers(m - 2, size=m)) for _ in range(G)]
    r1, r2 = _steps(np.tile(np.arange(m), G), np.concatenate([d[0] for d in draws]),
                    np.concatenate([d[1] for d in draws]), m)
    offset = np.repeat(bounds[:-1], m)
    return best, r1 + offset, r2 + offset


def _group_steps_apart(pop, energies, bounds, rng, live, collapsed):
    """_group_steps for groups of any sizes, one group at a time."""
    S, dim = pop.shape
    G = len(bounds) - 1
    for g in range(G):
        p = pop[bounds[g]:bounds[g + 1]]
        live[g] = live[g] and float((p.max(axis=0) - p.min(axis=0)).max()) >= collapsed
    if not live.any():
        return None
    best, r1, r2 = np.empty((S, dim)), np.empty(S, int), np.empty(S, int)
    for g in range(G):
        a0, a1 = bounds[g], bounds[g + 1]
        best[a0:a1] = pop[a0 + int(np.argmin(energies[a0:a1]))]
        p1, p2 = _partners(a1 - a0, rng)
        r1[a0:a1], r2[a0:a1] = p1 + a0, p2 + a0
    return best, r1, r2


def _partners(S: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Two partners for each member i, distinct from each other and from i (S >= 3)."""
    return _steps(np.arange(S), rng.integers(S - 1, size=S), rng.integers(S - 2, size=S), S)


def _steps(i, u1, u2, S: int) -> tuple[np.ndarray, np.ndarray]:
    """The partners of members i (within populations of S) from their draws u1 < S - 1, u2 < S - 2."""
    r1 = (i + 1 + u1) % S            # any member but i
    r2 = (i + 1 + u2) % S            # any but i, then step over r1
    r2 = np.where((r2 - i) % S >= (r1 - i) % S, (r2 + 1) % S, r2)
    return r1, r2


def evolve_scipy(func, lo, hi, init, gens: int, rng: np.random.Generator, integrality=None,
                 mutation=(0.5, 1.0), recombination: float = 0.7) -> tuple[np.ndarray, np.ndarray]:
    """`evolve` by scipy's own implementation (same strategy and settings; another random stream).
    The template matcher (fit.match) keeps it: its generations cost far more than the partners'
    draw, and its results on the ridge depend on the stream (the pattern width `a` is barely
    held by the data: seeds 0-2 give e_surface 0.04 or 0.13-0.15 um with either implementation)."""
    from scipy.optimize import differential_evolution
    integ = None if integrality is None or not np.any(integrality) else integrality
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = differential_evolution(
            lambda x: func(np.ascontiguousarray(x.T)), list(zip(lo, hi)), strategy="best1bin", maxiter=gens,
            popsize=1, tol=1e-8, mutation=mutation, recombination=recombination, seed=int(rng.integers(2**31)),
            polish=False, init=init, vectorized=True, updating="deferred", integrality=integ)
    return np.asarray(res.population), np.asarray(res.population_energies)
