"""Static analysis: is an expression constant, affine or non-linear in a loop variable?

A `for` loop whose parts differ only by a translation affine in the loop variable (column rows,
stair steps) compiles to a nearest-instance lookup: O(1) per point instead of O(count).
"""
from __future__ import annotations

from genfit.genmodel import ir
from genfit.genmodel.builtins import PRIMITIVES

CONST, AFFINE, NONLINEAR = 0, 1, 2
POSITION_ARGS = {"base", "center", "point"}


def klass(e, var: str) -> int:
    if isinstance(e, (ir.Num, ir.Str, ir.Bool)):
        return CONST
    if isinstance(e, ir.Name):
        return AFFINE if e.id == var else CONST
    if isinstance(e, ir.Neg):
        return klass(e.operand, var)
    if isinstance(e, ir.Attr):
        return klass(e.obj, var)
    if isinstance(e, ir.Index):
        return klass(e.obj, var) if klass(e.index, var) == CONST else NONLINEAR
    if isinstance(e, ir.BinOp):
        a, b = klass(e.left, var), klass(e.right, var)
        if e.op in "+-":
            return max(a, b)
        if e.op == "*":
            return max(a, b) if min(a, b) == CONST else NONLINEAR
        if e.op == "/":
            return a if b == CONST else NONLINEAR
        return CONST if a == b == CONST else NONLINEAR
    if isinstance(e, ir.Call):
        ks = [klass(a, var) for a in e.args] + [klass(k.value, var) for k in e.kwargs]
        if all(k == CONST for k in ks):
            return CONST
        if e.func == "lerp" and len(e.args) == 3:
            a, b, t = ks
            if a == b == CONST:
                return t
            return max(a, b) if t == CONST else NONLINEAR
        if e.func in ("vec2", "vec3"):
            return max(ks)
        return NONLINEAR
    return NONLINEAR


def translational_loop(f: ir.For) -> bool:
    """True when every statement of the loop body is a part whose shape is a primitive whose
    position argument is affine in the loop variable and whose other arguments are constant."""
    if not f.body:
        return False
    for s in f.body:
        if not isinstance(s, ir.Part) or not isinstance(s.shape, ir.Call) or s.shape.func not in PRIMITIVES:
            return False
        sig = [n for n, _, _ in PRIMITIVES[s.shape.func]]
        args = {sig[i]: a for i, a in enumerate(s.shape.args)}
        args.update({k.name: k.value for k in s.shape.kwargs})
        for name, a in args.items():
            k = klass(a, f.var)
            if k == NONLINEAR or (k == AFFINE and name not in POSITION_ARGS):
                return False
    return True
