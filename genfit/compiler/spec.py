"""A model's declared parameters + the scan + --set/--bound -> ParamSpec: bounds and values
evaluated (constants and scan.* only), command-line settings checked against them."""
from __future__ import annotations

import difflib
import math
from dataclasses import replace

import numpy as np

from genfit.compiler.evaluate import Box, Evaluator
from genfit.diagnostics import ModelError, UsageError
from genfit.genmodel import ir
from genfit.genmodel.units import TYPE_SIZE
from genfit.problem import Param, ParamSpec, ScanInfo


def _np(v, size: int) -> np.ndarray:
    a = np.asarray(v, float).reshape(-1)
    return np.broadcast_to(a, (size,)).copy() if a.size in (1, size) else a


def _declared(p: ir.Param, ev: Evaluator, name: str | None = None) -> Param:
    """Evaluate a parameter's declared bounds and value (constants and scan.* only)."""
    size = TYPE_SIZE[p.type]
    lo = hi = dflt = None
    if p.lo is not None:
        lo_v = ev.expr(p.lo, {})
        if p.hi is None:
            if not isinstance(lo_v, Box):
                raise ModelError(f"bounds of '{p.name}' must be a range", p.lo.span)
            lo, hi = _np(lo_v[0], size), _np(lo_v[1], size)
            if p.type == "pose":  # the position's range; the rotation vector spans [-pi, pi]^3
                lo = np.concatenate([_np(lo_v[0], 3), np.full(3, -math.pi)])
                hi = np.concatenate([_np(lo_v[1], 3), np.full(3, math.pi)])
        else:
            lo, hi = _np(lo_v, size), _np(ev.expr(p.hi, {}), size)
        if p.type == "int":
            lo, hi = np.ceil(lo - 1e-9), np.floor(hi + 1e-9)
        if np.any(lo > hi):
            raise ModelError(f"reversed bounds for '{p.name}' on this scan: {_fmt(lo)} .. {_fmt(hi)}", p.lo.span)
        if np.any(lo == hi) and p.type != "int":
            raise ModelError(f"empty bounds for '{p.name}' on this scan: {_fmt(lo)} .. {_fmt(hi)}", p.lo.span,
                             hint=f"fix it with --set {p.name}=VALUE")
    if p.default is not None:
        dflt = _np(ev.expr(p.default, {}), size)
    fixed = dflt if (lo is None and dflt is not None) else None
    return Param(name or p.name, p.type, size, lo, hi, fixed, dflt, _mentions_scan([p.lo, p.hi, p.default]),
                 _mentions_scan([p.lo, p.hi, p.default], EXTENTS))


EXTENTS = ("diag",)  # the scan's attributes that are sizes, not coordinates


def _mentions_scan(e, skip=()) -> bool:
    """Whether an expression reads scan.* (a declared range `in scan.xy`, `in 0 .. scan.diag`),
    leaving out the attributes `skip`."""
    if isinstance(e, ir.Attr) and isinstance(e.obj, ir.Name) and e.obj.id == "scan" and e.name in skip:
        return False
    if isinstance(e, ir.Name):
        return e.id == "scan"
    if isinstance(e, (list, tuple)):
        return any(_mentions_scan(x, skip) for x in e)
    fields = getattr(e, "__dataclass_fields__", None)
    return bool(fields) and any(_mentions_scan(getattr(e, f), skip) for f in fields if f != "span")


def _fmt(a) -> str:
    a = np.asarray(a).reshape(-1)
    return ", ".join(f"{x:g}" for x in a)


def promoted_params(program: ir.Program) -> list[tuple[str, ir.Param]]:
    """Free parameters of composed models left unbound at a top-level part: 'part.param'."""
    out = []
    for s in program.main.body:
        if isinstance(s, ir.Part) and isinstance(s.shape, ir.Call) and s.shape.func in program.models:
            callee = program.models[s.shape.func]
            given = {k.name for k in s.shape.kwargs} | {callee.params[i].name for i in range(len(s.shape.args))}
            out += [(f"{s.name}.{p.name}", p) for p in callee.params if p.name not in given and p.default is None]
    return out


def build_spec(program: ir.Program, scan: ScanInfo | None, sets: dict[str, list[float]],
               bounds: dict[str, tuple[list[float], list[float]]]) -> ParamSpec:
    ev = Evaluator(program, scan, {})
    decls = [(p.name, p) for p in program.main.params] + promoted_params(program)
    names = [n for n, _ in decls]
    for k in list(sets) + list(bounds):
        if k not in names:
            m = difflib.get_close_matches(k, names, n=1)
            raise UsageError(f"model {program.main.name} has no parameter '{k}'", field=f"--set/--bound {k}",
                             hint=(f"did you mean '{m[0]}'? " if m else "") + "parameters: " + ", ".join(names))
    params = []
    for name, p in decls:
        size = TYPE_SIZE[p.type]
        try:
            q = _declared(p, ev, name)
        except ModelError as e:
            if name in sets and "no scan" in e.message:  # value given: scan not needed
                q = Param(name, p.type, size, None, None, None, None)
            else:
                raise
        if name in bounds:
            for v in bounds[name]:
                given = np.asarray(v, float).reshape(-1).size
                if given not in (1, size):
                    raise UsageError(f"'{name}' is a {p.type}: give {size} value{'s' if size > 1 else ''} at each "
                                     f"end of the range, not {given}", field=f"--bound {name}")
            lo, hi = (np.asarray(_np(v, size)) for v in bounds[name])
            if p.type == "int":
                lo, hi = np.ceil(lo), np.floor(hi)
            if np.any(lo >= hi) and p.type != "int" or np.any(lo > hi):
                raise UsageError(f"empty or reversed range {_fmt(lo)} .. {_fmt(hi)}", field=f"--bound {name}")
            if p.type == "bool":
                raise UsageError("a bool parameter has no range", field=f"--bound {name}")
            q = replace(q, lo=lo, hi=hi, fixed=None)
        if name in sets:
            v = np.asarray(sets[name], float).reshape(-1)
            if v.size not in (1, size) or (v.size == 1 and size > 1):
                raise UsageError(f"'{name}' is a {p.type}: give {size} comma-separated values, not {v.size}",
                                 field=f"--set {name}")
            v = np.broadcast_to(v, (size,)).copy()
            if p.type == "int" and np.any(v != np.round(v)):
                raise UsageError(f"'{name}' is an integer, not {_fmt(v)}", field=f"--set {name}")
            q = replace(q, fixed=v)
        if not q.free and q.fixed is None and q.default is None:
            raise UsageError(f"parameter '{name}' has no value", field=name, hint=f"use --set {name}=VALUE")
        params.append(q)
    return ParamSpec(tuple(params))


def _int_ranges(spec: ParamSpec) -> dict[str, tuple[int, int]]:
    out = {}
    for p in spec.params:
        if p.type != "int":
            continue
        if p.free:
            out[p.name] = (int(p.lo[0]), int(p.hi[0]))
        else:
            v = int(round(float((p.fixed if p.fixed is not None else p.default)[0])))
            out[p.name] = (v, v)
    return out
