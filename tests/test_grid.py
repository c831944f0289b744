"""Grid culling (fit.grid): the culled passes find exactly the points a full scan finds, and the
culled objective equals the full-scan one to within 1e-6 relative, over random models and clouds."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import scan_of

from genfit.compiler.lower import compile_problem
import genfit.fit.grid as grid_module
from genfit.fit.grid import CellGrid
from genfit.fit.objective import culled_value, make_objective, native_of, robust_terms
from genfit.load import load_model
from genfit.problem import ScanInfo

CASES = [
    ("stdlib:sphere", dict(center=[0.1, -0.2, 0.3], radius=[0.45])),
    ("stdlib:box", dict(center=[0.0, 0.2, 0.0], size=[0.8, 0.5, 0.3], yaw=[0.4], pitch=[0.1], roll=[0.0])),
    ("stdlib:column_row", dict(count=[5], first=[-2.0, -1.0], last=[2.0, 1.0], radius=[0.2], base=[0.0],
                               height=[2.0])),
    ("stdlib:torus", dict(center=[0.0, 0.0, 0.0], tilt=[0.3], azimuth=[0.5], major=[0.6], minor=[0.1])),
]


def _problem(model, pts):
    return compile_problem(load_model(model), ScanInfo.of(pts))


@pytest.mark.parametrize("blocks", [False, True], ids=["cells", "blocks"])
@pytest.mark.parametrize("model,truth", CASES, ids=[c[0].split(":")[1] for c in CASES])
def test_culled_objective_equals_full_scan(model, truth, blocks, monkeypatch):
    """blocks: the cells tested block by block first (grids above BLOCKS_FROM cells)."""
    if blocks:
        monkeypatch.setattr(grid_module, "BLOCKS_FROM", 0)
    rng = np.random.default_rng(7)
    pts = scan_of(model, truth, 30000, 0.01, 0.3, 3)
    pb = _problem(model, pts)
    lo, hi = pb.spec.bounds()
    for h in (None, 0.05):  # the chosen cell size and a fine one
        grid = CellGrid(pts, h)
        assert grid.n_cells < len(pts)
        for _ in range(4):  # random candidates within the model's bounds, near the scan or not
            theta = lo + rng.random(len(lo)) * (hi - lo)
            sigma = float(rng.uniform(0.005, 0.2))
            d_full = np.asarray(pb.distance(theta, pts))
            nr = grid.near(lambda q: pb.distance(theta, q), 6 * sigma)
            assert set(nr.index.tolist()) == set(np.flatnonzero(d_full < 6 * sigma).tolist())
            np.testing.assert_allclose(nr.d, d_full[nr.index], rtol=0, atol=1e-12)
            np.testing.assert_array_equal(nr.points, pts[nr.index])
            full = float(np.sum(-np.expm1(-d_full ** 2 / sigma ** 2)))
            culled = float(np.sum(-np.expm1(-nr.d ** 2 / sigma ** 2))) + nr.n_far
            assert abs(culled - full) <= 1e-6 * full


@pytest.mark.parametrize("model,truth", CASES, ids=[c[0].split(":")[1] for c in CASES])
def test_fused_culled_objective_equals_full_scan(model, truth):
    """culled_value sums the kept cells' points in place (native kernel over runs of the sorted
    points): the full scan's value to within 1e-9 relative in float64 and 1e-6 in float32
    (against its own full scan), with points removed, and the area prior's and require's terms
    as the full scan counts them."""
    rng = np.random.default_rng(11)
    pts = scan_of(model, truth, 30000, 0.01, 0.3, 3)
    pb = _problem(model, pts)
    obj = make_objective(pb)
    lo, hi = pb.spec.bounds()
    grid = CellGrid(pts)
    gone = rng.choice(len(pts), 4000, replace=False)
    grid.remove(gone)
    alive = np.setdiff1d(np.arange(len(pts)), gone)
    true = np.concatenate([np.reshape(truth[p.name], -1) for p in pb.spec.free])
    thetas = [true] + [lo + rng.random(len(lo)) * (hi - lo) for _ in range(4)]
    for theta in thetas:
        sigma, rho = float(rng.uniform(0.005, 0.2)), float(rng.uniform(0, 50))
        d = np.asarray(pb.distance(theta, pts[alive]))
        viol = float(pb.violation(theta)) if pb.violation is not None else 0.0
        full = float(np.sum(-np.expm1(-d ** 2 / sigma ** 2))) + \
            float(robust_terms(viol, pb.surface_area(theta), sigma ** 2, rho, len(alive)))
        assert abs(obj.value(theta, pts[alive], sigma ** 2, rho) - full) <= 1e-9 * full
        v = culled_value(pb, theta, grid, sigma ** 2, rho)
        assert v is not None and abs(v - full) <= 1e-9 * full
        # float32 (the search's kernel, its exp to 1e-6 absolute): against its own full scan
        full32 = float(obj.values(theta[None], pts[alive], sigma ** 2, rho, single=True)[0])
        assert abs(culled_value(pb, theta, grid, sigma ** 2, rho, double=False) - full32) <= 1e-6 * full32
        assert abs(full32 - full) <= 1e-5 * full
    # several candidates in one call (shares of the candidates, not of the ranges): each as alone
    nat, sigma = native_of(pb), 0.05
    r0, r1, _ = grid.ranges(lambda q: np.zeros(len(q)), np.inf)  # every cell
    many = nat.ranged_values(np.stack(thetas), grid.soa(), r0, r1, sigma ** 2, 0.0, grid.n_alive)
    one = [nat.ranged_values(t[None], grid.soa(), r0, r1, sigma ** 2, 0.0, grid.n_alive)[0] for t in thetas]
    np.testing.assert_allclose(many, one, rtol=1e-12)
    np.testing.assert_allclose(one[0], obj.value(thetas[0], pts[alive], sigma ** 2) + len(gone), rtol=1e-12)


def test_removed_points_are_left_out():
    pts = scan_of("stdlib:sphere", dict(center=[0.0, 0.0, 0.0], radius=[0.5]), 20000, 0.005, 0.1, 1)
    pb = _problem("stdlib:sphere", pts)
    theta = np.array([0.0, 0.0, 0.0, 0.5])
    grid = CellGrid(pts)
    gone = np.random.default_rng(0).choice(len(pts), 5000, replace=False)
    grid.remove(gone)
    grid.remove(gone[:100])  # removing twice changes nothing
    nr = grid.near(lambda q: pb.distance(theta, q), 0.03)
    d = np.asarray(pb.distance(theta, pts))
    want = set(np.flatnonzero(d < 0.03).tolist()) - set(gone.tolist())
    assert set(nr.index.tolist()) == want
    assert nr.n_far == len(pts) - 5000 - len(want)
    assert grid.n_alive == len(pts) - 5000


def test_culled_fit_equals_full_scan_fit():
    """Above MIN_CULL_POINTS an extraction's whole-cloud passes are culled; the answer is the same.
    A single instance is fitted without the grid (it would cost more than it saves)."""
    truth = dict(center=[0.2, -0.1, 0.3], radius=[0.4])
    pts = scan_of("stdlib:sphere", truth, 60000, 0.002, 0.2, 5)
    from genfit.cloud import Cloud
    from genfit.fit.run import FitConfig, fit
    pb = _problem("stdlib:sphere", pts)
    a = fit(pb, Cloud(pts, "test", "", len(pts), 0), FitConfig(noise=0.002, instances=2))
    b = fit(pb, Cloud(pts, "test", "", len(pts), 0), FitConfig(noise=0.002, instances=2, cull=False))
    one = fit(pb, Cloud(pts, "test", "", len(pts), 0), FitConfig(noise=0.002))
    assert a.settings["grid_culling"]["cells"] > 0 and b.settings["grid_culling"] is None
    assert one.settings["grid_culling"] is None
    pa, pb_ = a.instances[0].params, b.instances[0].params
    np.testing.assert_allclose(pa["center"], truth["center"], atol=3e-4)
    np.testing.assert_allclose(pa["center"], pb_["center"], atol=1e-6)
    assert abs(pa["radius"] - pb_["radius"]) < 1e-6
    assert a.instances[0].inliers == b.instances[0].inliers
    assert abs(a.instances[0].score - b.instances[0].score) < 1e-6 * b.instances[0].score
