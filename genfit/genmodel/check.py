"""Semantic checks of the model IR: names, types, units (dimensions), bounds, model calls."""
from __future__ import annotations

import difflib
from dataclasses import dataclass

from genfit.diagnostics import ModelError
from genfit.genmodel import ir
from genfit.genmodel.builtins import (CONSTANTS, FUNCTIONS, PRIMITIVES, REQUIRED, SCAN_ATTRS,
                                      TRANSFORMS)
from genfit.genmodel.units import ANGLE, LENGTH, NONE, TYPE_DIMS, UNITS, dim_name

PARAM_TYPES = ("real", "length", "angle", "int", "bool", "vec2", "vec3")


@dataclass(frozen=True)
class T:
    """A static type: kind in scalar/vec/box/transform/shape/str/bool; dim None = bare number."""

    kind: str
    n: int = 1
    dim: tuple[int, int] | None = NONE
    is_int: bool = False

    def describe(self) -> str:
        if self.kind == "scalar":
            return "an integer" if self.is_int else dim_name(self.dim)
        if self.kind == "vec":
            return f"a vec{self.n}" + ("" if self.dim in (None, NONE) else f" of {dim_name(self.dim)}s")
        if self.kind == "box":
            return f"a {self.n}-d range"
        return {"transform": "a transform", "shape": "a shape", "str": "a string",
                "bool": "a boolean"}[self.kind]


SHAPE, TRANSFORM, BOOL = T("shape"), T("transform"), T("bool")


def param_type(p: ir.Param) -> T:
    if p.type in ("vec2", "vec3"):
        return T("vec", int(p.type[-1]), LENGTH)
    if p.type == "bool":
        return BOOL
    return T("scalar", 1, TYPE_DIMS[p.type], p.type == "int")


def _arg_type(spec: str) -> T:
    return {"len": T("scalar", 1, LENGTH), "angle": T("scalar", 1, ANGLE),
            "real": T("scalar", 1, NONE), "point": T("vec", 3, LENGTH),
            "size2": T("vec", 2, LENGTH), "size3": T("vec", 3, LENGTH),
            "dir": T("vec", 3, None), "bool": BOOL}[spec]


def _same_dim(a, b) -> bool:
    return a is None or b is None or tuple(a) == tuple(b)


def _suggest(name: str, options) -> str | None:
    m = difflib.get_close_matches(name, list(options), n=1)
    return f"did you mean '{m[0]}'?" if m else None


def _mul_dim(a, b, sign=1):
    if a is None and b is None:
        return None
    a, b = a or NONE, b or NONE
    return (a[0] + sign * b[0], a[1] + sign * b[1])


def const_value(e) -> float | None:
    """Fold a scan-free scalar constant to its SI value (None when not constant)."""
    if isinstance(e, ir.Num):
        return e.value * (UNITS[e.unit][0] if e.unit else 1.0)
    if isinstance(e, ir.Neg):
        v = const_value(e.operand)
        return None if v is None else -v
    if isinstance(e, ir.BinOp):
        a, b = const_value(e.left), const_value(e.right)
        if a is None or b is None:
            return None
        try:
            return {"+": a + b, "-": a - b, "*": a * b, "/": a / b if b else None,
                    "^": a ** b}[e.op]
        except (OverflowError, ZeroDivisionError, TypeError):
            return None
    return None


class Checker:
    """Checks one model against the models it may call (already checked or being checked)."""

    def __init__(self, model: ir.Model, models: dict[str, ir.Model]):
        self.model, self.models = model, models

    # --- expressions -------------------------------------------------------------------------
    def expr(self, e, env: dict[str, T]) -> T:
        if isinstance(e, ir.Num):
            if e.unit:
                return T("scalar", 1, UNITS[e.unit][1])
            return T("scalar", 1, None, e.is_int)
        if isinstance(e, ir.Str):
            return T("str")
        if isinstance(e, ir.Bool):
            return BOOL
        if isinstance(e, ir.Name):
            if e.id in env:
                return env[e.id]
            if e.id in CONSTANTS:
                return _arg_type(CONSTANTS[e.id])
            if e.id == "scan":
                raise ModelError("'scan' needs an attribute, e.g. scan.xy or scan.zmin", e.span)
            raise ModelError(f"unknown name '{e.id}'", e.span, hint=_suggest(e.id, list(env) + list(CONSTANTS)))
        if isinstance(e, ir.Neg):
            t = self.expr(e.operand, env)
            if t.kind not in ("scalar", "vec"):
                raise ModelError(f"cannot negate {t.describe()}", e.span)
            return t
        if isinstance(e, ir.Attr):
            return self.attr(e, env)
        if isinstance(e, ir.Index):
            t = self.expr(e.obj, env)
            it = self.expr(e.index, env)
            if t.kind != "vec":
                raise ModelError(f"cannot index {t.describe()}", e.span)
            if it.kind != "scalar" or not (it.is_int or it.dim is None):
                raise ModelError("an index must be an integer", e.index.span)
            return T("scalar", 1, t.dim)
        if isinstance(e, ir.BinOp):
            return self.binop(e, env)
        if isinstance(e, ir.Call):
            return self.call(e, env)
        raise ModelError(f"unsupported expression {type(e).__name__}", getattr(e, "span", None))

    def attr(self, e: ir.Attr, env) -> T:
        if isinstance(e.obj, ir.Name) and e.obj.id == "scan" and "scan" not in env:
            if e.name not in SCAN_ATTRS:
                raise ModelError(f"unknown scan attribute 'scan.{e.name}'", e.span,
                                 hint=_suggest(e.name, SCAN_ATTRS) or "known: " + ", ".join(SCAN_ATTRS))
            kind, n = SCAN_ATTRS[e.name]
            return T("box", n, LENGTH) if kind == "box" else _arg_type(kind)
        t = self.expr(e.obj, env)
        comps = {"x": 0, "y": 1, "z": 2}
        if t.kind == "vec" and e.name in comps and comps[e.name] < t.n:
            return T("scalar", 1, t.dim)
        if t.kind == "vec" and e.name == "xy" and t.n == 3:
            return T("vec", 2, t.dim)
        raise ModelError(f"{t.describe()} has no attribute '{e.name}'", e.span)

    def binop(self, e: ir.BinOp, env) -> T:
        a, b = self.expr(e.left, env), self.expr(e.right, env)
        op = e.op
        if op in "+-":
            if a.kind != b.kind or a.n != b.n or a.kind not in ("scalar", "vec"):
                raise ModelError(f"cannot {'add' if op == '+' else 'subtract'} {b.describe()} "
                                 f"{'to' if op == '+' else 'from'} {a.describe()}", e.span)
            if not _same_dim(a.dim, b.dim):
                raise ModelError(f"unit mismatch: {dim_name(a.dim)} {op} {dim_name(b.dim)}", e.span)
            return T(a.kind, a.n, a.dim if a.dim is not None else b.dim, a.is_int and b.is_int)
        if op == "*":
            if a.kind == "transform" and b.kind in ("shape", "transform"):
                return b
            if a.kind == "transform" and b.kind == "vec" and b.n == 3:
                return b
            if a.kind == "scalar" and b.kind in ("scalar", "vec"):
                return T(b.kind, b.n, _mul_dim(a.dim, b.dim), a.is_int and b.is_int)
            if a.kind == "vec" and b.kind == "scalar":
                return T("vec", a.n, _mul_dim(a.dim, b.dim))
            raise ModelError(f"cannot multiply {a.describe()} by {b.describe()}", e.span,
                             hint="use dot(a, b) or cross(a, b) for vectors" if a.kind == b.kind == "vec" else None)
        if op == "/":
            if b.kind != "scalar" or a.kind not in ("scalar", "vec"):
                raise ModelError(f"cannot divide {a.describe()} by {b.describe()}", e.span)
            return T(a.kind, a.n, _mul_dim(a.dim, b.dim, -1))
        if op == "^":
            if a.kind != "scalar" or b.kind != "scalar":
                raise ModelError("'^' needs numbers on both sides", e.span)
            if a.dim not in (None, NONE):
                k = const_value(e.right)
                if k is None or k != int(k):
                    raise ModelError(f"{dim_name(a.dim)} can only be raised to a constant integer power", e.span)
                return T("scalar", 1, (a.dim[0] * int(k), a.dim[1] * int(k)))
            return T("scalar", 1, a.dim)
        raise ModelError(f"unknown operator '{op}'", e.span)

    def call(self, e: ir.Call, env) -> T:
        f = e.func
        if f in PRIMITIVES or f in TRANSFORMS:
            sig = PRIMITIVES.get(f) or TRANSFORMS[f]
            self.bind(e, [(n, _arg_type(s), d is not REQUIRED) for n, s, d in sig], env, f)
            return SHAPE if f in PRIMITIVES else TRANSFORM
        if f in self.models:
            return self.model_call(e, env)
        if f not in FUNCTIONS:
            raise ModelError(f"unknown function or model '{f}'", e.span,
                             hint=_suggest(f, list(FUNCTIONS) + list(PRIMITIVES) + list(TRANSFORMS) + list(self.models))
                             or "models from other files need a 'use' line")
        if e.kwargs:
            raise ModelError(f"'{f}' takes positional arguments only", e.kwargs[0].span)
        args = [self.expr(a, env) for a in e.args]
        return self.function(e, f, args)

    def function(self, e: ir.Call, f: str, args: list[T]) -> T:
        def need(n):
            if len(args) != n:
                raise ModelError(f"'{f}' takes {n} argument{'s' if n != 1 else ''}, got {len(args)}", e.span)

        def scalar(i):
            if args[i].kind != "scalar":
                raise ModelError(f"argument {i + 1} of '{f}' must be a number, not {args[i].describe()}",
                                 e.args[i].span)
            return args[i]

        if f in ("sin", "cos", "tan"):
            need(1)
            if scalar(0).dim not in (None, NONE, ANGLE):
                raise ModelError(f"'{f}' needs an angle, not {dim_name(args[0].dim)}", e.args[0].span)
            return T("scalar", 1, NONE)
        if f in ("asin", "acos", "atan"):
            need(1)
            scalar(0)
            return T("scalar", 1, ANGLE)
        if f == "atan2":
            need(2)
            if not _same_dim(scalar(0).dim, scalar(1).dim):
                raise ModelError("unit mismatch in atan2", e.span)
            return T("scalar", 1, ANGLE)
        if f == "sqrt":
            need(1)
            d = scalar(0).dim
            if d not in (None, NONE) and (d[0] % 2 or d[1] % 2):
                raise ModelError(f"square root of {dim_name(d)}", e.span)
            return T("scalar", 1, None if d is None else (d[0] // 2, d[1] // 2))
        if f in ("abs", "floor", "round"):
            need(1)
            t = scalar(0)
            return T("scalar", 1, t.dim, t.is_int or f != "abs")
        if f in ("min", "max"):
            if len(args) < 2:
                raise ModelError(f"'{f}' takes at least 2 arguments", e.span)
            for i in range(len(args)):
                scalar(i)
                if not _same_dim(args[0].dim, args[i].dim):
                    raise ModelError(f"unit mismatch in '{f}'", e.args[i].span)
            return T("scalar", 1, next((a.dim for a in args if a.dim is not None), None),
                     all(a.is_int for a in args))
        if f == "clamp":
            need(3)
            for i in range(3):
                scalar(i)
                if not _same_dim(args[0].dim, args[i].dim):
                    raise ModelError("unit mismatch in 'clamp'", e.args[i].span)
            return T("scalar", 1, next((a.dim for a in args if a.dim is not None), None))
        if f == "lerp":
            need(3)
            a, b, t = args
            if a.kind != b.kind or a.n != b.n or not _same_dim(a.dim, b.dim):
                raise ModelError(f"lerp between {a.describe()} and {b.describe()}", e.span)
            if scalar(2).dim not in (None, NONE):
                raise ModelError("lerp's third argument must be dimensionless", e.args[2].span)
            return a
        if f == "vec2":
            need(2)
            if not _same_dim(scalar(0).dim, scalar(1).dim):
                raise ModelError("unit mismatch between vec2 components", e.span)
            return T("vec", 2, args[0].dim if args[0].dim is not None else args[1].dim)
        if f == "vec3":
            if len(args) == 2 and args[0].kind == "vec" and args[0].n == 2:
                scalar(1)
                if not _same_dim(args[0].dim, args[1].dim):
                    raise ModelError("unit mismatch between vec3 components", e.span)
                return T("vec", 3, args[0].dim if args[0].dim is not None else args[1].dim)
            need(3)
            dims = [scalar(i).dim for i in range(3)]
            known = [d for d in dims if d is not None]
            if any(d != known[0] for d in known):
                raise ModelError("unit mismatch between vec3 components", e.span)
            return T("vec", 3, known[0] if known else None)
        if f in ("norm", "normalize"):
            need(1)
            if args[0].kind != "vec":
                raise ModelError(f"'{f}' needs a vector", e.args[0].span)
            return T("scalar", 1, args[0].dim) if f == "norm" else T("vec", args[0].n, NONE)
        if f in ("dot", "cross"):
            need(2)
            if args[0].kind != "vec" or args[1].kind != "vec" or args[0].n != args[1].n:
                raise ModelError(f"'{f}' needs two vectors of one size", e.span)
            if f == "cross" and args[0].n != 3:
                raise ModelError("cross needs vec3s", e.span)
            d = _mul_dim(args[0].dim, args[1].dim)
            return T("scalar", 1, d) if f == "dot" else T("vec", 3, d)
        if f == "union":
            if not args or any(a.kind != "shape" for a in args):
                raise ModelError("union takes one or more shapes", e.span)
            return SHAPE
        raise ModelError(f"unknown function '{f}'", e.span)

    def bind(self, e: ir.Call, sig: list[tuple[str, T, bool]], env, what: str) -> None:
        names = [n for n, _, _ in sig]
        if len(e.args) > len(sig):
            raise ModelError(f"'{what}' takes at most {len(sig)} positional arguments", e.args[len(sig)].span)
        given = {names[i]: a for i, a in enumerate(e.args)}
        for k in e.kwargs:
            if k.name not in names:
                raise ModelError(f"'{what}' has no argument '{k.name}'", k.span,
                                 hint=_suggest(k.name, names) or "arguments: " + ", ".join(names))
            if k.name in given:
                raise ModelError(f"argument '{k.name}' given twice", k.span)
            given[k.name] = k.value
        for n, want, optional in sig:
            if n not in given:
                if not optional:
                    raise ModelError(f"'{what}' needs argument '{n}'", e.span)
                continue
            got = self.expr(given[n], env)
            self.expect(got, want, given[n], f"argument '{n}' of '{what}'")

    def expect(self, got: T, want: T, node, what: str) -> None:
        span = getattr(node, "span", None)
        if got.kind != want.kind or (got.kind == "vec" and got.n != want.n):
            raise ModelError(f"{what} must be {want.describe()}, not {got.describe()}", span)
        if want.dim is not None and not _same_dim(got.dim, want.dim):
            raise ModelError(f"unit mismatch: {what} must be {dim_name(want.dim)}, "
                             f"not {dim_name(got.dim)}", span)
        if want.is_int and got.kind == "scalar" and not (got.is_int or got.dim is None):
            raise ModelError(f"{what} must be an integer", span)

    def model_call(self, e: ir.Call, env) -> T:
        callee = self.models[e.func]
        sig = [(p.name, param_type(p), p.default is not None or p.free) for p in callee.params]
        self.bind(e, sig, env, e.func)
        return SHAPE

    # --- statements --------------------------------------------------------------------------
    def param(self, p: ir.Param, env: dict[str, T]) -> None:
        if p.type not in PARAM_TYPES:
            raise ModelError(f"unknown parameter type '{p.type}'", p.type_span,
                             hint=_suggest(p.type, PARAM_TYPES) or "types: " + ", ".join(PARAM_TYPES))
        t = param_type(p)
        if p.lo is None and p.default is None:
            raise ModelError(f"parameter '{p.name}' needs bounds ('in lo .. hi') or a value ('= v')", p.span)
        if p.lo is not None:
            if t.kind == "bool":
                raise ModelError("a bool parameter cannot have bounds", p.lo.span)
            self.bound(p, t, env)
        if p.default is not None:
            self.expect(self.expr(p.default, env), t, p.default, f"the value of '{p.name}'")

    def bound(self, p: ir.Param, t: T, env) -> None:
        lo_t = self.expr(p.lo, env)
        if p.hi is None:
            if lo_t.kind != "box" or lo_t.n != t.n:
                raise ModelError(f"bounds of '{p.name}' must be 'lo .. hi' or a {t.n}-d range such as "
                                 f"{'scan.xy' if t.n == 2 else 'scan.box' if t.n == 3 else 'scan.z'}, "
                                 f"not {lo_t.describe()}", p.lo.span)
            return
        hi_t = self.expr(p.hi, env)
        for node, bt in ((p.lo, lo_t), (p.hi, hi_t)):
            want = t if bt.kind != "scalar" or t.kind == "scalar" else T("scalar", 1, t.dim)
            self.expect(bt, want, node, f"a bound of '{p.name}'")
        lo, hi = const_value(p.lo), const_value(p.hi)
        if p.type == "int":
            for node, v in ((p.lo, lo), (p.hi, hi)):
                if isinstance(node, ir.Num) and node.unit:
                    raise ModelError(f"bounds of integer '{p.name}' take no unit", node.span)
                if v is not None and v != int(v):
                    raise ModelError(f"bound {v:g} of integer parameter '{p.name}' is not an integer", node.span)
        if lo is not None and hi is not None:
            if lo > hi:
                raise ModelError(f"reversed bounds for '{p.name}': lower {lo:g} is above upper {hi:g}",
                                 p.lo.span, hint=f"write 'in {_src(p.hi)} .. {_src(p.lo)}'")
            if lo == hi:
                raise ModelError(f"empty bounds for '{p.name}': {lo:g} .. {hi:g}", p.lo.span,
                                 hint=f"fix the value instead: 'param {p.name} : {p.type} = {_src(p.lo)}'")

    def body(self, stmts, env: dict[str, T], loop_vars: frozenset[str]) -> None:
        env = dict(env)
        for s in stmts:
            if isinstance(s, ir.Let):
                if s.name in env:
                    raise ModelError(f"'{s.name}' is already defined", s.span)
                env[s.name] = self.expr(s.value, env)
            elif isinstance(s, ir.For):
                for b in (s.start, s.stop):
                    bt = self.expr(b, env)
                    if bt.kind != "scalar" or not (bt.is_int or bt.dim is None):
                        raise ModelError("loop bounds must be integers", b.span)
                if s.var in env:
                    raise ModelError(f"loop variable '{s.var}' hides an earlier name", s.span)
                self.body(s.body, {**env, s.var: T("scalar", 1, None, True)}, loop_vars | {s.var})
            elif isinstance(s, ir.Part):
                for ix in s.index:
                    it = self.expr(ix, env)
                    if it.kind != "scalar" or not it.is_int:
                        raise ModelError("a part index must be an integer (a loop variable)", ix.span)
                if not s.index and loop_vars:
                    raise ModelError(f"part '{s.name}' inside a loop needs an index, e.g. "
                                     f"{s.name}[{sorted(loop_vars)[0]}]", s.span)
                st = self.expr(s.shape, env)
                if st.kind != "shape":
                    raise ModelError(f"part '{s.name}' must be a shape, not {st.describe()}", s.shape.span)

    def run(self) -> None:
        env: dict[str, T] = {}
        for p in self.model.params:
            if p.name in env:
                raise ModelError(f"parameter '{p.name}' declared twice", p.span)
            self.param(p, env)
            env[p.name] = param_type(p)
        if not any(isinstance(s, (ir.Part, ir.For)) for s in self.model.body):
            raise ModelError(f"model '{self.model.name}' has no parts", self.model.span)
        self.body(self.model.body, env, frozenset())
        for m in self.model.meta:
            self.expr(m.value, env)
        for r in self.model.requires:
            a, b = self.expr(r.left, env), self.expr(r.right, env)
            if a.kind != "scalar" or b.kind != "scalar":
                raise ModelError("'require' compares two numbers", r.span)
            if not _same_dim(a.dim, b.dim):
                raise ModelError(f"unit mismatch in 'require': {dim_name(a.dim)} {r.op} {dim_name(b.dim)}", r.span)


def _src(e) -> str:
    s = e.span
    if s and s.source and s.end_column:
        return s.source.splitlines()[s.line - 1][s.column - 1:s.end_column - 1]
    return "..."


def check_model(model: ir.Model, models: dict[str, ir.Model]) -> None:
    """Raise ModelError at the first problem found in `model`."""
    Checker(model, models).run()
