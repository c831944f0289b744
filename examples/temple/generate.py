"""The synthetic Greek temple of the performance and scenes issues, as a PLY scan.

    python examples/temple/generate.py -n 2000000 -o temple_2M.ply [--noise 0.01] [--outliers 0.05] [--seed 0]
    python examples/temple/generate.py --theseus -n 2000000 -o theseus.ply    # 3 cm noise, 30% outliers

--theseus: a "Theseus-like" survey (paper 1's Temple of Theseus, photographed from one side only):
the cameras stand on an arc from the west to the south of the temple (24 positions, 45 m from its
centre, 5 m up), so a surface is seen only where it faces one of them: the far (north and east)
halves of the columns, the roof's top and the east faces are missing, and the east short row,
hidden behind the temple from every camera, is left out whole. Then 3 cm noise along the normals
and 30% uniform outliers (both can be changed).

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
from genfit.compiler.sample import sample_parts, synthetic_scan  # noqa: E402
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


ARC_DEG = (180.0, 270.0)  # camera azimuths of the Theseus-like survey: west round to south
VISIBLE_ROWS = ("north", "south", "west")


def cameras(k: int = 24, radius: float = 45.0, height: float = 5.0) -> np.ndarray:
    a = np.radians(np.linspace(*ARC_DEG, k))
    return np.c_[radius * np.cos(a), radius * np.sin(a), np.full(k, height)]


def theseus_points(n: int, noise: float = 0.03, outliers: float = 0.3, seed: int = 0) -> np.ndarray:
    """The scene seen from the camera arc only (see the module doc): n points in all."""
    rng = np.random.default_rng(seed)
    problem = compile_problem(load_model(str(SCENE)), ScanInfo((-1, -1, -1), (1, 1, 1)))
    parts = [q for q in problem.parts(np.zeros(0)) if "east" not in q["label"]]  # hidden behind the temple
    n_in = n - int(round(n * outliers))
    pts, nrm = sample_parts(parts, 4 * n_in, rng)
    seen = np.zeros(len(pts), bool)
    for c in cameras():
        seen |= np.einsum("ij,ij->i", nrm, c - pts) > 0
    pts, nrm = pts[seen], nrm[seen]
    pick = rng.choice(len(pts), n_in, replace=len(pts) < n_in)
    pts = pts[pick] + nrm[pick] * rng.normal(scale=noise, size=(n_in, 1))
    lo, hi = pts.min(0), pts.max(0)
    pad = 0.05 * (hi - lo)
    out = rng.uniform(lo - pad, hi + pad, size=(n - n_in, 3))
    return np.concatenate([pts, out])[rng.permutation(n)]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=2_000_000, help="number of points")
    ap.add_argument("--noise", type=float, default=None, help="std of the noise along the normals, m "
                    "(default 0.01, --theseus 0.03)")
    ap.add_argument("--outliers", type=float, default=None, help="share of uniform outliers (default 0.05, "
                    "--theseus 0.3)")
    ap.add_argument("--theseus", action="store_true", help="seen from a camera arc on the west and south only")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("-o", type=Path, required=True, help="output .ply")
    a = ap.parse_args(argv)
    if a.theseus:
        pts = theseus_points(a.n, 0.03 if a.noise is None else a.noise, 0.3 if a.outliers is None else a.outliers,
                             a.seed)
    else:
        pts = temple_points(a.n, 0.01 if a.noise is None else a.noise, 0.05 if a.outliers is None else a.outliers,
                            a.seed)
    write_cloud(a.o, pts)
    print(f"wrote {len(pts)} points to {a.o}")


if __name__ == "__main__":
    main()
