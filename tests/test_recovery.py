"""Recovery: synthetic scans of standard models with noise and 20% outliers, fitted from the
models' own bounds (never narrowed here); parameters within stated tolerances."""
import math

import numpy as np
import pytest

from conftest import fit_points, scan_of


def _ang(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return math.degrees(math.acos(min(1.0, abs(a @ b) / np.linalg.norm(a) / np.linalg.norm(b))))


@pytest.mark.parametrize("seed", [0, 1])
def test_sphere(seed):
    truth = dict(center=[0.3, -0.2, 0.5], radius=[0.7])
    pts = scan_of("stdlib:sphere", truth, 8000, 0.005, 0.2, seed)
    res, _ = fit_points("stdlib:sphere", pts, seed=seed)
    p = res.instances[0].params
    assert np.linalg.norm(np.subtract(p["center"], truth["center"])) < 2e-3
    assert abs(p["radius"] - 0.7) < 2e-3
    se = res.instances[0].stderr["radius"]
    assert 0 < se < 1e-3 and abs(p["radius"] - 0.7) < 5 * se + 5e-4


def test_plane():
    truth = dict(tilt=[math.radians(30)], azimuth=[math.radians(60)], offset=[0.0])
    pts = scan_of("stdlib:plane", truth, 8000, 0.005, 0.2, 0)
    res, _ = fit_points("stdlib:plane", pts)
    prim = res.instances[0].parts[0]["primitive"]
    n_true = [math.sin(math.radians(30)) * math.cos(math.radians(60)),
              math.sin(math.radians(30)) * math.sin(math.radians(60)), math.cos(math.radians(30))]
    assert _ang(prim["normal"], n_true) < 0.5
    # sampled plane passes through the origin (the sampler's scan centre)
    assert abs(np.dot(prim["point"], n_true)) < 3e-3


def test_cylinder():
    truth = dict(base=[0.1, 0.2, 0.0], tilt=[math.radians(20)], azimuth=[math.radians(-40)], radius=[0.3],
                 height=[1.2])
    pts = scan_of("stdlib:cylinder", truth, 10000, 0.003, 0.2, 0)
    res, _ = fit_points("stdlib:cylinder", pts)
    prim = res.instances[0].parts[0]["primitive"]
    axis = [math.sin(math.radians(20)) * math.cos(math.radians(-40)),
            math.sin(math.radians(20)) * math.sin(math.radians(-40)), math.cos(math.radians(20))]
    assert abs(prim["radius"] - 0.3) < 3e-3
    assert _ang(prim["axis"], axis) < 1.0
    # paper 1: "a taller column always collects more points" -- the area prior (fit.objective)
    # stops an open tube from growing into empty space after stray points: the extent is the data's
    assert abs(prim["height"] - 1.2) < 0.01
    assert np.linalg.norm(np.subtract(prim["base"], truth["base"])) < 0.01


def test_cone():
    truth = dict(base=[0.1, -0.2, 0.0], tilt=[math.radians(15)], azimuth=[math.radians(70)], radius=[0.4],
                 top=[0.15], height=[1.0])
    pts = scan_of("stdlib:cone", truth, 10000, 0.003, 0.2, 0)
    res, _ = fit_points("stdlib:cone", pts)
    prim = res.instances[0].parts[0]["primitive"]
    axis = np.array([math.sin(math.radians(15)) * math.cos(math.radians(70)),
                     math.sin(math.radians(15)) * math.sin(math.radians(70)), math.cos(math.radians(15))])
    assert _ang(prim["axis"], axis) < 1.0
    # like an open tube, a frustum may run on past the data at either end: check the surface itself,
    # the radius where the true base and top circles lie, and the axis passing through their centres
    a = np.asarray(prim["axis"], float) / np.linalg.norm(prim["axis"])
    b = np.asarray(prim["base"], float)
    slope = (prim["top_radius"] - prim["radius"]) / prim["height"]
    for centre, r_true in ((np.array(truth["base"]), 0.4), (np.array(truth["base"]) + axis, 0.15)):
        s = (centre - b) @ a
        assert np.linalg.norm(centre - b - s * a) < 3e-3           # on the fitted axis
        assert abs(prim["radius"] + slope * s - r_true) < 3e-3      # the same radius there
        assert -0.02 < s < prim["height"] + 0.02                     # inside the fitted frustum


def test_torus():
    truth = dict(center=[0.2, 0.1, -0.1], tilt=[math.radians(35)], azimuth=[math.radians(-60)], major=[0.5],
                 minor=[0.12])
    pts = scan_of("stdlib:torus", truth, 10000, 0.003, 0.2, 0)
    res, _ = fit_points("stdlib:torus", pts)
    p = res.instances[0].params
    prim = res.instances[0].parts[0]["primitive"]
    axis = [math.sin(math.radians(35)) * math.cos(math.radians(-60)),
            math.sin(math.radians(35)) * math.sin(math.radians(-60)), math.cos(math.radians(35))]
    assert np.linalg.norm(np.subtract(p["center"], truth["center"])) < 3e-3
    assert abs(p["major"] - 0.5) < 2e-3 and abs(p["minor"] - 0.12) < 2e-3
    assert _ang(prim["axis"], axis) < 1.0


@pytest.mark.parametrize("seed", [0, 2])
def test_box(seed):
    truth = dict(center=[0.1, 0.2, 0.3], size=[0.8, 0.5, 0.3], yaw=[math.radians(20)], pitch=[math.radians(5)],
                 roll=[math.radians(-10)])
    pts = scan_of("stdlib:box", truth, 10000, 0.003, 0.2, seed)
    res, _ = fit_points("stdlib:box", pts, seed=seed)
    p = res.instances[0].params
    assert np.allclose(p["center"], truth["center"], atol=3e-3)
    assert np.allclose(p["size"], truth["size"], atol=3e-3)
    for k in ("yaw", "pitch", "roll"):
        assert abs(math.degrees(p[k] - truth[k][0])) < 1.0


def test_column_row_small():
    """Seed 3 of this scan used to end in the shifted-row trap (4 of 5 columns); the integer
    neighbour moves (fit.moves) get it out."""
    truth = dict(count=[5], first=[0, 0], last=[8, 0], radius=[0.3], base=[0], height=[4])
    pts = scan_of("stdlib:column_row", truth, 50000, 0.005, 0.2, 3)
    res, _ = fit_points("stdlib:column_row", pts, sets=dict(base=[0], height=[4]))
    p = res.instances[0].params
    assert p["count"] == 5
    ends = sorted([tuple(p["first"]), tuple(p["last"])])  # the row may come out reversed
    assert np.allclose(ends, [(0, 0), (8, 0)], atol=3e-3)
    assert abs(p["radius"] - 0.3) < 2e-3


def test_stairway():
    truth = dict(origin=[1, 2, 0], heading=[math.radians(30)], steps=[6], rise=[0.17], going=[0.28], width=[1.2])
    pts = scan_of("stdlib:stairway", truth, 30000, 0.005, 0.2, 2)
    res, _ = fit_points("stdlib:stairway", pts)
    p = res.instances[0].params
    assert p["steps"] == 6
    assert abs(p["rise"] - 0.17) < 3e-3 and abs(p["going"] - 0.28) < 3e-3
    assert abs(p["width"] - 1.2) < 0.01  # treads do not run on sideways into empty space
    assert np.linalg.norm(np.subtract(p["origin"], truth["origin"])) < 0.01
    dh = (math.degrees(p["heading"]) - 30 + 180) % 360 - 180
    assert abs(dh) < 1.0


def test_cube_face_not_diagonal():
    """Paper 1: one plane fitted to a sampled cube. The robust objective returns one of the six
    faces; least squares returns a plane through the middle, which is none of them."""
    from genfit.compiler.lower import compile_problem
    from genfit.compiler.sample import synthetic_scan
    from genfit.load import load_model
    pb = compile_problem(load_model("stdlib:box"), None,
                         sets=dict(center=[0, 0, 0], size=[1, 1, 1], yaw=[0], pitch=[0], roll=[0]))
    eps = 0.005
    pts = synthetic_scan(pb.parts(np.zeros(0)), 12000, eps, 0.0, np.random.default_rng(0))
    faces = [np.eye(3)[i] for i in range(3)]

    def face_error(prim):
        n = np.asarray(prim["normal"], float)
        n /= np.linalg.norm(n)
        off = abs(n @ np.asarray(prim["point"], float))
        ang = min(_ang(n, f) for f in faces)
        return ang, abs(off - 0.5)

    res, _ = fit_points("stdlib:plane", pts, noise=eps)
    ang, doff = face_error(res.instances[0].parts[0]["primitive"])
    assert ang < 1.0 and doff < 2 * eps
    res_l, _ = fit_points("stdlib:plane", pts, noise=eps, objective="lsq")
    ang_l, doff_l = face_error(res_l.instances[0].parts[0]["primitive"])
    assert doff_l > 0.3  # through the cube's interior, far from any face
