"""fit.hypotheses: regions drawn from the data (two points with normals) find an object of 1-2%
of the scan that the parameter box's search misses, and the self-check keeps a sphere wedged
between other surfaces or a wall seen as a huge sphere from winning silently."""
from __future__ import annotations

import json

import numpy as np

from conftest import run_cli
from examples import load_example


def _sweep(tmp_path, seed, beams=16, noise=0.01):
    from genfit.writers import write_cloud
    lidar = load_example("lidar")
    rng = np.random.default_rng(seed)
    truth = lidar.scene(rng, beams)
    pts, owner, _ = lidar.sweep(truth, rng, beams, noise)
    write_cloud(tmp_path / "sweep.ply", pts)
    return truth["objects"][0], int((owner == 0).sum()), len(pts)


def test_sphere_target_in_a_lidar_sweep_of_a_room(tmp_path):
    """The issue's case: a 16-beam sweep of a room (walls, floor, two boxes, a pipe) with a sphere
    target of ~1% of the points. `--bound radius=0.1..1.0` had returned r = 0.89 m, 7 m away,
    exit 0; the noise read 0.2 mm on 1 cm and plane take-outs removed most of the room."""
    sph, n_target, n = _sweep(tmp_path, 1)
    assert n_target < 0.02 * n
    r = run_cli("fit", "stdlib:sphere", tmp_path / "sweep.ply", "--bound", "radius=0.1..1.0", "-o", tmp_path / "o",
                "--no-step", "--seed", "0")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "o" / "result.json").read_text())
    inst = res["instances"][0]
    assert np.linalg.norm(np.asarray(inst["params"]["center"]) - sph["center"]) < 0.01
    assert abs(inst["params"]["radius"] - sph["radius"]) < 0.01
    assert 0.006 < res["objective"]["noise"] < 0.015
    assert "planes_taken_out" not in res["settings"]
    assert res["settings"]["sources"]["instances"][0]["source"].startswith("data: sphere")
    assert not res["status"].get("warnings")


def test_regions_are_curved_and_stand_out():
    """With the model's own wide radius range (1 mm .. the scan's diagonal) the best-supported
    two-point spheres are walls seen as spheres of metres and spheres wedged across surfaces;
    the regions kept are curved, stand out of their background, and hold the target."""
    from genfit.compiler.lower import compile_problem
    from genfit.fit.hypotheses import regions
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    lidar = load_example("lidar")
    hits = 0
    for seed in range(3):
        rng = np.random.default_rng(seed)
        truth = lidar.scene(rng, 64)
        pts, owner, _ = lidar.sweep(truth, rng, 64, 0.012)
        pb = compile_problem(load_model("stdlib:sphere"), ScanInfo.of(pts))
        found = regions(pb, pts, 0.01, np.random.default_rng(seed))
        hits += any(np.mean(owner[reg.inliers] == 0) > 0.8 for reg in found)
    assert hits >= 2
