"""Two flights of stairs at different headings, as a PLY scan (issue: whole scenes).

    python examples/stairway/generate.py -o flights.ply [-n 55000] [--noise 0.005] [--outliers 0.2] [--seed 0]
    genfit fit stdlib:stairway flights.ply --instances auto --noise 0.005

Flight A: 6 steps of 17 x 28 cm, 1.2 m wide, climbing at 30 deg from (1, 2, 0); flight B: 8 steps
of 15 x 30 cm, 1.5 m wide, at 120 deg from (5, 1, 0). Points are drawn over the risers and treads
by area (A gets 45% of them), moved along the normals by Gaussian noise, and uniform outliers
(a share of the flights' points) fill their box grown by 0.3 m.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

from genfit.compiler.lower import compile_problem  # noqa: E402
from genfit.compiler.sample import synthetic_scan  # noqa: E402
from genfit.load import load_model  # noqa: E402
from genfit.problem import ScanInfo  # noqa: E402
from genfit.writers import write_cloud  # noqa: E402

FLIGHTS = [dict(origin=[1.0, 2.0, 0.0], heading=[math.radians(30)], steps=[6], rise=[0.17], going=[0.28], width=[1.2]),
           dict(origin=[5.0, 1.0, 0.0], heading=[math.radians(120)], steps=[8], rise=[0.15], going=[0.30], width=[1.5])]


def flights_points(n: int = 55_000, noise: float = 0.005, outliers: float = 0.2, seed: int = 0) -> np.ndarray:
    """n points on the two flights (45% / 55%), then outliers * n uniform ones."""
    rng = np.random.default_rng(seed)
    prog = load_model("stdlib:stairway")
    parts = []
    for truth, share in zip(FLIGHTS, (0.45, 0.55)):
        pb = compile_problem(prog, ScanInfo((-1, -1, -1), (1, 1, 1)), sets=truth)  # every parameter set
        parts.append(synthetic_scan(pb.parts(np.zeros(0)), int(n * share), noise, 0.0, rng))
    both = np.vstack(parts)
    clutter = rng.uniform(both.min(0) - 0.3, both.max(0) + 0.3, size=(int(outliers * len(both)), 3))
    pts = np.vstack([both, clutter])
    return pts[rng.permutation(len(pts))]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=55_000)
    ap.add_argument("-o", "--output", type=Path, default=HERE / "flights.ply")
    ap.add_argument("--noise", type=float, default=0.005)
    ap.add_argument("--outliers", type=float, default=0.2)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    pts = flights_points(a.n, a.noise, a.outliers, a.seed)
    write_cloud(a.output, pts)
    print(f"wrote {len(pts)} points to {a.output}")


if __name__ == "__main__":
    main()
