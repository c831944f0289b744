"""fit.de: the generation-at-once differential evolution finds minima, keeps integers integral and
inside their bounds, and draws each member's partners distinct from it and from each other."""
from __future__ import annotations

import numpy as np

from genfit.fit.de import _group_steps, _group_steps_apart, _partners, evolve, evolve_many, evolve_scipy


def test_partners_are_distinct_and_cover_the_population():
    rng = np.random.default_rng(0)
    for S in (3, 4, 7, 96):
        seen = np.zeros((S, S), int)
        for _ in range(300):
            r1, r2 = _partners(S, rng)
            i = np.arange(S)
            assert (r1 != i).all() and (r2 != i).all() and (r1 != r2).all()
            seen[i, r1] += 1
            seen[i, r2] += 1
        off = ~np.eye(S, dtype=bool)
        assert (seen[off] > 0).all() or S == 96  # every pair drawn (a 96-member population: most)
        assert seen[np.eye(S, dtype=bool)].sum() == 0


def _rastrigin(x):  # (S, 3): an integer count, two continuous components; minimum 0 at (7, 0.3, -1.2)
    c, u, v = x[:, 0], x[:, 1] - 0.3, x[:, 2] + 1.2
    return (c - 7) ** 2 + 20 + u ** 2 + v ** 2 - 10 * np.cos(2 * np.pi * u) - 10 * np.cos(2 * np.pi * v)


def test_evolve_finds_the_global_minimum_with_an_integer():
    lo, hi = np.array([2.0, -5.0, -5.0]), np.array([40.0, 5.0, 5.0])
    integ = np.array([True, False, False])
    for engine in (evolve, evolve_scipy):
        rng = np.random.default_rng(1)
        init = lo + rng.random((45, 3)) * (hi - lo)
        pop, en = engine(_rastrigin, lo, hi, init, 200, rng, integ)
        best = pop[np.argmin(en)]
        assert np.all(pop >= lo) and np.all(pop <= hi)
        assert np.all(pop[:, 0] == np.round(pop[:, 0]))
        assert best[0] == 7 and abs(best[1] - 0.3) < 0.01 and abs(best[2] + 1.2) < 0.01, (engine.__name__, best)
        np.testing.assert_allclose(en, _rastrigin(pop), atol=1e-12)  # energies belong to their members


def test_evolve_with_a_fixed_component():
    lo, hi = np.array([0.0, 1.5]), np.array([1.0, 1.5])
    rng = np.random.default_rng(2)
    init = np.column_stack([rng.random(20), np.full(20, 1.5)])
    pop, en = evolve(lambda x: (x[:, 0] - 0.25) ** 2 + x[:, 1], lo, hi, init, 60, rng)
    assert np.all(pop[:, 1] == 1.5) and abs(pop[np.argmin(en), 0] - 0.25) < 1e-3


def test_evolve_many_keeps_each_group_to_its_own_bounds_and_best():
    """Strata side by side (fit.search): each group converges to the minimum within its own
    bounds (the count's range 2-5 holds the optimum only at its edge, 5), none borrows another's
    best; a collapsed group is no longer scored."""
    def bowl(x):  # minimum 0 at (7, 0.3, -1.2)
        return (x[:, 0] - 7) ** 2 + (x[:, 1] - 0.3) ** 2 + (x[:, 2] + 1.2) ** 2

    integ = np.array([True, False, False])
    parts = [(np.array([2.0, -5.0, -5.0]), np.array([5.0, 5.0, 5.0])),
             (np.array([6.0, -5.0, -5.0]), np.array([18.0, 5.0, 5.0])),
             (np.array([19.0, -5.0, -5.0]), np.array([40.0, 5.0, 5.0]))]
    rng = np.random.default_rng(3)
    groups = [(lo, hi, lo + rng.random((45, 3)) * (hi - lo)) for lo, hi in parts]
    scored = []

    def func(x):
        scored.append(len(x))
        return bowl(x)
    out = evolve_many(func, groups, 300, rng, integ)
    for (lo, hi), (pop, en) in zip(parts, out):
        assert pop.shape == (45, 3) and np.all(pop >= lo) and np.all(pop <= hi)
        best = pop[np.argmin(en)]
        assert best[0] == np.clip(7, lo[0], hi[0])
        assert abs(best[1] - 0.3) < 0.01 and abs(best[2] + 1.2) < 0.01, best
        assert np.allclose(en, bowl(pop))
    assert scored[0] == 135 and min(scored) < 135  # a group stops being scored once it has collapsed


def test_batched_group_steps_draw_what_the_per_group_steps_draw():
    """evolve_many's strata (groups of one size) take their bests, partners and collapse test
    for all groups at once: the same arrays, the same groups stopped and the same random stream
    as one group at a time, so a search's results do not depend on which path ran."""
    for seed in range(20):
        r = np.random.default_rng(seed)
        G, m, dim = int(r.integers(1, 6)), int(r.integers(3, 50)), int(r.integers(1, 7))
        pop = r.random((G * m, dim))
        if seed % 2:
            pop[:m] = 0.5 + 1e-4 * pop[:m]  # the first group has collapsed
        energies = r.random(G * m)
        energies[m // 2] = energies[m // 2 + 1] = -1.0  # a tie: the first is the best
        bounds = np.arange(G + 1) * m
        out = []
        for steps in (_group_steps, _group_steps_apart):
            live, rng = np.ones(G, bool), np.random.default_rng(seed + 50)
            out.append((steps(pop, energies, bounds, rng, live, 1e-3), live, rng.random()))
        (a, live_a, next_a), (b, live_b, next_b) = out
        np.testing.assert_array_equal(live_a, live_b)
        assert live_a[0] == (seed % 2 == 0) and next_a == next_b
        if a is None:
            assert b is None and G == 1 and seed % 2
            continue
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
        assert (a[0][:m] == pop[m // 2]).all()
