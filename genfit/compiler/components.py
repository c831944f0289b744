"""A composed model's components: the models its top-level parts call (the temple's four
ColumnRow parts), each compiled on its own, so that the fitter can find their instances first
(fit.compose).

A component is compiled from its own declaration; an argument that passes one of the caller's
parameters unchanged (`base: base`) passes its value along where the caller's is fixed (set on
the command line, or declared with a value), so the component is fitted with what the user
fixed. Every other argument (an expression of free parameters) leaves the component's
parameter as the component declares it.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from genfit.genmodel import ir
from genfit.problem import FitProblem, ParamSpec, ScanInfo


@dataclass(frozen=True)
class Component:
    """The model `name`, called by the caller's parts `parts` (their labels start `part/`),
    compiled with `sets` passed along."""

    name: str
    parts: tuple[str, ...]
    sets: dict
    problem: FitProblem


def _calls(program: ir.Program) -> dict[str, list[ir.Part]]:
    """Callee name -> the main model's top-level parts whose shape is a call of it."""
    out: dict[str, list[ir.Part]] = {}
    for s in program.main.body:
        if isinstance(s, ir.Part) and isinstance(s.shape, ir.Call) and s.shape.func in program.models \
                and not s.index:
            out.setdefault(s.shape.func, []).append(s)
    return out


def _passed(program: ir.Program, spec: ParamSpec, parts: list[ir.Part]) -> dict:
    """The callee's parameters every call sets to the same fixed parameter of the caller, with
    that value: {callee param: [floats]}."""
    callee = program.models[parts[0].shape.func]
    names = [p.name for p in callee.params]
    caller = {p.name: p for p in spec.params}
    out: dict = {}
    for i, s in enumerate(parts):
        given = {names[k]: a for k, a in enumerate(s.shape.args) if k < len(names)}
        given.update({k.name: k.value for k in s.shape.kwargs})
        here = {}
        for name, e in given.items():
            if isinstance(e, ir.Name):
                p = caller.get(e.id)
                if p is not None and not p.free:
                    v = p.fixed if p.fixed is not None else p.default
                    if v is not None:
                        here[name] = [float(x) for x in np.asarray(v, float).reshape(-1)]
        out = here if i == 0 else {k: v for k, v in out.items() if here.get(k) == v}
    return out


def components(program: ir.Program, spec: ParamSpec, scan: ScanInfo | None, compile_fn, source_ref: str,
               origin) -> list[Component]:
    """The components of `program` (see module doc), each compiled by compile_fn(program, scan,
    sets, bounds, source_ref, origin); [] for a model that calls none."""
    out = []
    for name, parts in _calls(program).items():
        sets = _passed(program, spec, parts)
        sub = replace(program, main=program.models[name])
        problem = compile_fn(sub, scan, sets, {}, source_ref=f"{source_ref}:{name}", origin=origin)
        out.append(Component(name, tuple(s.name for s in parts), sets, problem))
    return out
