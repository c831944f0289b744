"""The last polish (fit.final): an extent the data do not bound, left running on over clutter by
the search, is trimmed back to the data's edge; one the data hold is kept."""
import math

import numpy as np

from conftest import scan_of

TRUTH = dict(origin=[1.0, 2.0, 0.0], heading=[math.radians(30)], steps=[6], rise=[0.17], going=[0.28], width=[1.2])


def _setup(seed=3):
    from genfit.compiler.lower import compile_problem
    from genfit.fit.moves import IntegerMoves
    from genfit.fit.objective import box_volume, make_objective, sigma_for_noise
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    pts = scan_of("stdlib:stairway", TRUTH, 20000, 0.005, 0.2, seed)
    pb = compile_problem(load_model("stdlib:stairway"), ScanInfo.of(pts))
    lo, hi = pb.spec.bounds()
    integ = pb.spec.integrality()
    return pts, pb, make_objective(pb), IntegerMoves(pb, lo, hi, integ), lo, hi, integ, \
        sigma_for_noise(0.005), len(pts) / box_volume(pts)


def _theta(extra: float) -> np.ndarray:
    """The true flight with its width grown by `extra` on one side only (the origin is the
    first riser's centre: it moves by half of that)."""
    h = TRUTH["heading"][0]
    v = np.array([-math.sin(h), math.cos(h), 0.0])
    origin = np.array(TRUTH["origin"]) - v * extra / 2
    return np.array([*origin, h, 6, 0.17, 0.28, 1.2 + extra])


def test_tread_running_on_over_clutter_is_trimmed_back():
    from genfit.fit.final import final_polish
    from genfit.fit.polish import newton
    pts, pb, obj, moves, lo, hi, integ, sigma, rho = _setup()
    start = _theta(0.3)
    # the plain polish leaves it where it is: outward the landscape is all but flat
    plain, _ = newton(obj, start, pts, sigma ** 2, lo, hi, integ, rho=rho)
    assert plain[7] > 1.4
    history = []
    out = final_polish(pb, obj, moves, start, pts, pts, None, sigma, rho, lo, hi, integ, history)
    assert abs(out[7] - 1.2) < 5e-3, out
    assert np.linalg.norm(out[:3] - TRUTH["origin"]) < 5e-3, out
    assert any(h.get("stage") == "trimmed" and h["area_m2"] > 0.5 for h in history), history


def test_extent_the_data_hold_is_kept():
    from genfit.fit.final import final_polish
    pts, pb, obj, moves, lo, hi, integ, sigma, rho = _setup()
    history = []
    out = final_polish(pb, obj, moves, _theta(0.0), pts, pts, None, sigma, rho, lo, hi, integ, history)
    assert abs(out[7] - 1.2) < 3e-3 and abs(out[5] - 0.17) < 1e-3 and abs(out[6] - 0.28) < 1e-3, out
