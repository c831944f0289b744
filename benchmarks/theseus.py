"""Issue 4's "Theseus-like" case (examples/temple/generate.py --theseus): the temple photographed
from an arc on the west and south only, so the far halves of the columns and the east short row
are missing; 3 cm noise, 30% uniform outliers, 2M points. `stdlib:column_row --instances auto`
(base and height set, the noise estimated) must find every visible row; reports the accuracy it
reaches per column, and the wall time. Prints a table and writes benchmarks/results/theseus.json.
"""
from __future__ import annotations

import resource
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "examples" / "temple"))

from _common import write_result  # noqa: E402
from generate import VISIBLE_ROWS, theseus_points  # noqa: E402
from temple import genfit_scene, true_columns  # noqa: E402


def main(n: int = 2_000_000) -> dict:
    pts = theseus_points(n)
    cols = true_columns(VISIBLE_ROWS)
    r = genfit_scene(pts, cols=cols)
    print(f"Theseus-like temple, {n} points (rows seen: {', '.join(VISIBLE_ROWS)}; {len(cols)} columns)")
    print(f"rows found {r['rows']} (counts {r['counts']}), columns {r['found']}/{r['columns']}, "
          f"spurious {r['spurious']}, noise estimated {r['noise_m'] * 1000:.1f} mm")
    for i in r["instances"]:
        print(f"  row: {i['count']:>2} columns from ({i['first'][0]:.3f}, {i['first'][1]:.3f}) to "
              f"({i['last'][0]:.3f}, {i['last'][1]:.3f}), radius {i['radius']:.4f} m, {i['inliers']} inliers")
    if r["auto_stop"]:
        print(f"  auto stopped at instance {r['auto_stop']['instance']}: {r['auto_stop']['inliers']} inliers against "
              f"{r['auto_stop']['chance']:.0f} by chance")
    if r["found"]:
        print(f"centre error median {r['centre_median_mm']:.2f} mm, max {r['centre_max_mm']:.2f} mm; radius error "
              f"median {r['radius_median_mm']:.2f} mm, max {r['radius_max_mm']:.2f} mm; wall {r['wall_s']:.1f} s")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"benchmark": "theseus", "points": n, "visible_rows": list(VISIBLE_ROWS), **r, "peak_rss_mb": rss}


if __name__ == "__main__":
    write_result("theseus", main())
