"""Clouds: every format read; every broken file a one-line error naming the file, exit code 1;
result.json and model.step written atomically and read back."""
import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from genfit.cloud import read_cloud
from genfit.diagnostics import InputError

from conftest import run_cli


@pytest.fixture
def good_ply(tmp_path):
    from genfit.writers import write_cloud
    pts = np.random.default_rng(0).normal(size=(500, 3))
    write_cloud(tmp_path / "ok.ply", pts)
    return tmp_path / "ok.ply", pts


def test_ply_round_trip(good_ply):
    path, pts = good_ply
    c = read_cloud(str(path))
    np.testing.assert_array_equal(c.points, pts)
    assert len(c.sha256) == 64


def test_non_finite_rows_are_dropped_and_counted(tmp_path):
    """read_cloud tests a sum of every value first: NaN, or +inf beside -inf (a NaN sum), sends it
    to the row by row test; a sum that overflows with every value finite keeps every point."""
    import hashlib
    from genfit.writers import write_cloud
    pts = np.random.default_rng(0).normal(size=(100, 3))
    bad = pts.copy()
    bad[5, 0], bad[7, 1], bad[9, 2] = np.nan, np.inf, -np.inf
    huge = pts.copy()
    huge[:, 0] = 1e308  # finite, their sum is not
    for name, cloud, kept in (("bad.ply", bad, np.setdiff1d(np.arange(100), [5, 7, 9])), ("huge.ply", huge, np.arange(100))):
        write_cloud(tmp_path / name, cloud)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # numpy's overflow or invalid-value warning would reach the terminal
            c = read_cloud(str(tmp_path / name))
        np.testing.assert_array_equal(c.points, cloud[kept])
        assert (c.n_read, c.n_dropped) == (100, 100 - len(kept))
        assert c.sha256 == hashlib.sha256((tmp_path / name).read_bytes()).hexdigest()


def _broken(tmp_path, good_ply):
    path, _ = good_ply
    data = path.read_bytes()
    header_end = data.index(b"end_header\n") + len(b"end_header\n")
    files = {
        "truncated.ply": data[: header_end + 100],
        "header_lies.ply": data.replace(b"element vertex 500", b"element vertex 900"),
        "empty.ply": b"",
        "garbage.ply": np.random.default_rng(1).bytes(3000),
        "nan.xyz": b"nan nan nan\nnan nan nan\n",
        "words.xyz": b"1 2 3\nfoo bar baz\n",
    }
    for name, blob in files.items():
        (tmp_path / name).write_bytes(blob)
    (tmp_path / "folder.ply").mkdir(exist_ok=True)
    return list(files) + ["folder.ply", "missing.ply"]


def test_broken_clouds_are_clear_errors(tmp_path, good_ply):
    for name in _broken(tmp_path, good_ply):
        with pytest.raises(InputError) as ei:
            read_cloud(str(tmp_path / name))
        msg = ei.value.render()
        assert name in msg and "\n" not in msg.strip(), msg


def test_broken_cloud_cli_exit_1_nothing_written(tmp_path, good_ply):
    _broken(tmp_path, good_ply)
    for name in ("truncated.ply", "nan.xyz", "folder.ply", "missing.ply"):
        r = run_cli("fit", "stdlib:sphere", tmp_path / name, "-o", tmp_path / f"out_{name}")
        assert r.returncode == 1, (name, r.stderr)
        assert "Traceback" not in r.stderr and name in r.stderr
        assert not (tmp_path / f"out_{name}" / "result.json").exists()


def test_usage_errors_exit_2(tmp_path, good_ply):
    path, _ = good_ply
    r = run_cli("fit", "stdlib:sphere", path, "-o", tmp_path / "o", "--set", "radiu=1")
    assert r.returncode == 2 and "no parameter 'radiu'" in r.stderr and "did you mean 'radius'" in r.stderr
    r = run_cli("fit", "stdlib:sphere", path, "-o", tmp_path / "o", "--set", "radius=30deg")
    assert r.returncode == 2 and "unit mismatch" in r.stderr
    r = run_cli("fit", "stdlib:sphere", path, "-o", tmp_path / "o", "--bound", "radius=2..1")
    assert r.returncode == 2 and "reversed" in r.stderr
    r = run_cli("fit", "stdlib:sphere", path, "-o", tmp_path / "o", "--seed", "-3")
    assert r.returncode == 2 and "--seed: error: must be a non-negative integer" in r.stderr
    r = run_cli("fit", "stdlib:sphere", path, "-o", tmp_path / "o", "--formats", "dxf")
    assert r.returncode == 2 and "--formats: error: unknown format 'dxf'" in r.stderr
    r = run_cli("fit", "stdlib:sphere", path, "-o", tmp_path / "o", "--noise", "5")  # 5 mm meant; ~8 m diagonal
    assert r.returncode == 2 and "--noise: error: 5 m is more than a tenth of the cloud's extent" in r.stderr
    assert "5mm" in r.stderr
    assert not (tmp_path / "o").exists()


def test_unwritable_output_is_refused_before_the_fit(tmp_path, good_ply):
    """-o is tried before the cloud is read (a fit's work is not thrown away at the end), and a
    write the file system refuses names the file the user asked for, not a temporary one."""
    from genfit.result import write_atomic
    path, _ = good_ply
    (tmp_path / "afile").write_text("x")
    for out, msg in ((tmp_path / "afile", "exists and is not a folder"),
                     (tmp_path / "afile" / "sub", f"cannot be made: {tmp_path / 'afile'} is not a folder"),
                     ("/proc/genfit_out", "cannot write in /proc")):
        r = run_cli("fit", "stdlib:sphere", path, "-o", out)
        assert r.returncode == 2 and f"-o {out}: error: {msg}" in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert "fitting" not in r.stderr and "points)" not in r.stdout  # refused before the fit
    with pytest.raises(InputError, match="cannot write") as e:
        write_atomic(Path("/proc/genfit_x/result.json"), b"{}")
    assert e.value.file == "/proc/genfit_x/result.json"
    r = run_cli("sample", "stdlib:sphere", "--set", "center=0,0,0", "--set", "radius=1", "-n", "100",
                "-o", "/proc/genfit.ply")
    assert r.returncode == 1 and "/proc/genfit.ply: error: cannot write" in r.stderr and "Traceback" not in r.stderr


def test_command_line_parse(tmp_path):
    """argparse's two stages: options between positionals, a value starting with '-' taken as a
    value, the command list without arguments, unknown commands and options exit 2."""
    r = run_cli()
    assert r.returncode == 0 and "commands:" in r.stdout and "fit " in r.stdout and "regularize" in r.stdout
    r = run_cli("frobnicate")
    assert r.returncode == 2 and "invalid choice: 'frobnicate'" in r.stderr
    out = tmp_path / "s.ply"
    r = run_cli("sample", "--set", "center=0,0,0", "stdlib:sphere", "--set", "radius=1", "-n", "500", "-o", out)
    assert r.returncode == 0 and out.exists(), r.stderr
    r = run_cli("sample", "stdlib:sphere", "--set", "center=0,0,0", "--set", "radius=1", "--noise", "-0.1", "-o", out)
    assert r.returncode == 2 and "--noise" in r.stderr and "must be >= 0" in r.stderr
    r = run_cli("sample", "stdlib:sphere", "--bogus", "-o", out)
    assert r.returncode == 2 and "unrecognized arguments: --bogus" in r.stderr
    r = run_cli("check", "--help")
    assert r.returncode == 0 and "MODEL" in r.stdout and "Traceback" not in r.stderr


def test_pcd_and_laz_readers(shared_data):
    c = read_cloud(str(shared_data / "pcl_table_mug" / "table_scene_mug_stereo_textured.pcd"))
    assert c.n_read == 307200 and len(c.points) == 209280 and c.n_dropped == 307200 - 209280
    c = read_cloud(str(shared_data / "pcl_table_mug" / "table_scene_mug_stereo_textured.pcd"),
                   roi=(-10, -10, 0, 10, 10, 1.5))
    assert len(c.points) == 139897  # PCL's tutorial: "PointCloud after filtering has: 139897 data points."
    c = read_cloud(str(shared_data / "pcl_sac_plane" / "sac_plane_test.pcd"))
    assert len(c.points) == 3283
    c = read_cloud(str(shared_data / "laspy_plane_laz" / "plane.laz"))
    assert len(c.points) == 28185 and c.points[:, 0].min() > 1e5  # georeferenced magnitudes kept


def test_cli_fit_writes_result_and_step(tmp_path):
    r = run_cli("sample", "stdlib:sphere", "--set", "center=1,2,3", "--set", "radius=50cm", "-n", "3000",
                "--noise", "0.002", "--outliers", "0.1", "--seed", "0", "-o", tmp_path / "s.ply")
    assert r.returncode == 0, r.stderr
    r = run_cli("fit", "stdlib:sphere", tmp_path / "s.ply", "-o", tmp_path / "out", "--seed", "0")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "out" / "result.json").read_text())
    for key in ("genfit", "model", "cloud", "objective", "instances", "timing"):
        assert key in res
    assert res["objective"]["area_prior"]["rho"] > 0 and "rho" in res["objective"]["formula"]
    inst = res["instances"][0]
    assert set(inst) >= {"id", "params", "stderr", "score", "inliers", "rms", "parts"}
    assert abs(inst["params"]["radius"] - 0.5) < 3e-3
    prim = inst["parts"][0]["primitive"]
    assert prim["type"] == "sphere" and np.allclose(prim["center"], [1, 2, 3], atol=3e-3)
    step = (tmp_path / "out" / "model.step").read_text()
    assert "PRODUCT('Sphere_0/sphere'" in step
    assert not list((tmp_path / "out").glob("*.tmp"))


def test_georeferenced_cloud_is_recentred(tmp_path):
    """A sphere at UTM magnitudes: fitted about the cloud's centre, reported in the file's frame."""
    c = [500123.25, 5000456.5, 250.75]
    r = run_cli("sample", "stdlib:sphere", "--set", "center=" + ",".join(map(str, c)), "--set", "radius=50cm",
                "-n", "3000", "--noise", "0.002", "--outliers", "0.1", "--seed", "0", "-o", tmp_path / "s.ply")
    assert r.returncode == 0, r.stderr
    r = run_cli("fit", "stdlib:sphere", tmp_path / "s.ply", "-o", tmp_path / "out", "--seed", "0", "--no-step")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "out" / "result.json").read_text())
    assert res["cloud"]["offset"] == [500123.0, 5000457.0, 251.0]
    inst = res["instances"][0]
    assert np.allclose(inst["params"]["center"], c, atol=2e-3, rtol=0)
    assert np.allclose(inst["parts"][0]["primitive"]["center"], c, atol=2e-3, rtol=0)
    assert abs(inst["params"]["radius"] - 0.5) < 2e-3 and inst["rms"] < 0.004


def test_step_read_back_names(tmp_path):
    """STEP written from a result is read back by OCP's reader with the part paths as names."""
    from genfit.export.step import write_step
    from genfit.result import FitResult, Instance
    parts = [{"label": f"ColumnRow_0/column[{i}]", "class": "Column",
              "primitive": {"type": "cylinder", "base": [i * 2.0, 0, 0], "axis": [0, 0, 1], "radius": 0.3,
                            "height": 4.0, "caps": False}} for i in range(3)]
    res = FitResult({"name": "ColumnRow"}, {}, {}, [Instance("ColumnRow_0", {}, {}, 0, 0, 0, parts)], {})
    write_step(res, tmp_path / "m.step")
    from build123d import import_step
    shape = import_step(str(tmp_path / "m.step"))
    names = set()

    def walk(s):
        names.add(s.label)
        for c in getattr(s, "children", ()):
            walk(c)
    walk(shape)
    # build123d's reader maps '/', '[' and ']' to '_' (FIELD_NOTES); the raw text keeps them
    assert {"ColumnRow_0_column_0_", "ColumnRow_0_column_1_", "ColumnRow_0_column_2_"} <= {
        re.sub(r"[^A-Za-z0-9_-]", "_", n) for n in names}
    text = (tmp_path / "m.step").read_text()
    assert all(f"PRODUCT('ColumnRow_0/column[{i}]'" in text for i in range(3))


def test_empty_roi_names_the_cloud_extent(good_ply):
    path, _ = good_ply
    with pytest.raises(InputError, match=r"no points inside --roi 100,100,100,101,101,101 \(the cloud spans ") as ei:
        read_cloud(str(path), roi=(100, 100, 100, 101, 101, 101))
    assert "ok.ply" in ei.value.render()


def test_exclude_pipeline_finds_the_mug(tmp_path, shared_data):
    """PCL's tutorial pipeline: the table plane first (3 cm inliers), then the cylinder among the
    points it does not explain: the mug, r ~ 0.040 m, axis along the table normal."""
    f = shared_data / "pcl_table_mug" / "table_scene_mug_stereo_textured.pcd"
    roi = "--roi=-10,-10,0,10,10,1.5"
    r = run_cli("fit", "stdlib:plane", f, roi, "--noise", "0.01", "-o", tmp_path / "table", "--no-step")
    assert r.returncode == 0, r.stderr
    r = run_cli("fit", "stdlib:cylinder", f, roi, "--bound", "radius=0.01..0.1", "--bound", "height=0.05..0.2",
                "--exclude", tmp_path / "table" / "result.json", "-o", tmp_path / "mug", "--no-step")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "mug" / "result.json").read_text())
    ex = res["settings"]["exclude"][0]
    assert ex["points_removed"] > 120000 and abs(ex["threshold"] - 0.03) < 1e-3
    c = res["instances"][0]["parts"][0]["primitive"]
    a = np.asarray(c["axis"]) / np.linalg.norm(c["axis"])
    table = np.array([-0.0161854, 0.837724, 0.545855])
    table /= np.linalg.norm(table)
    assert abs(c["radius"] - 0.040) < 0.003
    assert np.degrees(np.arccos(min(1.0, abs(a @ table)))) < 15


def test_single_command_finds_the_mug_not_a_roller_on_the_table(tmp_path, shared_data):
    """The spine's figure: one command, no pipeline. The best cylinder is first a roller lying
    on the table; it is recognised as a piece of the table plane (fit.degenerate), the table is
    taken out and the search finds the mug."""
    f = shared_data / "pcl_table_mug" / "table_scene_mug_stereo_textured.pcd"
    r = run_cli("fit", "stdlib:cylinder", f, "--roi=-10,-10,0,10,10,1.5", "--bound", "radius=0.01..0.1",
                "--bound", "height=0.05..0.2", "-o", tmp_path / "mug", "--no-step", "--seed", "0")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "mug" / "result.json").read_text())
    c = res["instances"][0]["parts"][0]["primitive"]
    a = np.asarray(c["axis"]) / np.linalg.norm(c["axis"])
    table = np.array([-0.0161854, 0.837724, 0.545855])
    table /= np.linalg.norm(table)
    assert abs(c["radius"] - 0.040) <= 0.003
    assert np.degrees(np.arccos(min(1.0, abs(a @ table)))) <= 15
    planes = res["settings"]["planes_taken_out"]["planes"]
    assert len(planes) >= 1 and planes[0]["points_removed"] > 110000
    assert np.degrees(np.arccos(min(1.0, abs(np.asarray(planes[0]["normal"]) @ table)))) < 2


def test_exclude_bad_result_is_a_clear_error(tmp_path, good_ply):
    good_ply = good_ply[0]
    bad = tmp_path / "r.json"
    bad.write_text("{ not json")
    for path in (bad, tmp_path / "missing.json"):
        r = run_cli("fit", "stdlib:sphere", good_ply, "--exclude", path, "-o", tmp_path / "o")
        assert r.returncode == 1 and str(path) in r.stderr and "Traceback" not in r.stderr
        assert not (tmp_path / "o" / "result.json").exists()


def test_kernel_cache_and_no_cache(tmp_path, good_ply, monkeypatch):
    """The CLI's --no-cache and $GENFIT_CACHE_DIR, on the XLA cache: the native kernels' cache
    and GENFIT_NO_CACHE are tests/test_native.py's (compiling them into an empty cache twice
    took ~35 s of this test)."""
    env_dir = tmp_path / "cache"
    monkeypatch.setenv("GENFIT_CACHE_DIR", str(env_dir))
    monkeypatch.setenv("GENFIT_NATIVE", "0")
    r = run_cli("--no-cache", "fit", "stdlib:sphere", good_ply[0], "-o", tmp_path / "a", "--no-step")
    assert r.returncode == 0, r.stderr
    assert not env_dir.exists() or not any(env_dir.iterdir())
    r = run_cli("fit", "stdlib:sphere", good_ply[0], "-o", tmp_path / "b", "--no-step")
    assert r.returncode == 0, r.stderr
    assert any(env_dir.iterdir())  # compiled kernels kept for the next run
    a = json.loads((tmp_path / "a" / "result.json").read_text())["instances"][0]["params"]
    b = json.loads((tmp_path / "b" / "result.json").read_text())["instances"][0]["params"]
    assert a == b


def test_cloud_in_millimetres_is_fitted_in_metres(tmp_path):
    """--cloud-unit mm: the cloud is scaled to metres on reading, so the model's metre ranges
    hold; result.json says the unit; the deviation cloud lies on the scan in its own unit (and
    `genfit export` reads the scan again with it); a unit that is no length is exit 2."""
    from plyfile import PlyData
    from conftest import scan_of
    from genfit.inputs import length_unit
    from genfit.writers import write_cloud
    assert [length_unit(u, "--cloud-unit") for u in ("m", "mm", "cm", "in", "ft", "2.54cm")] == \
        pytest.approx([1.0, 1e-3, 1e-2, 0.0254, 0.3048, 0.0254])
    pts = scan_of("stdlib:sphere", dict(center=[0.2, -0.1, 0.3], radius=[0.5]), 3000, 0.002, 0.0, 1)
    write_cloud(tmp_path / "mm.ply", pts * 1000)
    r = run_cli("fit", "stdlib:sphere", tmp_path / "mm.ply", "--cloud-unit", "mm", "--noise", "2mm",
                "-o", tmp_path / "o", "--formats", "deviation", "--seed", "0")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "o" / "result.json").read_text())
    inst = res["instances"][0]
    assert res["cloud"]["unit_m"] == 0.001 and "warnings" not in res["status"]
    assert abs(inst["params"]["radius"] - 0.5) < 2e-3
    np.testing.assert_allclose(inst["params"]["center"], [0.2, -0.1, 0.3], atol=2e-3)
    v = PlyData.read(str(tmp_path / "o" / "deviation.ply"))["vertex"]
    np.testing.assert_allclose(np.c_[v["x"], v["y"], v["z"]], pts * 1000, atol=1e-6)  # on the scan, in mm
    assert np.median(np.abs(v["deviation"])) < 5e-3                                     # metres
    r = run_cli("export", tmp_path / "o" / "result.json", "--to", "deviation", "-o", tmp_path / "e")
    assert r.returncode == 0, r.stderr
    again = json.loads((tmp_path / "e" / "deviation.json").read_text())
    assert again == json.loads((tmp_path / "o" / "deviation.json").read_text())
    r = run_cli("fit", "stdlib:sphere", tmp_path / "mm.ply", "--cloud-unit", "3deg", "-o", tmp_path / "x")
    assert r.returncode == 2 and "--cloud-unit: error: '3deg' is not a positive length" in r.stderr
    # the same scan, the millimetre fit excluded, read without the unit: its parts are metres
    r = run_cli("fit", "stdlib:sphere", tmp_path / "mm.ply", "--exclude", tmp_path / "o" / "result.json",
                "-o", tmp_path / "x")
    assert r.returncode == 1 and "read in units of 0.001 m; this fit reads it in units of 1 m" in r.stderr
    assert "same --cloud-unit" in r.stderr and not (tmp_path / "x").exists()


@pytest.mark.parametrize("args,code,message", [
    (["--noise", "1e-300"], 2, "--noise: error: 1e-300 m is less than 1e-07 of the cloud's extent"),
    (["--bound", "offset=0,0..1,1"], 2, "'offset' is a length: give 1 value at each end of the range, not 2"),
    (["--cloud-unit", "1e308km"], 1, "the coordinates times the unit"),
    (["-o", ""], 2, "argument -o: an empty path"),
])
def test_odd_option_values_are_clear_errors(tmp_path, args, code, message):
    """Hardening rows 6 and 18: each had been an internal error (exit 4) or, for -o '', a fit
    written into the current folder."""
    from genfit.writers import write_cloud
    rng = np.random.default_rng(0)
    write_cloud(tmp_path / "p.ply", np.c_[rng.uniform(-1, 1, (2000, 2)), rng.normal(0, 0.01, 2000)])
    out = ["-o", str(tmp_path / "o")] if "-o" not in args else []
    r = run_cli("fit", "stdlib:plane", tmp_path / "p.ply", *out, *args, cwd=tmp_path)
    assert r.returncode == code and message in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr
    assert not (tmp_path / "o").exists() and not (tmp_path / "result.json").exists()


@pytest.mark.parametrize("points,message", [
    (np.array([[1.0, 2.0, 3.0]]), "only 1 point: no surface to fit"),
    (np.tile([[1.0, 2.0, 3.0]], (500, 1)), "all 500 points lie at one place"),
    (np.c_[np.linspace(0, 1, 500), np.zeros(500), np.zeros(500)], "the 500 points lie along one line"),
])
def test_degenerate_clouds_are_errors_about_the_cloud(tmp_path, points, message):
    """Hardening row 17: one point or identical points had blamed the model ('empty bounds for
    offset'); a line of points had fitted a plane with exit 0."""
    from genfit.writers import write_cloud
    write_cloud(tmp_path / "c.ply", points)
    r = run_cli("fit", "stdlib:plane", tmp_path / "c.ply", "-o", tmp_path / "o")
    assert r.returncode == 1 and message in r.stderr and "c.ply" in r.stderr, r.stderr
    assert "stdlib:plane" not in r.stderr and not (tmp_path / "o").exists()
