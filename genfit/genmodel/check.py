"""Semantic checks of the model IR: names, types, units (dimensions), bounds, model calls."""
from __future__ import annotations

import difflib
from genfit.diagnostics import ModelError
from genfit.genmodel import ir
from genfit.genmodel.builtins import (CONSTANTS, FUNCTIONS, PRIMITIVES, REQUIRED, SCAN_ATTRS,
                                      TRANSFORMS)
from genfit.genmodel.functions import function_type
from genfit.genmodel.types import BOOL, SHAPE, TRANSFORM, T, mul_dim as _mul_dim, same_dim as _same_dim
from genfit.genmodel.units import ANGLE, LENGTH, NONE, TYPE_DIMS, UNITS, dim_name

PARAM_TYPES = ("real", "length", "angle", "int", "bool", "vec2", "vec3", "pose")


def param_type(p: ir.Param) -> T:
    if p.type == "pose":  # position + rotation vector: used as a transform (`place * shape`)
        return TRANSFORM
    if p.type in ("vec2", "vec3"):
        return T("vec", int(p.type[-1]), LENGTH)
    if p.type == "bool":
        return BOOL
    return T("scalar", 1, TYPE_DIMS[p.type], p.type == "int")


def _arg_type(spec: str) -> T:
    return {"len": T("scalar", 1, LENGTH), "angle": T("scalar", 1, ANGLE),
            "real": T("scalar", 1, NONE), "point": T("vec", 3, LENGTH),
            "size2": T("vec", 2, LENGTH), "size3": T("vec", 3, LENGTH),
            "dir": T("vec", 3, None), "bool": BOOL, "file": T("str")}[spec]


def _suggest(name: str, options) -> str | None:
    m = difflib.get_close_matches(name, list(options), n=1)
    return f"did you mean '{m[0]}'?" if m else None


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
        if isinstance(e, (ir.List, ir.ListComp)):
            return self.list_type(e, env)
        if isinstance(e, ir.Index):
            t = self.expr(e.obj, env)
            it = self.expr(e.index, env)
            if t.kind == "list":
                if it.kind != "scalar" or not it.is_int:
                    raise ModelError("a list index must be an integer constant or loop variable", e.index.span)
                return t.elem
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
        if t.kind == "transform" and e.name == "at":
            return T("vec", 3, LENGTH)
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

    def list_type(self, e, env) -> T:
        if isinstance(e, ir.ListComp):
            lo, hi = const_value(e.start), const_value(e.stop)
            for node, v in ((e.start, lo), (e.stop, hi)):
                if v is None or v != int(v):
                    raise ModelError("the bounds of a list comprehension must be integer constants", node.span)
            if e.var in env:
                raise ModelError(f"'{e.var}' hides an earlier name", e.span)
            elem = self.expr(e.elem, {**env, e.var: T("scalar", 1, None, True)})
            if hi <= lo:
                raise ModelError(f"empty list: {int(lo)} .. {int(hi)}", e.span)
            return T("list", int(hi - lo), elem=elem)
        if not e.items:
            raise ModelError("empty list", e.span)
        types = [self.expr(i, env) for i in e.items]
        for node, t in zip(e.items[1:], types[1:]):
            a = types[0]
            if t.kind == a.kind == "list" and t.n != a.n:
                raise ModelError(f"the rows of a list must have one length: {a.n}, then {t.n}", node.span)
            if (t.kind, t.n) != (a.kind, a.n) or not _same_dim(t.dim, a.dim) or \
                    (a.kind == "list" and (t.elem is None) != (a.elem is None)):
                raise ModelError(f"list items must have one type: {a.describe()}, then {t.describe()}", node.span)
        return T("list", len(types), elem=types[0])

    def bspline(self, e: ir.Call, env) -> T:
        """bspline(net: [[point, ...], ...], udegree: 3, vdegree: 3): a rectangular net of at
        least 2 x 2 points; each degree a constant below its direction's count of points."""
        sig = [n for n, _, _ in PRIMITIVES["bspline"]]
        given = {sig[i]: a for i, a in enumerate(e.args)}
        for k in e.kwargs:
            if k.name not in sig:
                raise ModelError(f"'bspline' has no argument '{k.name}'", k.span,
                                 hint=_suggest(k.name, sig) or "arguments: " + ", ".join(sig))
            given[k.name] = k.value
        if "net" not in given:
            raise ModelError("'bspline' needs argument 'net' (a list of rows of control points)", e.span)
        net = self.expr(given["net"], env)
        if net.kind != "list" or net.elem.kind != "list" or net.elem.elem.kind != "vec" or net.elem.elem.n != 3:
            raise ModelError(f"a B-spline net must be a list of rows of vec3 points, not {net.describe()}",
                             given["net"].span, hint="e.g. [[vec3(i * 1 mm, j * 1 mm, 0) for j in 0 .. 4] for i in 0 .. 4]")
        if not _same_dim(net.elem.elem.dim, LENGTH):
            raise ModelError(f"control points must be lengths, not {dim_name(net.elem.elem.dim)}", given["net"].span)
        _rows_equal(given["net"])
        for name, count in (("udegree", net.n), ("vdegree", net.elem.n)):
            if count < 2:
                raise ModelError(f"a B-spline net needs at least 2 points in each direction, not {count}",
                                 given["net"].span)
            if name in given:
                d = const_value(given[name])
                if d is None or d != int(d) or not 1 <= d < count:
                    raise ModelError(f"'{name}' must be an integer constant from 1 to {count - 1} "
                                     f"(the net has {count} points in that direction)", given[name].span)
        return SHAPE

    def call(self, e: ir.Call, env) -> T:
        f = e.func
        if f == "bspline":
            return self.bspline(e, env)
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
        return function_type(e, f, args)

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
        if p.type == "pose":
            if p.lo is None or p.hi is not None or p.default is not None:
                raise ModelError(f"pose '{p.name}' takes the range of its position, e.g. 'in scan.box' "
                                 "(its rotation spans every orientation)", p.span,
                                 hint=f"fix it with --set {p.name}=x,y,z,rx,ry,rz or narrow it with --bound")
            bt = self.expr(p.lo, env)
            if bt.kind != "box" or bt.n != 3:
                raise ModelError(f"the position range of pose '{p.name}' must be a 3-d range such as scan.box, "
                                 f"not {bt.describe()}", p.lo.span)
            return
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


def _rows_equal(net) -> None:
    """A written-out net must be rectangular (comprehensions are by construction)."""
    if isinstance(net, ir.List):
        sizes = [len(r.items) if isinstance(r, ir.List) else None for r in net.items]
        known = [s for s in sizes if s is not None]
        if known and any(s != known[0] for s in known):
            raise ModelError(f"the rows of a B-spline net must have one length, not {known}", net.span)


def _src(e) -> str:
    s = e.span
    if s and s.source and s.end_column:
        return s.source.splitlines()[s.line - 1][s.column - 1:s.end_column - 1]
    return "..."


def check_model(model: ir.Model, models: dict[str, ir.Model]) -> None:
    """Raise ModelError at the first problem found in `model`."""
    Checker(model, models).run()
