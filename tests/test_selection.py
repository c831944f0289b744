"""Model selection: `genfit fit a b CLOUD` fits each model and ranks them by F + (k/2) ln N."""
import json
import math

import numpy as np
import pytest

from conftest import run_cli


def _pole(tmp_path, top):
    from genfit.compiler.lower import compile_problem
    from genfit.compiler.sample import synthetic_scan
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    from genfit.writers import write_cloud
    pb = compile_problem(load_model("stdlib:cone"), ScanInfo((-1, -1, -1), (1, 1, 1)),
                         sets=dict(base=[0, 0, 0], tilt=[0.2], azimuth=[0.5], radius=[0.15], top=[top], height=[3.0]))
    pts = synthetic_scan(pb.parts(np.zeros(0)), 12000, 0.003, 0.1, np.random.default_rng(0))
    f = tmp_path / f"pole_{top}.ply"
    write_cloud(f, pts)
    return f


@pytest.mark.parametrize("top, winner", [(0.12, "stdlib:cone"), (0.15, "stdlib:cylinder")])
def test_tapering_pole_is_a_cone_straight_one_a_cylinder(tmp_path, top, winner):
    f = _pole(tmp_path, top)
    r = run_cli("fit", "stdlib:cylinder", "stdlib:cone", f, "-o", tmp_path / "out", "--no-step", "--seed", "0")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "out" / "result.json").read_text())
    rank = res["ranking"]
    assert [x["model"] for x in rank][0] == winner and len(rank) == 2
    assert res["model"]["source"] == winner
    n = res["settings"]["ranking"]["points"]
    for x in rank:
        assert x["score"] == pytest.approx(x["objective"] + 0.5 * x["parameters"] * math.log(n))
    assert {x["model"]: x["parameters"] for x in rank} == {"stdlib:cylinder": 7, "stdlib:cone": 8}
    assert rank[0]["score"] <= rank[1]["score"]
    if winner == "stdlib:cone":
        p = res["instances"][0]["params"]
        assert sorted([p["radius"], p["top"]]) == pytest.approx([0.12, 0.15], abs=3e-3), p


def test_selection_usage_errors(tmp_path):
    f = _pole(tmp_path, 0.15)
    r = run_cli("fit", "stdlib:cylinder", "stdlib:cone", f, "--instances", "2", "-o", tmp_path / "o")
    assert r.returncode == 2 and "comparing models fits one instance of each" in r.stderr
    r = run_cli("fit", "stdlib:cylinder", "stdlib:cone", f, "--set", "nope=1", "-o", tmp_path / "o")
    assert r.returncode == 2 and "none of the models has a parameter 'nope'" in r.stderr
    r = run_cli("fit", f, "-o", tmp_path / "o")
    assert r.returncode == 2 and "at least one model, then the cloud" in r.stderr
