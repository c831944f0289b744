"""Grid culling (fit.grid): the culled passes find exactly the points a full scan finds, and the
culled objective equals the full-scan one to within 1e-6 relative, over random models and clouds."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import fit_points, scan_of

from genfit.compiler.lower import compile_problem
from genfit.fit.grid import CellGrid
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


@pytest.mark.parametrize("model,truth", CASES, ids=[c[0].split(":")[1] for c in CASES])
def test_culled_objective_equals_full_scan(model, truth):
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
