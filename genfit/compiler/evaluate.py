"""Evaluate a checked model at parameter values: expressions, loops (unrolled), parts.

Loops are unrolled to their largest possible trip count (from the integer parameters' bounds);
each unrolled part carries a mask, so the structure is static and `theta` alone is traced.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from genfit.compiler import frames
from genfit.compiler.affine import translational_loop
from genfit.compiler.kinds import LAYOUT, is_bspline, kind_name
from genfit.jaxcfg import jnp
from genfit.diagnostics import ModelError
from genfit.genmodel import ir
from genfit.genmodel.builtins import PRIMITIVES, REQUIRED, TRANSFORMS
from genfit.genmodel.units import UNITS
from genfit.problem import ScanInfo

_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class PartInst:
    """One primitive instance: kind, frame (R, t), packed parameters, activity mask, path, class."""

    kind: str
    R: Any
    t: Any
    p: Any
    mask: Any
    label: str = ""
    cls: str | None = None


@dataclass(frozen=True)
class PartArray:
    """Instances j = start .. stop-1 of one primitive, translated by t0 + j * dt (a `for` loop)."""

    kind: str
    R: Any
    t0: Any
    dt: Any
    p: Any
    start: Any
    stop: Any
    mask: Any


@dataclass(frozen=True)
class Transform:
    R: Any
    t: Any


class Box(tuple):
    """A range (lo, hi) used in parameter bounds."""


class Seq(tuple):
    """A list value of the language (`[a, b]`, `[e for i in 0 .. n]`); shapes are Python lists."""


class Evaluator:
    """Evaluates expressions of `program` with `scan` (may be None) and integer ranges `ranges`.

    ranges: name -> (lo, hi) static integer range of every integer parameter, used to unroll loops.
    """

    def __init__(self, program: ir.Program, scan: ScanInfo | None, ranges: dict[str, tuple[int, int]],
                 arrays: bool = False):
        self.program, self.scan, self.ranges = program, scan, ranges
        self.arrays = arrays  # compile translational loops to PartArrays (distance only, no labels)
        self.lock = threading.RLock()  # model_call swaps self.ranges: one walk at a time (fit.warm traces in a thread)

    # --- expressions ---
    def expr(self, e, env: dict[str, Any]):
        if isinstance(e, ir.Num):
            return e.value * (UNITS[e.unit][0] if e.unit else 1.0)
        if isinstance(e, ir.Bool):
            return 1.0 if e.value else 0.0
        if isinstance(e, ir.Str):
            return e.value
        if isinstance(e, ir.Name):
            if e.id in env:
                return env[e.id]
            if e.id in _AXES:
                return np.array(_AXES[e.id])  # a constant: its frames are numpy's (compiler.frames)
            if e.id == "pi":
                return math.pi
            raise ModelError(f"'{e.id}' cannot be used here", e.span,
                             hint="bounds and values of parameters may use constants and scan.* only")
        if isinstance(e, ir.Neg):
            return -self.expr(e.operand, env)
        if isinstance(e, ir.Attr):
            return self.attr(e, env)
        if isinstance(e, ir.List):
            return Seq(self.expr(i, env) for i in e.items)
        if isinstance(e, ir.ListComp):
            lo, hi = int(self.expr(e.start, {})), int(self.expr(e.stop, {}))
            return Seq(self.expr(e.elem, {**env, e.var: k}) for k in range(lo, hi))
        if isinstance(e, ir.Index):
            v, i = self.expr(e.obj, env), self.expr(e.index, env)
            return v[int(i)] if isinstance(i, (int, float)) else jnp.take(v, jnp.round(i).astype(int))
        if isinstance(e, ir.BinOp):
            return self.binop(e, env)
        if isinstance(e, ir.Call):
            return self.call(e, env)
        raise ModelError(f"cannot evaluate {type(e).__name__}", getattr(e, "span", None))

    def attr(self, e: ir.Attr, env):
        if isinstance(e.obj, ir.Name) and e.obj.id == "scan" and "scan" not in env:
            s = self.scan
            if s is None:
                raise ModelError(f"scan.{e.name} is needed here but there is no scan", e.span,
                                 hint="give a value on the command line with --set")
            lo, hi = jnp.array(s.lo), jnp.array(s.hi)
            axes = {"x": 0, "y": 1, "z": 2}
            if e.name == "xy":
                return Box((lo[:2], hi[:2]))
            if e.name == "box":
                return Box((lo, hi))
            if e.name in axes:
                return Box((lo[axes[e.name]:axes[e.name] + 1], hi[axes[e.name]:axes[e.name] + 1]))
            if e.name[1:] in ("min", "max"):
                return float((s.lo if e.name.endswith("min") else s.hi)[axes[e.name[0]]])
            if e.name == "diag":
                return s.diag
            if e.name == "center":
                return jnp.array(s.center)
            if e.name == "size":
                return hi - lo
        v = self.expr(e.obj, env)
        if isinstance(v, Transform) and e.name == "at":
            return v.t
        if e.name == "xy":
            return v[:2]
        return v[{"x": 0, "y": 1, "z": 2}[e.name]]

    def binop(self, e: ir.BinOp, env):
        a, b = self.expr(e.left, env), self.expr(e.right, env)
        if e.op == "+":
            return a + b
        if e.op == "-":
            return a - b
        if e.op == "/":
            return a / b
        if e.op == "^":
            return a ** b
        if isinstance(a, Transform):
            if isinstance(b, Transform):
                r, t = frames.compose((a.R, a.t), (b.R, b.t))
                return Transform(r, t)
            if isinstance(b, list):
                return [replace(p, **dict(zip(("R", "t"), frames.compose((a.R, a.t), (p.R, p.t)))))
                        for p in b]
            return a.R @ b + a.t
        return a * b

    def call(self, e: ir.Call, env):
        f = e.func
        if f in PRIMITIVES or f in TRANSFORMS:
            kw = self.bind(e, [(n, d) for n, _, d in (PRIMITIVES.get(f) or TRANSFORMS[f])], env)
            if f == "mesh":
                return make_mesh(kw, self.program.file, e)
            return make_primitive(f, kw) if f in PRIMITIVES else make_transform(f, kw)
        if f in self.program.models:
            return self.model_call(e, env)
        args = [self.expr(a, env) for a in e.args]
        return call_function(f, args)

    def bind(self, e: ir.Call, sig, env) -> dict[str, Any]:
        given = {sig[i][0]: a for i, a in enumerate(e.args)}
        given.update({k.name: k.value for k in e.kwargs})
        out = {}
        for name, dflt in sig:
            if name in given:
                out[name] = self.expr(given[name], env)
            elif dflt is not REQUIRED:
                out[name] = jnp.array(dflt) if isinstance(dflt, tuple) else float(dflt)
        return out

    def model_call(self, e: ir.Call, env):
        callee = self.program.models[e.func]
        given = {k.name: k.value for k in e.kwargs}
        given.update({callee.params[i].name: a for i, a in enumerate(e.args)})
        sub_env: dict[str, Any] = {}
        prefix = env.get("__part__", e.func)
        for p in callee.params:
            if p.name in given:
                sub_env[p.name] = self.expr(given[p.name], env)
            elif f"{prefix}.{p.name}" in env:  # promoted free parameter of the caller
                sub_env[p.name] = env[f"{prefix}.{p.name}"]
            elif p.default is not None:
                sub_env[p.name] = self.expr(p.default, {})
            else:
                raise ModelError(f"'{e.func}' needs argument '{p.name}' here", e.span)
        callee_ranges = {}
        for p in callee.params:
            if p.type != "int":
                continue
            if p.name in given:
                callee_ranges[p.name] = self.static_range(given[p.name], env)
            elif f"{prefix}.{p.name}" in self.ranges:
                callee_ranges[p.name] = self.ranges[f"{prefix}.{p.name}"]
        saved, self.ranges = self.ranges, callee_ranges
        try:
            return self.body(callee.body, sub_env, True, callee)
        finally:
            self.ranges = saved

    # --- statements ---
    def body(self, stmts, env, mask, model: ir.Model) -> list[PartInst]:
        env = dict(env)
        out: list[PartInst] = []
        for s in stmts:
            if isinstance(s, ir.Let):
                env[s.name] = self.expr(s.value, env)
            elif isinstance(s, ir.For) and self.arrays and translational_loop(s):
                start, stop = self.expr(s.start, env), self.expr(s.stop, env)
                p0 = self.body(s.body, {**env, s.var: 0}, True, model)
                p1 = self.body(s.body, {**env, s.var: 1}, True, model)
                out += [PartArray(a.kind, a.R, a.t, b.t - a.t, a.p, start, stop, mask) for a, b in zip(p0, p1)]
            elif isinstance(s, ir.For):
                lo_s, _ = self.static_range(s.start, env)
                _, hi_s = self.static_range(s.stop, env)
                start, stop = self.expr(s.start, env), self.expr(s.stop, env)
                for i in range(int(lo_s), int(hi_s)):
                    m = (i >= start) & (i < stop) if not _static(start, stop) else (start <= i < stop)
                    out += self.body(s.body, {**env, s.var: i}, _and(mask, m), model)
            elif isinstance(s, ir.Part):
                out += self.part(s, env, mask, model)
        return out

    def part(self, s: ir.Part, env, mask, model: ir.Model) -> list[PartInst]:
        idx = "".join(f"[{int(self.expr(i, env))}]" for i in s.index)
        label = s.name + idx
        shapes = self.expr(s.shape, {**env, "__part__": s.name})
        multi = len(shapes) > 1 or any(getattr(p, "label", "") for p in shapes)
        out = []
        for k, p in enumerate(shapes):
            if isinstance(p, PartArray):  # a composed model's loop, lowered for the distance only
                out.append(replace(p, mask=_and(mask, p.mask)))
                continue
            sub = label + "/" + (p.label or str(k)) if multi else label
            cls = s.cls or p.cls or model.cls or ("FreeformSurface" if is_bspline(p.kind) else p.kind.capitalize())
            if multi and p.cls:
                cls = p.cls
            out.append(replace(p, label=sub, cls=cls, mask=_and(mask, p.mask)))
        return out

    def static_range(self, e, env) -> tuple[float, float]:
        """Interval of an integer expression over the integer parameters' ranges."""
        if isinstance(e, ir.Num):
            return e.value, e.value
        if isinstance(e, ir.Name):
            if e.id in self.ranges:
                return self.ranges[e.id]
            v = env.get(e.id)
            if isinstance(v, (int, float)):
                return v, v
            raise ModelError(f"loop bound '{e.id}' must be an integer parameter or constant", e.span)
        if isinstance(e, ir.Neg):
            lo, hi = self.static_range(e.operand, env)
            return -hi, -lo
        if isinstance(e, ir.BinOp) and e.op in "+-*":
            a, b = self.static_range(e.left, env), self.static_range(e.right, env)
            if e.op == "+":
                return a[0] + b[0], a[1] + b[1]
            if e.op == "-":
                return a[0] - b[1], a[1] - b[0]
            c = [x * y for x in a for y in b]
            return min(c), max(c)
        raise ModelError("loop bounds must be integer parameters, constants, + - or *", e.span)

    def model_parts(self, values: dict[str, Any]) -> list[PartInst]:
        with self.lock:
            return self.body(self.program.main.body, values, True, self.program.main)


def _static(*vals) -> bool:
    return all(isinstance(v, (int, float)) for v in vals)


def _and(a, b):
    if a is True:
        return b
    if b is True:
        return a
    return jnp.logical_and(a, b)


def call_function(f: str, a: list):
    if f in ("sin", "cos", "tan", "asin", "acos", "atan", "sqrt", "abs", "floor", "round"):
        return {"asin": jnp.arcsin, "acos": jnp.arccos, "atan": jnp.arctan, "abs": jnp.abs}.get(
            f, getattr(jnp, f))(a[0])
    if f == "atan2":
        return jnp.arctan2(a[0], a[1])
    if f in ("min", "max"):
        out = a[0]
        for v in a[1:]:
            out = (jnp.minimum if f == "min" else jnp.maximum)(out, v)
        return out
    if f == "clamp":
        return jnp.clip(a[0], a[1], a[2])
    if f == "lerp":
        return a[0] + (a[1] - a[0]) * a[2]
    if f == "vec2":
        return jnp.stack([jnp.asarray(a[0], float), jnp.asarray(a[1], float)])
    if f == "vec3":
        if len(a) == 2:
            return jnp.concatenate([jnp.asarray(a[0], float), jnp.reshape(jnp.asarray(a[1], float), (1,))])
        return jnp.stack([jnp.asarray(v, float) for v in a])
    if f == "norm":
        return jnp.sqrt(jnp.sum(a[0] ** 2))
    if f == "normalize":
        return frames.normalize(a[0])
    if f == "dot":
        return jnp.dot(a[0], a[1])
    if f == "cross":
        return jnp.cross(a[0], a[1])
    if f == "union":
        return [p for shapes in a for p in shapes]
    raise KeyError(f)


def make_transform(kind: str, kw) -> Transform:
    if kind == "translate":
        return Transform(jnp.eye(3), jnp.asarray(kw["by"], float))
    if kind == "rotate":
        return Transform(frames.rot_axis(kw["axis"], kw["angle"]), jnp.zeros(3))
    return Transform(frames.rot_ypr(kw["yaw"], kw["pitch"], kw["roll"]), jnp.asarray(kw["at"], float))


def make_bspline(kw) -> list[PartInst]:
    """The net, in a frame at its centroid (small local coordinates, whatever the scan's offset)."""
    rows = [jnp.stack([jnp.asarray(pt, float) for pt in row]) for row in kw["net"]]
    net = jnp.stack(rows)
    nu, nv = int(net.shape[0]), int(net.shape[1])
    du, dv = min(int(kw.get("udegree", 3)), nu - 1), min(int(kw.get("vdegree", 3)), nv - 1)
    t = jnp.mean(net.reshape(-1, 3), axis=0)
    return [PartInst(kind_name(du, dv, nu, nv), jnp.eye(3), t, (net - t).reshape(-1), True)]


def make_mesh(kw, model_file: str, e: ir.Call) -> list[PartInst]:
    """A rigid mesh (compiler.mesh), its path relative to the model's file; the frame at the
    vertices' centroid. A file that cannot serve is reported at the call."""
    from pathlib import Path

    from genfit.compiler import mesh
    from genfit.diagnostics import InputError
    path = Path(str(kw["file"])).expanduser()
    if not path.is_absolute() and model_file and not model_file.startswith("stdlib:"):
        path = Path(model_file).resolve().parent / path
    unit = float(kw["unit"])
    if not unit > 0:
        raise ModelError(f"a mesh's unit must be a positive length, not {unit} m", e.span)
    try:
        kind = mesh.load(str(path), unit)
    except InputError as err:
        raise ModelError(f"mesh file {path}: {err.message}", e.span, hint=err.hint) from None
    return [PartInst(kind, jnp.eye(3), jnp.asarray(mesh.get(kind).center, float), jnp.zeros(0), True)]


def make_primitive(kind: str, kw) -> list[PartInst]:
    """Keyword arguments (SI) -> one PartInst in its canonical local frame."""
    if kind == "bspline":
        return make_bspline(kw)
    if kind == "plane":
        R, t = frames.frame_from_z(kw["normal"]), kw["point"]
    elif kind in ("rectangle", "box"):
        R, t = frames.frame_zx(kw["normal"], kw["xdir"]), kw["center"]
    elif kind == "disc":
        R, t = frames.frame_from_z(kw["normal"]), kw["center"]
    elif kind in ("cylinder", "cone", "torus"):
        R, t = frames.frame_from_z(kw["axis"]), kw.get("base", kw.get("center"))
    else:  # sphere
        R, t = jnp.eye(3), kw["center"]
    vals = {"sx": None, "sy": None, "sz": None}
    if "size" in kw:
        s = jnp.asarray(kw["size"], float)
        vals.update(sx=s[0], sy=s[1], sz=s[2] if s.shape[0] > 2 else 0.0)
    vals.update({k: v for k, v in kw.items() if k not in ("size",)})
    p = jnp.stack([jnp.asarray(vals[n], float) for n in LAYOUT[kind]]) if LAYOUT[kind] else jnp.zeros(0)
    return [PartInst(kind, R, jnp.asarray(t, float), p, True)]
