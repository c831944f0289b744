"""Fitted sizes that ended at an end of their range: the object may lie outside the model's range,
or the cloud is not in metres (a scan in millimetres read as metres puts every column at the
largest radius the model allows). A warning for result.json's `status` and the terminal; the fit
itself stands."""
from __future__ import annotations

import numpy as np

from genfit.problem import ParamSpec

AT_BOUND = 1e-6  # of the range: a value this close to an end sits on it


def at_bounds(spec: ParamSpec, instances) -> list[str]:
    """One line per instance and scalar length or real parameter whose fitted value is at an end
    of its range (declared or --bound). Parameters that place the object (their range reads the
    scan: a centre at the scan's edge is no sign of a wrong range), angles (periodic) and
    integers are left out."""
    out = []
    for inst in instances:
        for p in spec.free:
            if p.size != 1 or p.type not in ("length", "real") or p.placed:
                continue
            v, lo, hi = float(inst.params[p.name]), float(p.lo[0]), float(p.hi[0])
            tol = AT_BOUND * (hi - lo)
            end = "upper" if v >= hi - tol else "lower" if v <= lo + tol else None
            if end is None:
                continue
            unit = " m" if p.type == "length" else ""
            out.append(f"{inst.id}: {p.name} = {_g(v)}{unit} is at the {end} end of its range "
                       f"{_g(lo)} .. {_g(hi)}{unit}: the object may lie outside the model's range "
                       f"(widen it with --bound {p.name}=LO..HI), or the cloud is not in metres "
                       f"(--cloud-unit mm, cm, in ...)")
    return out


def _g(x: float) -> str:
    return f"{x:.6g}" if np.isfinite(x) else str(x)
