"""Global search without initial values: differential evolution over the bounded domain (integer
parameters included), annealing sigma from coarse to fine and carrying the population along."""
from __future__ import annotations

import numpy as np

from genfit.fit.de import evolve, evolve_many
from genfit.fit.objective import Objective


def anneal_search(obj: Objective, points: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                  integrality: np.ndarray, sigmas: list[float], rng: np.random.Generator,
                  popsize: int = 15, gens_per_stage: int = 40,
                  on_stage=None, feasible=None, strata: int = 4, rho: float = 0.0,
                  strata_gens: int | None = None, init: np.ndarray | None = None,
                  single: bool = False, improve=None, engine=evolve) -> tuple[np.ndarray, np.ndarray]:
    """Run DE at each sigma in turn, the next stage starting from the last population.

    The first (coarsest) stage runs once per stratum of the widest integer parameter (see
    `strata_of`), each with its own population; the next stage starts from the best stratum's
    population plus the best member of every other one. Paper 1 splits the domain the same way.
    init: a population to start from instead (no strata), e.g. a coarser stage's.
    single: score the generations in float32 (Objective.values).
    improve: (theta, sigma) -> (theta, energy) or None, e.g. discrete neighbour moves (fit.moves),
    applied to the best member of every stratum and of every later stage, which it replaces when
    better. A stratum's best is often a row shifted by one column (an end column off the real
    row, the other end one short), which scores worse than the comb of thin columns another
    stratum settled on; one move makes it the real row, and the winner.
    engine: fit.de.evolve, or fit.de.evolve_scipy.
    Returns the final population (S, dim), sorted best first, and its energies (S,).
    """
    dim = len(lo)
    n_pop = max(popsize * dim, 20)
    pop, energies = None, None

    def improved(sigma, r):
        pop, en = r
        i = int(np.argmin(en))
        better = improve(pop[i], sigma) if improve else None
        if better is not None and better[1] < en[i]:
            pop, en = pop.copy(), en.copy()
            pop[i], en[i] = better
        return pop, en

    def scorer(sigma):
        s2 = float(sigma) ** 2
        return lambda x: obj.values(x, points, s2, rho, single=single)  # x: (S, dim), a whole generation

    def run(sigma, pop, blo, bhi, gens):
        res = engine(scorer(sigma), blo, bhi, np.clip(pop, blo, bhi), gens, rng, integrality,
                     mutation=(0.5, 1.0), recombination=0.7)
        return improved(sigma, res)

    for k, sigma in enumerate(sigmas):
        if k == 0 and init is not None:
            pop, energies = run(sigma, np.asarray(init, float), lo, hi, gens_per_stage)
        elif k == 0:
            runs, parts = [], strata_of(lo, hi, integrality, strata)
            gens = strata_gens or gens_per_stage  # each stratum converges as far as a plain stage would
            inits = [_feasible_init(n_pop, blo, np.where(bhi > blo, bhi - blo, 1.0), integrality, rng, feasible)
                     for blo, bhi in parts]
            if engine is evolve:  # the strata side by side, one call per generation (fit.de.evolve_many)
                res = evolve_many(scorer(sigma), [(blo, bhi, x) for (blo, bhi), x in zip(parts, inits)], gens, rng,
                                  integrality, mutation=(0.5, 1.0), recombination=0.7)
                runs = [improved(sigma, r) for r in res]
            else:
                runs = [run(sigma, x, blo, bhi, gens) for (blo, bhi), x in zip(parts, inits)]
            runs.sort(key=lambda r: float(np.min(r[1])))
            pop, energies = runs[0]
            if len(runs) > 1:  # keep the other strata's champions in play
                worst = np.argsort(energies)[::-1][:len(runs) - 1]
                for w, (p2, e2) in zip(worst, runs[1:]):
                    pop[w], energies[w] = p2[np.argmin(e2)], np.min(e2)
        else:
            pop, energies = run(sigma, pop, lo, hi, gens_per_stage)
        if on_stage:
            on_stage(k, sigma, float(np.min(energies)))
    order = np.argsort(energies)
    return pop[order], energies[order]


def strata_of(lo, hi, integrality, k: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Split the integer parameter with the widest relative range (a count: 2 .. 40) into k
    geometric sub-ranges (2 .. 40 gives 2-3, 4-8, 9-18, 19-40); no split when no integer spans 2k values."""
    width = np.where(integrality, hi - lo + 1, 0)
    if k <= 1 or width.max(initial=0) < 2 * k:
        return [(lo, hi)]
    j = int(np.argmax(width / np.maximum(np.abs(lo), 1)))
    edges = np.unique(np.round(np.geomspace(max(lo[j], 1), hi[j] + 1, k + 1)))
    edges[0], edges[-1] = lo[j], hi[j] + 1
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        if b - 1 >= a:
            blo, bhi = lo.copy(), hi.copy()
            blo[j], bhi[j] = a, b - 1
            out.append((blo, bhi))
    return out


INIT_DRAWS = 20  # candidates drawn per member wanted, per round of _feasible_init's rejection sampling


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
        x = draw(INIT_DRAWS * n_pop)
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
