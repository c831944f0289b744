"""`genfit fit ... --exclude RESULT.json`: take out the points an earlier fit explains.

A pipeline in the PCL manner: fit the table or the walls first (`stdlib:plane --instances N`), then
search the rest of the scan for the small object. A point is explained when it lies within the
earlier fit's own inlier threshold (`objective.inlier_threshold`) of any of its parts, whose
canonical primitives are read from result.json (so the earlier model need not be compiled again).
"""
from __future__ import annotations

import numpy as np

from genfit.diagnostics import InputError


def explained(points: np.ndarray, result_path: str, cloud=None) -> tuple[np.ndarray, dict]:
    """Boolean mask of the points within the earlier fit's inlier threshold, and a summary.
    cloud: the scan `points` come from (genfit.cloud.Cloud); where the earlier fit read the same
    file in another --cloud-unit, its parts would sit at the wrong scale: an InputError."""
    from genfit.compiler.canonical import from_json
    from genfit.compiler.sdf import kernel
    from genfit.result import load_result
    res = load_result(result_path)
    was = float((res.cloud or {}).get("unit_m", 1.0))
    if cloud is not None and (res.cloud or {}).get("sha256") == cloud.sha256 and abs(was - cloud.unit) > 1e-12 * was:
        raise InputError(f"was fitted to this scan read in units of {was:g} m; this fit reads it in units of "
                         f"{cloud.unit:g} m", file=result_path, hint="give both fits the same --cloud-unit")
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
