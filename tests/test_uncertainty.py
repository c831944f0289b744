"""The reported standard errors are calibrated (issue 4): over synthetic repetitions (new noise,
outliers and search seed each), the truth lies within +-2 stderr in at least 90% of the fits, per
parameter, for the column row and the stairway. The default suite runs a short row (12
repetitions) and a short flight (6) at 10k points, with fixed seeds, so the outcome is
reproducible; the `slow` test is benchmarks/uncertainty.py's full cases, 50 repetitions each.

Too large an error passes: the stairway's width and its lateral position (origin x, y) come out
with errors 2-10x their scatter (rms z 0.1-0.4 in benchmarks/uncertainty.py), extents held by the
few points inside their edges, where the sandwich's curvature is not regular. The short flight
also caught the last polish regrowing a trimmed width into clutter (fit.final._trimmed)."""
import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from uncertainty import CASES, run_case  # noqa: E402

SHORT = {
    "column_row": dict(truth=dict(count=[4], first=[-4.5, 0.0], last=[4.5, 0.0], radius=[0.4], base=[0.0],
                                  height=[8.0]), sets=dict(base=[0.0], height=[8.0]), noise=0.01, outliers=0.2),
    "stairway": dict(truth=dict(origin=[0.0, 0.0, 0.0], heading=[math.radians(30)], steps=[4], rise=[0.17],
                                going=[0.28], width=[1.2]), sets={}, noise=0.005, outliers=0.2),
}


def _check(c: dict, reps: int, share: float) -> None:
    assert c["used"] >= reps - max(1, reps // 10), c  # a wrong count or nothing found: the search's failure
    for row in c["parameters"]:
        assert row["within_2se"] >= share, (c["model"], row)
        assert row["rms_z"] <= 1.6, (c["model"], row)  # the scaled deviations' rms: 1 when calibrated


@pytest.mark.parametrize("name, reps, hits", [("column_row", 12, 10), ("stairway", 6, 5)])
def test_standard_errors_cover_the_truth_short(name, reps, hits):
    # a calibrated stderr (p = 0.95 per fit) scores fewer hits with probability 2% (12) and 3% (6)
    _check(run_case(name, reps, 10_000, SHORT[name]), reps, hits / reps)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASES))
def test_standard_errors_cover_the_truth(name):
    _check(run_case(name, 50, {"column_row": 50_000, "stairway": 30_000}[name]), 50, 0.9)
