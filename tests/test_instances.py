"""Several instances: `--instances auto` keeps extracting while an instance explains clearly more
points than chance would (fit.run.chance_inliers), and stops with exit code 3 on pure clutter."""
import numpy as np

from conftest import fit_points, run_cli, scan_of


def test_auto_finds_two_spheres_and_stops():
    rng = np.random.default_rng(4)
    a = scan_of("stdlib:sphere", dict(center=[-1.0, 0.0, 0.0], radius=[0.5]), 6000, 0.004, 0.0, 1)
    b = scan_of("stdlib:sphere", dict(center=[1.2, 0.3, 0.1], radius=[0.3]), 4000, 0.004, 0.0, 2)
    clutter = rng.uniform([-2, -1, -1], [2, 1.5, 1], size=(2500, 3))
    pts = np.concatenate([a, b, clutter])[rng.permutation(12500)]
    from genfit.cloud import Cloud
    from genfit.compiler.lower import compile_problem
    from genfit.fit.run import FitConfig, fit
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    pb = compile_problem(load_model("stdlib:sphere"), ScanInfo.of(pts))
    res = fit(pb, Cloud(pts, "two spheres", "", len(pts), 0), FitConfig(noise=0.004, instances="auto", seed=0))
    found = sorted((round(i.params["radius"], 2), i.params["center"]) for i in res.instances)
    assert [r for r, _ in found] == [0.3, 0.5]  # both, once each, nothing spurious
    assert np.linalg.norm(np.subtract(found[0][1], [1.2, 0.3, 0.1])) < 3e-3
    assert np.linalg.norm(np.subtract(found[1][1], [-1.0, 0.0, 0.0])) < 3e-3
    stop = res.settings["auto_stop"]
    assert stop["instance"] == 2 and stop["inliers"] < 2 * stop["chance"] + 5 * np.sqrt(stop["chance"])
    assert [i.id for i in res.instances] == ["Sphere_0", "Sphere_1"]


def test_auto_on_pure_clutter_finds_nothing(tmp_path):
    from genfit.writers import write_cloud
    f = tmp_path / "clutter.ply"
    write_cloud(f, np.random.default_rng(0).uniform(-1, 1, size=(8000, 3)))
    r = run_cli("fit", "stdlib:sphere", f, "--instances", "auto", "-o", tmp_path / "out", "--no-step")
    assert r.returncode == 3, r.stderr
    assert "clutter.ply" in r.stderr and "no instance of Sphere found" in r.stderr
    assert "that points spread evenly over the scan's box would put within the same distance" in r.stderr
    assert not (tmp_path / "out" / "result.json").exists()
