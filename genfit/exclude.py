"""`genfit fit ... --exclude RESULT.json`: take out the points an earlier fit explains.

A pipeline in the PCL manner: fit the table or the walls first (`stdlib:plane --instances N`), then
search the rest of the scan for the small object. A point is explained when it lies within the
earlier fit's own inlier threshold (`objective.inlier_threshold`) of any of its parts, whose
canonical primitives are read from result.json (so the earlier model need not be compiled again).
"""
from __future__ import annotations

import numpy as np

from genfit.diagnostics import InputError


def explained(points: np.ndarray, result_path: str) -> tuple[np.ndarray, dict]:
    """Boolean mask of the points within the earlier fit's inlier threshold, and a summary."""
    from genfit.compiler.canonical import from_json
    from genfit.compiler.sdf import kernel
    from genfit.result import load_result
    res = load_result(result_path)
    thr = (res.objective or {}).get("inlier_threshold")
    if not isinstance(thr, (int, float)) or not thr > 0:
        raise InputError("result.json has no objective.inlier_threshold", file=result_path)
    mask = np.zeros(len(points), bool)
    n_parts = 0
    for inst in res.instances:
        for part in inst.parts:
            try:
                kind, R, t, p = from_json(part["primitive"])
            except (KeyError, TypeError, ValueError) as e:
                raise InputError(f"part {part.get('label', '?')}: unreadable primitive ({e})",
                                 file=result_path) from None
            d2 = np.asarray(kernel(kind)(p, (points - t) @ R))
            mask |= d2 < thr * thr
            n_parts += 1
    return mask, {"result": str(result_path), "instances": len(res.instances), "parts": n_parts,
                  "threshold": float(thr), "points_removed": int(mask.sum())}
