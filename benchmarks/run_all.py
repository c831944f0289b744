"""`make bench`: every benchmark in turn; each prints its table and writes JSON under results/."""
from __future__ import annotations

import runpy
from pathlib import Path

HERE = Path(__file__).resolve().parent

for name in ("objective_speed", "fit_row", "temple", "uncertainty", "export", "papercraft"):
    print(f"== {name} ==")
    runpy.run_path(str(HERE / f"{name}.py"), run_name="__main__")
