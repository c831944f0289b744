"""A JAX function of small, static shapes written out as scalar numba source.

The native kernels' part table (compiler.native) is the compiler's own evaluation of the model
(JAX: the evaluator walks the model's IR), vmapped over a generation's candidates. As an XLA
program a call costs ~0.4 ms for 96 candidates of a column row, ~1 ms while the search's kernel
threads and the polish's run beside it (the GIL passes back and forth at every dispatch): 2.5 s
of the 2M temple's extraction. Its jaxpr is a few hundred operations on arrays of 1 to 30
elements, so it is written out here once, one scalar statement per element, as one numba loop
over the candidates: the same operations in the same order, so the same IEEE values (XLA's own
sin, cos and reduction orders aside: within a few ulps).

Values are arrays of names, one per element (compiler.scalar_code): reshape, slice, broadcast,
concatenate, transpose and their kind only move names about; an arithmetic operation writes one
statement per element, once (a repeated expression is the local of its first: the evaluator
computes a row's frame for each of its parts). Float literals and
the jaxpr's constants (the cloud's origin, the model's fixed values) are read from an argument,
one local per distinct value, not written into the source, so the source, and numba's cached
machine code, depend on the model's structure alone (and on which of its values are equal).

`source(fn, dim, scalars)` traces fn(theta (dim,), *scalars) -> a 1-d float64 array and
returns (source, consts) or raises Unsupported: a primitive not written out here (loops,
gathers, sorts...), another float width, or more than MAX_STATEMENTS statements.
"""
from __future__ import annotations

import numpy as np

from genfit.compiler.scalar_code import (BINARY, CALLS, MIN_MAX, UNARY, Unsupported, Val, Writer, choose,
                                         dot_general, elementwise, helpers_for, integer_pow, kind_of, literal, pad,
                                         reduce)
from genfit.jaxcfg import jax
from jax.extend import core


def _eqn(w: Writer, e, args: list[Val]) -> list[Val]:
    name, p = e.primitive.name, e.params
    outs = e.outvars
    shape = tuple(outs[0].aval.shape) if outs else ()
    kind = kind_of(outs[0].aval.dtype) if outs else "f"
    a0 = args[0] if args else None
    if name in CALLS:
        sub = p.get("jaxpr") or p.get("call_jaxpr") or p.get("fun_jaxpr")
        if sub is None:
            raise Unsupported(f"{name} without a jaxpr")
        jx, consts = (sub.jaxpr, list(sub.consts)) if hasattr(sub, "consts") else (sub, [])
        return _walk(w, jx, [literal(w, c, np.asarray(c).dtype) for c in consts] + args)
    if name in ("reshape", "squeeze", "expand_dims"):
        src = a0.names
        if name == "reshape" and p.get("dimensions") is not None:
            src = np.transpose(src, p["dimensions"])
        return [Val(src.reshape(shape), a0.kind)]
    if name == "broadcast_in_dim":
        bd = tuple(int(d) for d in p["broadcast_dimensions"])
        src = a0.names
        view = [1] * len(shape)
        for i, d in enumerate(bd):
            view[d] = src.shape[i]
        return [Val(np.broadcast_to(src.reshape(view), shape).copy(), a0.kind)]
    if name == "slice":
        st = p["strides"] or (1,) * len(shape)
        sl = tuple(slice(int(a), int(b), int(s)) for a, b, s in zip(p["start_indices"], p["limit_indices"], st))
        return [Val(a0.names[sl], a0.kind)]
    if name == "concatenate":
        return [Val(np.concatenate([a.names for a in args], axis=int(p["dimension"])), kind)]
    if name == "stack":
        return [Val(np.stack([a.names for a in args], axis=int(p["axis"])), kind)]
    if name == "transpose":
        return [Val(np.transpose(a0.names, p["permutation"]), a0.kind)]
    if name == "rev":
        return [Val(np.flip(a0.names, axis=tuple(p["dimensions"])), a0.kind)]
    if name == "split":
        cuts = np.cumsum(p["sizes"])[:-1]
        return [Val(x, a0.kind) for x in np.split(a0.names, cuts, axis=int(p["axis"]))]
    if name == "pad":
        return [Val(pad(a0.names, args[1].names.item(), p["padding_config"]), kind)]
    if name == "iota":
        dim = int(p["dimension"])
        idx = np.indices(shape)[dim] if shape else np.zeros(())
        return [literal(w, idx, p["dtype"])]
    if name == "convert_element_type":
        to = kind_of(p["new_dtype"])
        tmpl = {("f", "f"): None, ("i", "i"): None, ("b", "b"): None, ("f", "i"): "int({0})",
                ("b", "i"): "int({0})", ("i", "f"): "float({0})", ("b", "f"): "(1.0 if {0} else 0.0)",
                ("f", "b"): "({0} != 0.0)", ("i", "b"): "({0} != 0)"}[(a0.kind, to)]
        return [a0 if tmpl is None else elementwise(w, tmpl, [a0], shape, to)]
    if name in UNARY:
        if name in ("neg", "abs", "sign", "copy", "copy_p") or a0.kind == "f":
            return [elementwise(w, UNARY[name], [a0], shape, kind)]
        raise Unsupported(f"{name} on {a0.kind}")
    if name == "not":
        return [elementwise(w, "(not {0})" if a0.kind == "b" else "(~{0})", [a0], shape, kind)]
    if name == "integer_pow":
        if kind != "f":
            raise Unsupported("integer_pow on integers")
        out = np.empty(shape, dtype=object)
        src = np.broadcast_to(a0.names, shape)
        for idx in np.ndindex(*shape):
            out[idx] = integer_pow(src[idx], int(p["y"]), w)
        return [Val(out, kind)]
    if name == "round":
        tmpl = "np.rint({0})" if int(p["rounding_method"]) == 1 else "_round_away({0})"
        return [elementwise(w, tmpl, [a0], shape, kind)]
    if name in MIN_MAX:
        return [elementwise(w, MIN_MAX[name][kind != "f"], args, shape, kind)]
    if name == "div":
        return [elementwise(w, "({0} / {1})" if kind == "f" else "_idiv({0}, {1})", args, shape, kind)]
    if name == "rem":
        return [elementwise(w, "np.fmod({0}, {1})" if kind == "f" else "_irem({0}, {1})", args, shape, kind)]
    if name in BINARY:
        if name in ("atan2", "pow", "nextafter") and kind != "f":
            raise Unsupported(f"{name} on {kind}")
        return [elementwise(w, BINARY[name], args, shape, kind)]
    if name == "select_n":
        pred, cases = args[0], args[1:]
        if pred.kind == "b":
            if len(cases) != 2:
                raise Unsupported("select_n of a bool over more than two cases")
            return [elementwise(w, "({2} if {0} else {1})", [pred] + cases, shape, kind)]
        return [elementwise(w, choose(len(cases)), [pred] + cases, shape, kind)]
    if name == "clamp":
        lo_, x, hi_ = args
        f = kind == "f"
        tmpl = "_fmin(_fmax({1}, {0}), {2})" if f else "min(max({1}, {0}), {2})"
        return [elementwise(w, tmpl, [lo_, x, hi_], shape, kind)]
    if name == "reduce_sum":
        return [reduce(w, a0, p["axes"], "({0} + {1})", kind)]
    if name == "reduce_prod":
        return [reduce(w, a0, p["axes"], "({0} * {1})", kind)]
    if name in ("reduce_max", "reduce_min"):
        return [reduce(w, a0, p["axes"], MIN_MAX[name[7:]][kind != "f"], kind)]
    if name in ("reduce_and", "reduce_or"):
        return [reduce(w, a0, p["axes"], "({0} & {1})" if name == "reduce_and" else "({0} | {1})", kind)]
    if name == "dot_general":
        if a0.kind != "f" or args[1].kind != "f":
            raise Unsupported("dot_general of integers")
        return [dot_general(w, a0, args[1], p["dimension_numbers"], shape)]
    if name == "cond":
        index, ops = args[0], args[1:]
        branches = [_walk(w, br.jaxpr, [literal(w, c, np.asarray(c).dtype) for c in br.consts] + ops)
                    for br in p["branches"]]
        res = []
        for k, o in enumerate(outs):
            per = [b[k] for b in branches]
            sh, kd = tuple(o.aval.shape), kind_of(o.aval.dtype)
            tmpl = "({2} if {0} else {1})" if index.kind == "b" and len(per) == 2 else choose(len(per))
            res.append(elementwise(w, tmpl, [index] + per, sh, kd))
        return res
    raise Unsupported(f"primitive {name}")


def _walk(w: Writer, jaxpr, args: list[Val]) -> list[Val]:
    env: dict = {}

    def read(v):
        if isinstance(v, core.Literal):
            return literal(w, v.val, v.aval.dtype)
        return env[v]
    if len(args) != len(jaxpr.constvars) + len(jaxpr.invars):
        raise Unsupported("a call's arguments do not match its jaxpr")
    for v, a in zip(list(jaxpr.constvars) + list(jaxpr.invars), args):
        env[v] = a
    for e in jaxpr.eqns:
        res = _eqn(w, e, [read(v) for v in e.invars])
        for v, r in zip(e.outvars, res):
            if not isinstance(v, core.DropVar):
                if tuple(r.names.shape) != tuple(v.aval.shape):
                    raise Unsupported(f"{e.primitive.name}: shape {r.names.shape} for {v.aval.shape}")
                env[v] = r
    return [read(v) for v in jaxpr.outvars]


def source(fn, dim: int, scalars: tuple[str, ...], name: str = "table") -> tuple[str, np.ndarray]:
    """(module source, consts) of `name`(th (S, dim), *scalars, c (consts), out (S, L)):
    out[r] = fn(th[r], *scalars) for a fn returning a 1-d float64 array."""
    closed = jax.make_jaxpr(fn)(np.zeros(dim), *([1.0] * len(scalars)))
    jx = closed.jaxpr
    if len(jx.outvars) != 1 or len(jx.outvars[0].aval.shape) != 1:
        raise Unsupported("the function does not return one vector")
    if any(kind_of(v.aval.dtype) != "f" for v in jx.invars):
        raise Unsupported("non-float arguments")
    w = Writer()
    consts = [literal(w, c, np.asarray(c).dtype, share=False) for c in closed.consts]
    theta = Val(np.array([f"t{i}" for i in range(dim)], dtype=object), "f")
    ins = [theta] + [Val(np.array(s, dtype=object), "f") for s in scalars]
    (out,) = _walk(w, jx, consts + ins)
    if out.kind != "f":
        out = elementwise(w, "float({0})", [out], out.names.shape, "f")
    loop = [f"t{i} = th[r, {i}]" for i in range(dim)] + w.live(out.names.reshape(-1)) + \
        [f"out[r, {i}] = {n}" for i, n in enumerate(out.names)]
    src = ["import math", "import numpy as np", "from numba import njit", "", *helpers_for("\n".join(loop)), "",
           "@njit(cache=True, nogil=True, error_model='numpy')",
           f"def {name}(th, {', '.join(scalars)}, c, out):",
           *(f"    k{i} = c[{i}]" for i in range(len(w.consts))),
           "    for r in range(th.shape[0]):",
           *("        " + ln for ln in loop)]
    return "\n".join(src) + "\n", np.asarray(w.consts, float)
