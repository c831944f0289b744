"""`make bench`: every benchmark in turn, each in its own interpreter (their examples' generate.py
modules share a name, and one benchmark's memory must not count towards the next's); each
prints its table and writes JSON under results/."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

failed = []
for name in ("objective_speed", "fit_row", "cli", "temple", "temple_model", "theseus", "stairs", "uncertainty", "export", "papercraft",
             "ridge", "mesh_pose", "corpus"):
    print(f"== {name} ==", flush=True)
    if subprocess.run([sys.executable, str(HERE / f"{name}.py")]).returncode != 0:
        failed.append(name)
if failed:
    sys.exit(f"benchmarks failed: {', '.join(failed)}")
