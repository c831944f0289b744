"""Export of the 28-column temple in every format (issue: <= 20 s on 2 cores).

The temple result comes from `genfit fit stdlib:temple` with every parameter set to the truth (the
export's cost does not depend on how the parameters were found); the scan has N points (the
deviation and the HTML report read it). Measures `genfit export result.json --to all` as a user
runs it (a fresh process, imports included) and each format alone in one process.

Prints a table and writes benchmarks/results/export.json.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "examples" / "temple"))

from _common import write_result  # noqa: E402

from generate import TRUTH, temple_points  # noqa: E402
from genfit.export.run import FORMATS, export_result  # noqa: E402
from genfit.result import load_result  # noqa: E402
from genfit.writers import write_cloud  # noqa: E402


def _sets():
    out = []
    for k, v in TRUTH.items():
        out += ["--set", f"{k}={','.join(map(str, v)) if isinstance(v, list) else v}"]
    return out


def main(n: int = 1_000_000) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_cloud(tmp / "temple.ply", temple_points(n, seed=0))
        gf = [sys.executable, "-m", "genfit"]
        subprocess.run(gf + ["fit", "stdlib:temple", str(tmp / "temple.ply"), *_sets(), "-o", str(tmp / "fit"),
                             "--no-step"], check=True, capture_output=True)
        t = time.perf_counter()
        subprocess.run(gf + ["export", str(tmp / "fit" / "result.json"), "--to", "all", "-o", str(tmp / "all")],
                       check=True, capture_output=True)
        wall = time.perf_counter() - t
        res = load_result(str(tmp / "fit" / "result.json"))
        rows = []
        for fmt in FORMATS:
            t = time.perf_counter()
            paths = export_result(res, [fmt], tmp / fmt)
            rows.append({"format": fmt, "seconds": time.perf_counter() - t,
                         "files": [p.name for p in paths], "bytes": sum(os.path.getsize(p) for p in paths)})
        parts = sum(len(i.parts) for i in res.instances)
    print(f"temple: {parts} parts, scan of {n} points")
    print(f"{'format':<10} {'s':>6} {'MB':>7}  files")
    for r in rows:
        print(f"{r['format']:<10} {r['seconds']:6.2f} {r['bytes'] / 1e6:7.2f}  {', '.join(r['files'])}")
    print(f"{'all (CLI)':<10} {wall:6.2f}          genfit export result.json --to all (fresh process; target <= 20 s)")
    out = {"points": n, "parts": parts, "formats": rows, "cli_all_s": wall, "target_s": 20.0}
    write_result("export", out)
    return out


if __name__ == "__main__":
    main()
