"""The whole-colonnade model `stdlib:temple` (four column_row parts and a platform) and the
synthetic temple of examples/temple."""
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import fit_points

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples" / "temple"))
from generate import TRUTH, temple_points  # noqa: E402

ORDER = ["center", "heading", "length", "width", "long", "short", "radius", "base", "height", "margin", "plinth"]


def _theta(values: dict) -> np.ndarray:
    return np.concatenate([np.atleast_1d(np.asarray(values[k], float)) for k in ORDER])


def _problem(pts):
    from genfit.compiler.lower import compile_problem
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    return compile_problem(load_model("stdlib:temple"), ScanInfo.of(pts))


def test_temple_parts_and_labels():
    pts = temple_points(2000, seed=3)
    parts = _problem(pts).parts(_theta(TRUTH))
    labels = [p["label"] for p in parts]
    columns = [p for p in parts if p["class"] == "Column"]
    assert len(columns) == 28
    assert labels[:2] == ["north/column[0]", "north/column[1]"] and "west/column[2]" in labels
    assert labels[-1] == "platform" and parts[-1]["class"] == "Platform"
    xy = sorted((round(float(p["primitive"]["base"][0]), 6), round(float(p["primitive"]["base"][1]), 6))
                for p in columns)
    assert len(set(xy)) == 28  # corners are not doubled by the short rows
    assert (12.5, 3.75) in xy and (-12.5, -7.5) in xy


def test_composed_rows_distance_is_the_exact_minimum():
    """The rows of a composed model are evaluated by nearest-instance lookup (compiler arrays);
    it must equal the minimum over every part, also where the integer counts mask parts."""
    rng = np.random.default_rng(0)
    pts = temple_points(3000, seed=1)
    pb = _problem(pts)
    q = rng.uniform([-17, -11, -1], [17, 11, 12], size=(4000, 3))
    for long, short in ((11, 5), (7, 4), (30, 16)):
        th = _theta({**TRUTH, "long": long, "short": short, "radius": 0.2})
        fast = np.asarray(pb.sqdistance(th, q))
        exact = np.min(np.asarray(pb.part_sqdistance(th, q)), axis=0)
        assert np.allclose(fast, exact, rtol=1e-9, atol=1e-12)


def test_temple_recovers_the_colonnade():
    """Counts and plan from the model's own bounds, with the vertical structure (base, height,
    plinth, margins) and the heading given: one search over the temple's parameters on the scan
    (the composed search switched off) finds all 28 columns."""
    pts = temple_points(40000, seed=2)
    sets = {k: np.atleast_1d(np.asarray(TRUTH[k], float)).tolist() for k in ("heading", "base", "height", "margin", "plinth")}
    res, _ = fit_points("stdlib:temple", pts, sets=sets, noise=0.01, seed=0, extra={"compose": False})
    assert res.objective["history"][0]["stage"] != "composed"
    p = res.instances[0].params
    assert (p["long"], p["short"]) == (11, 5)
    assert abs(p["length"] - 25) < 0.01 and abs(p["width"] - 15) < 0.01
    assert abs(p["radius"] - 0.4) < 3e-3
    assert np.linalg.norm(p["center"]) < 5e-3


def test_temple_components_pass_fixed_values_along():
    """The temple's component is ColumnRow, called by its four rows; a value the user set on the
    temple (base) reaches the component only through an argument that passes it unchanged."""
    pts = temple_points(2000, seed=3)
    from genfit.compiler.lower import compile_problem
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    pb = compile_problem(load_model("stdlib:temple"), ScanInfo.of(pts), sets={"base": [1.5], "radius": [0.4]})
    (comp,) = pb.meta["components"]()
    assert comp.name == "ColumnRow" and set(comp.parts) == {"north", "south", "east", "west"}
    assert comp.sets == {"base": [1.5], "radius": [0.4]}  # height is free on the temple: ColumnRow's own default
    assert comp.problem.spec.names() == ["count", "first[0]", "first[1]", "last[0]", "last[1]"]
    from genfit.compiler.components import _passed
    assert _passed(load_model("stdlib:temple"), _problem(pts).spec, [s for s in load_model("stdlib:temple").main.body
                                                                     if getattr(s, "name", "") == "north"]) == {}
    row = compile_problem(load_model("stdlib:column_row"), ScanInfo.of(pts))
    assert row.meta["components"]() == []


def test_origin_match_is_zero_on_the_truth_and_counts_missing_columns():
    """fit.compose's step 2 objective: the temple's column feet against the 28 true ones (xy)."""
    from genfit.fit.compose import _Match
    from genfit.fit.moves import IntegerMoves
    pts = temple_points(2000, seed=3)
    pb = _problem(pts)
    lo, hi = pb.spec.bounds()
    moves = IntegerMoves(pb, lo, hi, pb.spec.integrality())
    family = np.array([lab != "platform" for lab in pb.part_labels])
    t, act = moves.origins(_theta(TRUTH)[None])
    feet = t[0][act[0] & family]
    assert len(feet) == 28
    m = _Match(moves, family, feet, np.array([True, True, False]), None)
    short4 = _theta({**TRUTH, "short": 4})  # 2 columns on each short row where there are 3, both off
    v = m.values(np.stack([_theta(TRUTH), short4]), s2=0.05 ** 2)
    assert v[0] < 1e-9
    assert abs(v[1] - 10) < 1e-6  # 4 columns off the targets, 6 targets without a column


def test_temple_from_its_rows_with_base_and_height_given():
    """fit.compose: with only what column_row needs given (base, height), the temple is found
    through its rows: counts, plan, radius and the platform."""
    pts = temple_points(40000, seed=4)
    sets = {"base": [1.5], "height": [8.0]}
    res, _ = fit_points("stdlib:temple", pts, sets=sets, noise=0.01, seed=0)
    p = res.instances[0].params
    assert (p["long"], p["short"]) == (11, 5)
    assert abs(p["length"] - 25) < 0.01 and abs(p["width"] - 15) < 0.01 and abs(p["heading"]) < 1e-3
    assert abs(p["radius"] - 0.4) < 3e-3 and np.linalg.norm(p["center"]) < 5e-3
    assert abs(p["plinth"] - 1.5) < 0.01 and np.allclose(p["margin"], [2.5, 1.5], atol=0.01)
    assert res.objective["history"][0]["stage"] == "composed"


def test_composed_search_falls_back_when_the_component_finds_nothing():
    """No instance of the component (its fit exits 3), or no component at all: None, and the
    caller searches the composite as before; nothing else is fitted."""
    from genfit.cloud import Cloud
    from genfit.compiler.lower import compile_problem
    from genfit.diagnostics import FitFailure
    from genfit.fit.compose import composed_search
    from genfit.fit.run import FitConfig
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    pts = temple_points(2000, seed=3)
    cloud = Cloud(pts, "test", "", len(pts), 0)
    asked = []

    def nothing(problem, cloud, cfg):
        asked.append(problem.model)
        raise FitFailure("no instance of ColumnRow found", file="test")

    def never(*a, **k):
        raise AssertionError("the composite's own search is the caller's")
    rng = np.random.default_rng(0)
    pb = compile_problem(load_model("stdlib:temple"), ScanInfo.of(pts), sets={"base": [1.5], "height": [8.0]})
    assert composed_search(pb, cloud, pts, 0.01, FitConfig(), rng, None, nothing, never) is None
    assert asked == ["ColumnRow"]
    row = compile_problem(load_model("stdlib:column_row"), ScanInfo.of(pts))
    assert composed_search(row, cloud, pts, 0.01, FitConfig(), rng, None, nothing, never) is None
    assert asked == ["ColumnRow"]


PAIR = """model Pair {
    doc "two balls of one radius, 1 m apart along x"
    param c : vec3 in scan.box
    param r : length in 5 cm .. 1 m
    part a = Ball(at: c, size: r)
    part b = Ball(at: c + vec3(1 m, 0 m, 0 m), size: r)
}

model Ball {
    doc "a sphere"
    param at : vec3 in scan.box
    param size : length in 5 cm .. 1 m
    part s = sphere(center: at, radius: size)
}
"""


@pytest.mark.slow
def test_a_composed_pair_of_balls_from_its_two_balls(tmp_path):
    """fit.compose beyond the temple: a model of two balls calling a one-ball model; the balls are
    found first, the pair's centre matched to theirs, its radius searched on the scan (~35 s)."""
    from conftest import run_cli
    (tmp_path / "pair.gm").write_text(PAIR)
    r = run_cli("sample", tmp_path / "pair.gm", "--set", "c=0.2,0.3,0.1", "--set", "r=0.3", "-n", "20000",
                "--noise", "0.003", "--outliers", "0.2", "--seed", "1", "-o", tmp_path / "pair.ply")
    assert r.returncode == 0, r.stderr
    r = run_cli("fit", tmp_path / "pair.gm", tmp_path / "pair.ply", "-o", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "out" / "result.json").read_text())
    p, h = res["instances"][0]["params"], res["objective"]["history"][0]
    assert np.allclose(p["c"], [0.2, 0.3, 0.1], atol=1e-3) and abs(p["r"] - 0.3) < 1e-3
    assert h["stage"] == "composed" and h["component"] == "Ball" and h["targets"] == 2
    assert h["held"] == ["c[0]", "c[1]", "c[2]"]
