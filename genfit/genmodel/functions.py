"""Typing rules of the language's built-in functions (sin, lerp, vec3, dot, union, ...)."""
from __future__ import annotations

from genfit.diagnostics import ModelError
from genfit.genmodel import ir
from genfit.genmodel.types import SHAPE, T, mul_dim, same_dim
from genfit.genmodel.units import ANGLE, NONE, dim_name


def function_type(e: ir.Call, f: str, args: list[T]) -> T:
    """The result type of built-in function `f` applied to arguments of types `args`."""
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
        if not same_dim(scalar(0).dim, scalar(1).dim):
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
            if not same_dim(args[0].dim, args[i].dim):
                raise ModelError(f"unit mismatch in '{f}'", e.args[i].span)
        return T("scalar", 1, next((a.dim for a in args if a.dim is not None), None),
                 all(a.is_int for a in args))
    if f == "clamp":
        need(3)
        for i in range(3):
            scalar(i)
            if not same_dim(args[0].dim, args[i].dim):
                raise ModelError("unit mismatch in 'clamp'", e.args[i].span)
        return T("scalar", 1, next((a.dim for a in args if a.dim is not None), None))
    if f == "lerp":
        need(3)
        a, b, t = args
        if a.kind != b.kind or a.n != b.n or not same_dim(a.dim, b.dim):
            raise ModelError(f"lerp between {a.describe()} and {b.describe()}", e.span)
        if scalar(2).dim not in (None, NONE):
            raise ModelError("lerp's third argument must be dimensionless", e.args[2].span)
        return a
    if f == "vec2":
        need(2)
        if not same_dim(scalar(0).dim, scalar(1).dim):
            raise ModelError("unit mismatch between vec2 components", e.span)
        return T("vec", 2, args[0].dim if args[0].dim is not None else args[1].dim)
    if f == "vec3":
        if len(args) == 2 and args[0].kind == "vec" and args[0].n == 2:
            scalar(1)
            if not same_dim(args[0].dim, args[1].dim):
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
        d = mul_dim(args[0].dim, args[1].dim)
        return T("scalar", 1, d) if f == "dot" else T("vec", 3, d)
    if f == "union":
        if not args or any(a.kind != "shape" for a in args):
            raise ModelError("union takes one or more shapes", e.span)
        return SHAPE
    raise ModelError(f"unknown function '{f}'", e.span)

