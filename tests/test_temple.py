"""The whole-colonnade model `stdlib:temple` (four column_row parts and a platform) and the
synthetic temple of examples/temple."""
import sys
from pathlib import Path

import numpy as np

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
    plinth, margins) and the heading given: one fit finds all 28 columns."""
    pts = temple_points(40000, seed=2)
    sets = {k: np.atleast_1d(np.asarray(TRUTH[k], float)).tolist() for k in ("heading", "base", "height", "margin", "plinth")}
    res, _ = fit_points("stdlib:temple", pts, sets=sets, noise=0.01, seed=0)
    p = res.instances[0].params
    assert (p["long"], p["short"]) == (11, 5)
    assert abs(p["length"] - 25) < 0.01 and abs(p["width"] - 15) < 0.01
    assert abs(p["radius"] - 0.4) < 3e-3
    assert np.linalg.norm(p["center"]) < 5e-3
