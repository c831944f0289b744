"""`--roi-points FILE`: the user's selection of the region of interest (paper 2's F in S).

Either a list of point indices into the cloud (text, one integer per line, `#` comments; or a
`.npy` integer array), as CloudCompare or a script exports a selection; or the selected points
themselves (any cloud format genfit reads), which are then the data.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from genfit.diagnostics import InputError


def read_selection(path: str) -> tuple[str, np.ndarray]:
    """("indices", int array) or ("points", (n, 3) array)."""
    p = Path(path)
    if not p.exists():
        raise InputError("no such file", file=path)
    if p.suffix.lower() == ".npy":
        try:
            a = np.load(p, allow_pickle=False)
        except (ValueError, OSError) as e:
            raise InputError(f"not a readable .npy array ({e})", file=path) from None
        if a.ndim == 1 and np.issubdtype(a.dtype, np.integer):
            return "indices", a.astype(np.int64)
        if a.ndim == 2 and a.shape[1] == 3:
            return "points", a.astype(float)
        raise InputError(f"expected an integer index vector or (n, 3) points, got {a.dtype} {a.shape}", file=path)
    if p.suffix.lower() in (".txt", ".idx", ".csv", ""):
        idx, lines = [], 0
        with open(p, encoding="utf-8", errors="replace") as f:
            for lineno, line in enumerate(f, 1):
                s = line.split("#", 1)[0].replace(",", " ").split()
                if not s:
                    continue
                lines += 1
                if len(s) != 1:
                    idx = None
                    break
                try:
                    v = int(s[0])
                except ValueError:
                    raise InputError(f"line {lineno}: expected a point index (an integer), got {s[0][:30]!r}",
                                     file=path) from None
                if v < 0:
                    raise InputError(f"line {lineno}: negative point index {v}", file=path)
                idx.append(v)
        if idx is not None:
            if not idx:
                raise InputError("the selection is empty: no point indices", file=path)
            return "indices", np.asarray(idx, np.int64)
    from genfit.cloud import read_cloud
    return "points", read_cloud(path).points
