"""Axis-aligned boxes of resolved parts (for grid culling and display), numpy only."""
from __future__ import annotations

import numpy as np

from genfit.compiler.sample import sample_parts


def part_boxes(parts: list[dict]) -> list[dict]:
    """Conservative-enough boxes from dense surface samples of each part (grown by 1 mm)."""
    rng = np.random.default_rng(0)
    out = []
    for q in parts:
        pts, _ = sample_parts([q], 4000, rng)
        out.append({"label": q["label"], "lo": (pts.min(0) - 1e-3).tolist(), "hi": (pts.max(0) + 1e-3).tolist()})
    return out
