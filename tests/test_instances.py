"""Several instances: `--instances auto` keeps extracting while an instance explains clearly more
points than chance would (fit.auto.chance_inliers), and stops with exit code 3 on pure clutter."""
import re

import numpy as np
import pytest

from conftest import run_cli, scan_of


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
    # the searches after the two spheres found nothing and went unpolished (GIVE_UP_RULE); the
    # spheres' own were polished
    assert set(res.settings["gave_up"]["instances"]) == {2}


def test_auto_on_pure_clutter_finds_nothing(tmp_path):
    from genfit.writers import write_cloud
    f = tmp_path / "clutter.ply"
    write_cloud(f, np.random.default_rng(0).uniform(-1, 1, size=(8000, 3)))
    r = run_cli("fit", "stdlib:sphere", f, "--instances", "auto", "-o", tmp_path / "out", "--no-step")
    assert r.returncode == 3, r.stderr
    assert "clutter.ply" in r.stderr and "no instance of Sphere found" in r.stderr
    # the candidate fails the chance rule or, once its extent is trimmed to what clutter supports
    # (fit.final), the background rule; either way the message says against what
    assert re.search(r"explains only \d+ points within [\d.]+ mm, hardly more than the \d+ that (points spread "
                     r"evenly over the scan's box would put within the same distance|the points around it would put "
                     r"there)", r.stderr), r.stderr
    assert not (tmp_path / "out" / "result.json").exists()


def test_auto_finds_two_flights_of_stairs_at_different_headings():
    """Two flights (30 and 120 deg) in 20% clutter, from the standard model's wide bounds: both
    found, once each, with their step counts. The second flight used to come out as twice as
    many half-height steps (a riser on each real one, every other tread on a real tread) and then
    a second time, whole: the halving move (fit.moves.harmonics) takes it out of that trap."""
    import math
    from genfit.cloud import Cloud
    from genfit.compiler.lower import compile_problem
    from genfit.fit.run import FitConfig, fit
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    a_truth = dict(origin=[1, 2, 0], heading=[math.radians(30)], steps=[6], rise=[0.17], going=[0.28], width=[1.2])
    b_truth = dict(origin=[5, 1, 0], heading=[math.radians(120)], steps=[8], rise=[0.15], going=[0.30], width=[1.5])
    a = scan_of("stdlib:stairway", a_truth, 10000, 0.005, 0.0, 1)
    b = scan_of("stdlib:stairway", b_truth, 12000, 0.005, 0.0, 2)
    rng = np.random.default_rng(0)
    both = np.vstack([a, b])
    clutter = rng.uniform(both.min(0) - 0.3, both.max(0) + 0.3, size=(len(both) // 5, 3))
    pts = np.vstack([both, clutter])[rng.permutation(len(both) + len(clutter))]
    pb = compile_problem(load_model("stdlib:stairway"), ScanInfo.of(pts))
    res = fit(pb, Cloud(pts, "two flights", "", len(pts), 0), FitConfig(noise=0.005, instances="auto", seed=1))
    assert len(res.instances) == 2
    found = sorted(res.instances, key=lambda i: i.params["origin"][0])
    for inst, truth in zip(found, (a_truth, b_truth)):
        p = inst.params
        assert p["steps"] == truth["steps"][0]
        assert abs(p["rise"] - truth["rise"][0]) < 3e-3 and abs(p["going"] - truth["going"][0]) < 3e-3
        dh = (math.degrees(p["heading"] - truth["heading"][0]) + 180) % 360 - 180
        assert abs(dh) < 1.0


def test_the_pool_tells_which_instance_explained_a_candidates_points():
    """Duplicates: once a sphere is taken, a candidate on it finds its points are that instance's;
    a candidate on the other sphere finds none."""
    from genfit.compiler.lower import compile_problem
    from genfit.fit.pool import Pool
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    a = scan_of("stdlib:sphere", dict(center=[-1.0, 0.0, 0.0], radius=[0.5]), 3000, 0.004, 0.0, 1)
    b = scan_of("stdlib:sphere", dict(center=[1.2, 0.3, 0.1], radius=[0.3]), 2000, 0.004, 0.0, 2)
    pts = np.concatenate([a, b])
    pb = compile_problem(load_model("stdlib:sphere"), ScanInfo.of(pts))
    pool = Pool(pts, cull=False)
    ta, tb = np.array([-1.0, 0.0, 0.0, 0.5]), np.array([1.2, 0.3, 0.1, 0.3])
    inst = pool.take_instance(pb, ta, 0.004, 0.004, 0)
    assert inst.inliers > 2900 and len(pool.points) < 2100
    k, n = pool.explained_by(pb, ta + [0.002, 0, 0, 0], 0.01)
    assert k == 0 and n > 2900
    assert pool.explained_by(pb, tb, 0.01) == (0, 0)


def test_doubtful_search_results_are_named():
    """fit.auto.doubt: a row with columns off the real ones, or one --instances auto would reject,
    is searched for again (RESTART_RULE); the real row is not."""
    from genfit.compiler.lower import compile_problem
    from genfit.fit.objective import sigma_for_noise
    from genfit.fit.pool import Pool
    from genfit.fit.auto import doubt as _doubt
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    truth = dict(count=[3], first=[-3.75, 0.0], last=[3.75, 0.0], radius=[0.4], base=[0.0], height=[8.0])
    pts = scan_of("stdlib:column_row", truth, 20000, 0.01, 0.05, 1)
    pb = compile_problem(load_model("stdlib:column_row"), ScanInfo.of(pts), sets=dict(base=[0.0], height=[8.0]))
    sigma = sigma_for_noise(0.01)

    def doubt(theta, instances="auto"):
        return _doubt(pb, {"theta": np.array(theta, float), "sigma": sigma}, pts, Pool(pts, False),
                      instances == "auto", 30)

    assert doubt([3, -3.75, 0.0, 3.75, 0.0, 0.4]) is None
    # the first column in place, the others 0.4 and 0.9 m off theirs
    assert re.match(r"its part column\[[12]\] holds \d+ of \d+ inliers", doubt([3, -3.75, 0.0, 4.6, 0.4, 0.4]))
    assert re.match(r"its part column\[\d\] holds", doubt([3, -3.75, 0.0, 4.6, 0.4, 0.4], instances=1))
    # a row standing beside the real one gathers what chance would: the search found nothing (searched
    # for again only with its sizes narrowed to instances found before, SIBLING_RULE)
    assert doubt([3, -3.75, 3.0, 3.75, 3.0, 0.4]).endswith("no more than chance would")
    # fat columns crossing a dense slab, in a scan whose box is mostly empty (as a temple's is): rings
    # of the slab's points, many more than chance would put there but no more than the slab puts
    # around them
    rng = np.random.default_rng(2)
    slab = np.column_stack([rng.uniform(-6, 6, 40000), rng.uniform(-2, 2, 40000), rng.normal(4.0, 0.01, 40000)])
    far = rng.uniform([-30, -30, 0], [30, 30, 20], size=(300, 3))
    pts = np.concatenate([pts, slab, far])
    assert doubt([3, -3.75, 0.0, 3.75, 0.0, 1.2]).endswith("would be rejected")


def test_sibling_bounds_narrow_the_sizes_only():
    """fit.auto.sibling_bounds (SIBLING_RULE): a search again after instances were found ranges the
    model's sizes over 1/1.25 .. 1.25x theirs, within the bounds; positions, counts, angles and
    lengths declared from the scan keep their ranges."""
    from genfit.compiler.lower import compile_problem
    from genfit.fit.auto import sibling_bounds
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    scan = ScanInfo((-15, -10, 0), (15, 10, 9))
    row = compile_problem(load_model("stdlib:column_row"), scan, sets=dict(base=[0.0], height=[8.0]))
    lo, hi = row.spec.bounds()
    assert sibling_bounds(row, []) is None
    nlo, nhi, named = sibling_bounds(row, [np.array([11, -12.5, -7.5, 12.5, -7.5, 0.4]),
                                           np.array([3, -12.5, -3.75, -12.5, 3.75, 0.36])])
    assert named == {"radius": [pytest.approx(0.36 / 1.25), pytest.approx(0.5)]}
    i = row.spec.names().index("radius")
    assert (nlo[i], nhi[i]) == (pytest.approx(0.288), pytest.approx(0.5))
    keep = np.arange(len(lo)) != i
    assert np.array_equal(nlo[keep], lo[keep]) and np.array_equal(nhi[keep], hi[keep])
    # within the user's own bounds; nothing to narrow once the band covers them
    tight = compile_problem(load_model("stdlib:column_row"), scan, sets=dict(base=[0.0], height=[8.0]),
                            bounds={"radius": ([0.38], [0.45])})
    assert sibling_bounds(tight, [np.array([11, -12.5, -7.5, 12.5, -7.5, 0.4])]) is None
    _, nhi, named = sibling_bounds(tight, [np.array([11, -12.5, -7.5, 12.5, -7.5, 0.34])])
    assert named == {"radius": [pytest.approx(0.38), pytest.approx(0.425)]}
    # a sphere's radius is declared from the scan: no size to narrow
    sph = compile_problem(load_model("stdlib:sphere"), scan)
    assert sph.spec.sizes() == [] and sibling_bounds(sph, [np.array([0.0, 0.0, 1.0, 0.5])]) is None
    stairs = compile_problem(load_model("stdlib:stairway"), scan)
    assert [stairs.spec.names()[k] for k in stairs.spec.sizes()] == ["rise", "going", "width"]


def test_a_size_at_the_end_of_its_range_is_a_warning():
    """fit.at_bounds: a column row whose radius ended at the model's 2 m (a scan in millimetres
    read as metres) is named with the range and the two likely causes; a radius inside its range,
    a centre (it places the object) and the integer count say nothing."""
    from genfit.compiler.lower import compile_problem
    from genfit.fit.at_bounds import at_bounds
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    from genfit.result import Instance
    pb = compile_problem(load_model("stdlib:column_row"), ScanInfo((-20, -10, 0), (20, 10, 8)),
                         sets=dict(base=[0.0], height=[8.0]))
    def inst(radius, first=(-20.0, -10.0), count=40):
        return Instance("ColumnRow_0", dict(count=count, first=list(first), last=[20.0, -7.5], radius=radius,
                                            base=0.0, height=8.0), {}, 0.0, 100, 0.01, [])
    assert at_bounds(pb.spec, [inst(0.4)]) == []
    (w,) = at_bounds(pb.spec, [inst(2.0)])
    assert w.startswith("ColumnRow_0: radius = 2 m is at the upper end of its range 0.05 .. 2 m")
    assert "--bound radius=LO..HI" in w and "not in metres" in w
    (w,) = at_bounds(pb.spec, [inst(0.05)])
    assert "lower end" in w


def test_vector_sizes_and_scan_sized_ranges_are_checked_too():
    """A box whose size came out at its 1 cm floor in one edge (a slab: an RGB-D box corner) and
    a sphere at its radius's floor are warned of, although their ranges read scan.diag; the
    centres (scan.box) are not."""
    from genfit.compiler.lower import compile_problem
    from genfit.fit.at_bounds import at_bounds
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    from genfit.result import Instance
    scan = ScanInfo((-1, -1, -1), (1, 1, 1))
    box = compile_problem(load_model("stdlib:box"), scan)
    def inst(size, center=(-1.0, 0.0, 0.0)):
        return Instance("Box_0", dict(center=list(center), size=list(size), yaw=0.0, pitch=0.0, roll=0.0),
                        {}, 0.0, 100, 0.01, [])
    assert at_bounds(box.spec, [inst([0.4, 0.3, 0.2])]) == []  # a centre on the scan's edge says nothing
    (w,) = at_bounds(box.spec, [inst([0.4, 0.3, 0.01])])
    assert w.startswith("Box_0: size[2] = 0.01 m is at the lower end of its range 0.01 ..")
    sphere = compile_problem(load_model("stdlib:sphere"), scan, bounds={"radius": (0.1, 1.0)})
    (w,) = at_bounds(sphere.spec, [Instance("Sphere_0", dict(center=[0.0, 0.0, 0.0], radius=0.1), {}, 0.0, 9, 0.01, [])])
    assert "radius = 0.1 m is at the lower end of its range 0.1 .. 1 m" in w


def test_finding_nothing_is_exit_3_with_nothing_written(tmp_path):
    """A cloud of 10 points holds no instance of 30 inliers: exit 3 and a message that says so,
    not exit 0 with '0 instance(s)' and an empty model.step."""
    from genfit.writers import write_cloud
    write_cloud(tmp_path / "ten.ply", np.random.default_rng(0).uniform(-1, 1, (10, 3)))
    r = run_cli("fit", "stdlib:sphere", tmp_path / "ten.ply", "-o", tmp_path / "o")
    assert r.returncode == 3, r.stderr
    assert "no instance of Sphere found: 10 points, fewer than the 30 an instance needs" in r.stderr
    assert not (tmp_path / "o" / "result.json").exists() and not (tmp_path / "o" / "model.step").exists()
