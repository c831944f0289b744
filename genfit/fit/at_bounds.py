"""Fitted sizes that ended at an end of their range: the object may lie outside the model's range,
or the cloud is not in metres (a scan in millimetres read as metres puts every column at the
largest radius the model allows). A warning for result.json's `status` and the terminal; the fit
itself stands."""
from __future__ import annotations

import numpy as np

from genfit.problem import ParamSpec

AT_BOUND = 1e-6  # of the range: a value this close to an end sits on it


SIZES = ("length", "real", "vec2", "vec3")


def at_bounds(spec: ParamSpec, instances) -> list[str]:
    """One line per instance and component of a length, real or vector parameter whose fitted
    value is at an end of its range (declared or --bound): a radius, each edge of a box's size.
    Parameters that locate the object (their range reads the scan's coordinates, scan.box or
    scan.xy: a centre at the scan's edge is no sign of a wrong range), angles (periodic) and
    integers are left out."""
    out = []
    for inst in instances:
        for p in spec.free:
            if p.type not in SIZES or p.located:
                continue
            vals = np.atleast_1d(np.asarray(inst.params[p.name], float))
            for k in range(p.size):
                v, lo, hi = float(vals[k]), float(p.lo[k]), float(p.hi[k])
                tol = AT_BOUND * (hi - lo)
                end = "upper" if v >= hi - tol else "lower" if v <= lo + tol else None
                if end is None:
                    continue
                unit = "" if p.type == "real" else " m"
                name = p.name if p.size == 1 else f"{p.name}[{k}]"
                out.append(f"{inst.id}: {name} = {_g(v)}{unit} is at the {end} end of its range "
                           f"{_g(lo)} .. {_g(hi)}{unit}: the object may lie outside the model's range "
                           f"(widen it with --bound {p.name}=LO..HI), or the cloud is not in metres "
                           f"(--cloud-unit mm, cm, in ...)")
    return out


def _g(x: float) -> str:
    return f"{x:.6g}" if np.isfinite(x) else str(x)
