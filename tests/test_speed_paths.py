"""The fast paths of large clouds give the answers of the plain ones: the noise estimate from
blocks of cells (cloud.estimate_noise above LOCAL_NOISE_POINTS) and the Levenberg-Marquardt polish
(fit.polish.newton) of the last full-density stage."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import scan_of

import genfit.cloud as cloud_mod
import genfit.noise as noise_mod
from genfit.cloud import bbox
from genfit.noise import estimate_noise
from genfit.compiler.lower import compile_problem
from genfit.fit.objective import make_objective, native_of, sigma_for_noise
from genfit.fit.polish import newton, polish
from genfit.load import load_model
from genfit.problem import ScanInfo


def test_bbox_matches_numpy():
    pts = np.random.default_rng(0).normal(size=(1000, 3)) * [1, 10, 100]
    lo, hi = bbox(pts)
    np.testing.assert_array_equal(lo, pts.min(0))
    np.testing.assert_array_equal(hi, pts.max(0))


@pytest.mark.parametrize("noise", [0.002, 0.01])
def test_block_noise_estimate_matches_full_tree(noise, monkeypatch):
    """A sphere and a box scanned with Gaussian noise along the normals and 10% outliers: the
    blocks' neighbourhoods are the full cloud's, so the two estimates agree within 6% (and both
    find the noise within the estimator's own bias at this density, 30%)."""
    pts = np.vstack([scan_of("stdlib:sphere", dict(center=[0.0, 0.0, 0.0], radius=[1.0]), 60000, noise, 0.1, 1),
                     scan_of("stdlib:box", dict(center=[3.0, 0.0, 0.0], size=[1.5, 1.0, 0.8], yaw=[0.3], pitch=[0.0],
                                                roll=[0.0]), 60000, noise, 0.1, 2)])
    full = estimate_noise(pts, np.random.default_rng(0))
    monkeypatch.setattr(noise_mod, "LOCAL_NOISE_POINTS", 10000)
    blocks = estimate_noise(pts, np.random.default_rng(0))
    assert abs(full / noise - 1) < 0.3 and abs(blocks / noise - 1) < 0.3
    assert abs(blocks / full - 1) < 0.06
    from genfit.fit.grid import CellGrid  # the same blocks from the extraction's grid (fit.run.noise_level)
    cells = estimate_noise(pts, np.random.default_rng(0), blocks=CellGrid(pts).noise_blocks)
    assert abs(cells / full - 1) < 0.06


def test_counting_sort_makes_the_grid_of_the_plain_sort(monkeypatch):
    """fit.grid.CellGrid sorts the points into cells by numpy's radix argsort (boxes up to
    RADIX_CELLS cells), by numba's counting sort (up to COUNTING_CELLS), else by argsort: the same
    cells, counts and points, each point once; the first two in the same (stable) order."""
    import genfit.fit.grid as grid_mod
    pts = scan_of("stdlib:box", dict(center=[0.0, 0.0, 0.0], size=[3.0, 2.0, 1.0], yaw=[0.3], pitch=[0.1],
                                     roll=[0.0]), 80000, 0.01, 0.2, 3)
    a = grid_mod.CellGrid(pts)
    assert np.prod(grid_mod.cell_keys(pts, a.lo, a.points_hi, a.h)[1]) <= grid_mod.RADIX_CELLS  # the radix path
    monkeypatch.setattr(grid_mod, "RADIX_CELLS", 0)
    c = grid_mod.CellGrid(pts)
    np.testing.assert_array_equal(a.order, c.order)
    np.testing.assert_array_equal(a.sorted, c.sorted)
    np.testing.assert_array_equal(a.starts, c.starts)
    monkeypatch.setattr(grid_mod, "COUNTING_CELLS", 0)
    b = grid_mod.CellGrid(pts)
    assert a.n_cells > 100
    np.testing.assert_array_equal(a.starts, b.starts)
    np.testing.assert_array_equal(a.counts, b.counts)
    np.testing.assert_array_equal(a.centres, b.centres)
    np.testing.assert_array_equal(np.sort(a.order), np.arange(len(pts)))
    np.testing.assert_array_equal(a.sorted, pts[a.order])
    for s, c in zip(a.starts, a.counts):  # the same points in each cell
        np.testing.assert_array_equal(np.sort(a.order[s:s + c]), np.sort(b.order[s:s + c]))


@pytest.mark.parametrize("model,truth,start", [
    ("stdlib:column_row", dict(count=[5], first=[-2.0, -1.0], last=[2.0, 1.0], radius=[0.2], base=[0.0], height=[2.0]),
     [5, -1.99, -1.01, 2.005, 0.99, 0.21]),
    ("stdlib:sphere", dict(center=[0.1, -0.2, 0.3], radius=[0.45]), [0.11, -0.19, 0.29, 0.44]),
])
def test_newton_polish_reaches_the_lbfgs_optimum(model, truth, start):
    pts = scan_of(model, truth, 40000, 0.005, 0.2, 3)
    prog = load_model(model)
    sets = {k: v for k, v in truth.items() if k in ("base", "height")}
    pb = compile_problem(prog, ScanInfo.of(pts), sets=sets)
    obj = make_objective(pb)
    lo, hi = pb.spec.bounds()
    integ = pb.spec.integrality()
    s2 = sigma_for_noise(0.005) ** 2
    start = np.asarray(start, float)
    x_l, f_l = polish(obj, start, pts, s2, lo, hi, integ, maxiter=500, rho=50.0)
    x_n, f_n = newton(obj, start, pts, s2, lo, hi, integ, rho=50.0)
    assert f_n <= f_l + 1e-5
    np.testing.assert_allclose(x_n, x_l, atol=2e-6)


def test_newton_stops_on_a_parameter_the_objective_does_not_see():
    """A horizontal plane's azimuth changes nothing at tilt 0 (its bound): Newton's damping stays
    high there, and it used to run all 30 iterations for gains below its tolerance (the 2M
    temple's platform: 27 passes over 356k points). It stops after SMALL_STEPS of them, at the
    L-BFGS optimum."""
    pts = scan_of("stdlib:plane", dict(tilt=[0.0], azimuth=[0.0], offset=[0.3]), 100000, 0.005, 0.2, 4)
    pb = compile_problem(load_model("stdlib:plane"), ScanInfo.of(pts))
    obj = make_objective(pb)
    lo, hi = pb.spec.bounds()
    integ = pb.spec.integrality()
    s2 = sigma_for_noise(0.005) ** 2
    start = np.array([0.002, 1.0, float(np.median(pts[:, 2]) - ScanInfo.of(pts).center[2]) + 0.002])
    calls = []
    curvature = obj.curvature
    obj.curvature = lambda *a, **k: calls.append(1) or curvature(*a, **k)
    try:
        x_n, f_n = newton(obj, start, pts, s2, lo, hi, integ)
    finally:
        del obj.curvature
    x_l, f_l = polish(obj, start, pts, s2, lo, hi, integ, maxiter=500)
    assert len(calls) <= 8, len(calls)  # 1-2 steps that gain, SMALL_STEPS that do not
    assert f_n <= f_l + 1e-5
    assert x_n[0] < 1e-4 and abs(x_n[2] - x_l[2]) < 1e-6  # horizontal (to 0.1 mm over 1 m), at the same height


def test_a_collapsed_population_stops_evolving():
    """fit.de.evolve: once every member lies within COLLAPSED of the others in every range, the
    stage ends (the annealed search's last stages of a column row started so)."""
    from genfit.fit.de import COLLAPSED, evolve
    lo, hi = np.array([0.0, -1.0]), np.array([1.0, 1.0])
    calls = []

    def f(x):
        calls.append(len(x))
        return (x[:, 0] - 0.3) ** 2 + x[:, 1] ** 2
    rng = np.random.default_rng(0)
    init = np.array([0.3, 0.0]) + rng.normal(0, 0.1 * COLLAPSED, (20, 2))
    pop, en = evolve(f, lo, hi, init, 40, rng)
    assert len(calls) == 1  # the first scoring only
    np.testing.assert_allclose(en, f(pop), atol=1e-15)
    calls.clear()
    evolve(f, lo, hi, lo + rng.random((20, 2)) * (hi - lo), 40, rng)
    assert len(calls) > 10  # a spread population evolves (and may collapse on the way)


def test_standard_errors_from_forward_passes_equal_the_explicit_jacobian():
    """fit.uncertainty sums J J^T from one forward pass per parameter; the sandwich on the explicit
    (n, k) Jacobian of the distances gives the same standard errors."""
    from genfit.fit.uncertainty import CUT, sandwich_errors, standard_errors
    from genfit.jaxcfg import jax
    truth = dict(count=[5], first=[-2.0, -1.0], last=[2.0, 1.0], radius=[0.2], base=[0.0], height=[2.0])
    pts = scan_of("stdlib:column_row", truth, 30000, 0.005, 0.2, 3)
    pb = compile_problem(load_model("stdlib:column_row"), ScanInfo.of(pts), sets=dict(base=[0.0], height=[2.0]))
    lo, hi = pb.spec.bounds()
    integ = pb.spec.integrality()
    theta = np.array([5, -2.0, -1.0, 2.0, 1.0, 0.2])
    sigma = sigma_for_noise(0.005)
    se = standard_errors(pb, theta, pts, sigma, integ, lo, hi)
    d = np.asarray(pb.distance(theta, pts))
    keep = d < CUT * sigma
    J = np.asarray(jax.jacfwd(pb.distance)(theta, pts[keep]))[:, ~integ]
    np.testing.assert_allclose(se[~integ], sandwich_errors(J, d[keep], sigma), rtol=1e-9)
    assert se[0] == 0 and np.all(se[1:] > 0) and np.all(se[1:] < 1e-3)


def test_warm_up_compiles_what_the_polish_then_calls():
    """fit.warm: after the warm-up thread, the polish's calls (other thetas, point sets of other
    sizes, Python scalars as the fit passes them) find their programs compiled: no jitted kernel
    gains a cache entry. stop() ends the thread."""
    from genfit.fit.objective import BLOCKS
    from genfit.fit.uncertainty import _moments, standard_errors
    from genfit.fit.warm import warm_up
    truth = dict(count=[4], first=[-3.0, 0.0], last=[3.0, 0.0], radius=[0.3], base=[0.0], height=[3.0])
    pts = scan_of("stdlib:column_row", truth, 40000, 0.005, 0.1, 0)
    pb = compile_problem(load_model("stdlib:column_row"), ScanInfo.of(pts), sets=dict(base=[0.0], height=[3.0]))
    obj = make_objective(pb)
    lo, hi = pb.spec.bounds()
    integ = pb.spec.integrality()
    s = sigma_for_noise(0.005)
    warm = warm_up(pb, obj, lo, hi, integ, 10000, s, 2.0)
    warm.thread.join(timeout=120)
    assert not warm.thread.is_alive()
    warm.stop()
    # with native kernels (compiler.native) the values, gradients, distances, the curvature's
    # points' part and the standard errors' sums do not run on XLA
    nat = native_of(pb)
    kernels = ([] if nat is not None else [obj._block, obj._block_grad, pb.sqdistance, pb.distance, obj._curv[0],
                                          _moments(pb.sqdistance)]) + [obj._curv[1]]
    before = [k._cache_size() for k in kernels]
    assert all(n >= 1 for n in before)
    # the warm-up loaded the float64 kernels: sums and distances
    assert nat is None or all(nat._kernels.get((True, dist)) is not None for dist in (False, True))
    theta = np.array([4, -3.0, 0.0, 3.0, 0.0, 0.3])
    basis = np.eye(6)[1:]
    obj.value(theta, pts[:10000], s * s, 1.5)               # the harmonic polishes' subsample
    obj.value_and_grad(theta, pts[:25000], s * s, 1.5)      # a stage's near set
    obj.curvature(theta, pts[:BLOCKS[-1] + 100], s * s, basis, 1.5)
    standard_errors(pb, theta, pts, s, integ, lo, hi)
    assert [k._cache_size() for k in kernels] == before


def test_a_frozen_arrays_box_is_computed_once(monkeypatch):
    """cloud.bbox keeps the box of a read-only array that owns its data (fit.pool's points left),
    and of nothing else; the caller may change what it was given; a freed array's entry goes."""
    import gc
    calls = []
    inner = cloud_mod._bbox
    monkeypatch.setattr(cloud_mod, "_bbox", lambda p: calls.append(len(p)) or inner(p))
    pts = np.random.default_rng(0).normal(size=(1000, 3))
    frozen = pts.copy()
    frozen.flags.writeable = False
    lo, hi = cloud_mod.bbox(frozen)
    lo[:] = 99.0  # the caller's copy
    lo2, hi2 = cloud_mod.bbox(frozen)
    np.testing.assert_array_equal(lo2, pts.min(axis=0))
    np.testing.assert_array_equal(hi2, pts.max(axis=0))
    assert calls == [1000]
    cloud_mod.bbox(pts), cloud_mod.bbox(pts), cloud_mod.bbox(frozen[1:])  # writeable; a view
    assert calls == [1000, 1000, 1000, 999]
    n = len(cloud_mod._BOXES)
    del frozen
    gc.collect()
    assert len(cloud_mod._BOXES) == n - 1
