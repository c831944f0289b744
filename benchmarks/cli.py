"""`genfit fit` as a user runs it, each run a fresh process (start-up, reading the cloud, the fit
and the STEP export included):

  demo  : `make demo`'s fit (the bundled 11-column row, 200k points), 3 runs: wall time (target
          <= 10 s) and peak RSS
  temple: the 2M-point synthetic temple (examples/temple), `stdlib:column_row --set base=1.5
          --set height=8 --instances auto`, 1 run: wall time, the fit's own time, rows found and
          peak RSS (target <= 1.5 GB for a 2M-point fit); then the same fit with the native part
          table on XLA (GENFIT_NATIVE_TABLE=0, the table before session 20), the two in turn
          --temple-runs times (default 1): this machine's speed drifts 1.5x within an hour

Peak RSS is each child's (wait4's ru_maxrss). Prints a table and writes benchmarks/results/cli.json.

    python benchmarks/cli.py [--runs 3] [--points 2000000]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from _common import write_result  # noqa: E402

GENFIT = str(Path(sys.executable).with_name("genfit"))
ROW = ["--set", "count=11", "--set", "first=-12.5,-7.5", "--set", "last=12.5,-7.5", "--set", "radius=0.4",
       "--set", "base=0", "--set", "height=8"]


def _run(args: list[str], env: dict | None = None) -> tuple[float, float]:
    """(wall s, peak RSS MB) of one child process; raises if it fails."""
    t = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env=None if env is None else {**os.environ, **env})
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t
    err = proc.stderr.read().decode(errors="replace")
    proc.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(args)} failed:\n{err[-2000:]}")
    return wall, usage.ru_maxrss / 1024


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--points", type=int, default=2_000_000)
    ap.add_argument("--temple-runs", type=int, default=1)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        row = Path(tmp) / "row.ply"
        subprocess.run([GENFIT, "sample", "stdlib:column_row", *ROW, "-n", "200000", "--noise", "0.01",
                        "--outliers", "0.2", "--seed", "1", "-o", str(row)], check=True, stdout=subprocess.DEVNULL)
        demo = [_run([GENFIT, "fit", "stdlib:column_row", str(row), "-o", f"{tmp}/demo{i}", "--set", "base=0",
                      "--set", "height=8", "--seed", "0"]) for i in range(a.runs)]
        cloud = Path(tmp) / "temple.ply"
        subprocess.run([sys.executable, str(ROOT / "examples" / "temple" / "generate.py"), "-n", str(a.points),
                        "-o", str(cloud)], check=True, stdout=subprocess.DEVNULL)
        temple = [GENFIT, "fit", "stdlib:column_row", str(cloud), "--set", "base=1.5", "--set", "height=8",
                  "--instances", "auto", "-o"]
        runs = {"scalar": [], "xla": []}
        for i in range(a.temple_runs):  # in turn
            runs["scalar"].append(_run(temple + [f"{tmp}/temple{i}"]))
            runs["xla"].append(_run(temple + [f"{tmp}/xla{i}"], {"GENFIT_NATIVE_TABLE": "0"}))
        wall, rss = min(runs["scalar"])
        res = json.loads((Path(tmp) / "temple0" / "result.json").read_text())
        xla = json.loads((Path(tmp) / "xla0" / "result.json").read_text())
    walls = sorted(w for w, _ in demo)
    out = {"benchmark": "cli",
           "demo": {"runs_s": [w for w, _ in demo], "median_s": walls[len(walls) // 2],
                    "peak_rss_mb": max(r for _, r in demo)},
           "temple": {"points": a.points, "wall_s": wall, "fit_s": res["timing"]["total_s"], "peak_rss_mb": rss,
                      "rows": [i["params"]["count"] for i in res["instances"]],
                      "runs_s": [w for w, _ in runs["scalar"]]},
           "temple_xla_table": {"runs_s": [w for w, _ in runs["xla"]], "wall_s": min(runs["xla"])[0],
                                "fit_s": xla["timing"]["total_s"],
                                "rows": [i["params"]["count"] for i in xla["instances"]]}}
    d, t = out["demo"], out["temple"]
    print(f"demo fit (200k points), {a.runs} fresh processes: median {d['median_s']:.1f} s "
          f"({walls[0]:.1f}-{walls[-1]:.1f} s; target <= 10 s), peak RSS {d['peak_rss_mb']:.0f} MB")
    print(f"temple {a.points} points, --instances auto: wall {t['wall_s']:.1f} s, fit {t['fit_s']:.1f} s, "
          f"rows {t['rows']}, peak RSS {t['peak_rss_mb']:.0f} MB (target <= 1500 MB)")
    x = out["temple_xla_table"]
    print(f"  the same with the part table on XLA (GENFIT_NATIVE_TABLE=0), in turn: wall {x['wall_s']:.1f} s, "
          f"fit {x['fit_s']:.1f} s, rows {x['rows']}: ratio {t['wall_s'] / x['wall_s']:.2f}")
    return out


if __name__ == "__main__":
    write_result("cli", main())
