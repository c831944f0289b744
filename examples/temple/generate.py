"""The synthetic Greek temple of the performance and scenes issues, as a PLY scan.

    python examples/temple/generate.py -n 2000000 -o temple_2M.ply [--noise 0.01] [--outliers 0.05] [--seed 0]

The scene is `temple_scene.gm` (28 columns of radius 0.4 m and height 8 m in long rows of 11 on
y = +-7.5 m, short rows of 5 at x = +-12.5 m, a 30 x 18 x 1.5 m platform, a 1 m roof slab);
points are drawn over its surfaces by area, moved along the normals by Gaussian noise, and a
share of uniform outliers fills the scene's box grown by 5%.
"""
from __future__ import annotations

import argparse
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

SCENE = HERE / "temple_scene.gm"
# the truth, in the parameters of stdlib:temple and stdlib:column_row
TRUTH = {"center": [0.0, 0.0], "heading": 0.0, "length": 25.0, "width": 15.0, "long": 11, "short": 5,
         "radius": 0.4, "base": 1.5, "height": 8.0, "margin": [2.5, 1.5], "plinth": 1.5}
ROWS = {"north": ((-12.5, 7.5), (12.5, 7.5), 11), "south": ((-12.5, -7.5), (12.5, -7.5), 11),
        "east": ((12.5, -3.75), (12.5, 3.75), 3), "west": ((-12.5, -3.75), (-12.5, 3.75), 3)}


def temple_points(n: int, noise: float = 0.01, outliers: float = 0.05, seed: int = 0) -> np.ndarray:
    problem = compile_problem(load_model(str(SCENE)), ScanInfo((-1, -1, -1), (1, 1, 1)))
    return synthetic_scan(problem.parts(np.zeros(0)), n, noise, outliers, np.random.default_rng(seed))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=2_000_000, help="number of points")
    ap.add_argument("--noise", type=float, default=0.01, help="std of the noise along the normals, m")
    ap.add_argument("--outliers", type=float, default=0.05, help="share of uniform outliers")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("-o", type=Path, required=True, help="output .ply")
    a = ap.parse_args(argv)
    pts = temple_points(a.n, a.noise, a.outliers, a.seed)
    write_cloud(a.o, pts)
    print(f"wrote {len(pts)} points to {a.o}")


if __name__ == "__main__":
    main()
