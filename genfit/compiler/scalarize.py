"""A JAX function of small, static shapes written out as scalar numba source.

The native kernels' part table (compiler.native) is the compiler's own evaluation of the model
(JAX: the evaluator walks the model's IR), vmapped over a generation's candidates. As an XLA
program a call costs ~0.4 ms for 96 candidates of a column row, ~1 ms while the search's kernel
threads and the polish's run beside it (the GIL passes back and forth at every dispatch): 2.5 s
of the 2M temple's extraction. Its jaxpr is a few hundred operations on arrays of 1 to 30
elements, so it is written out here once, one scalar statement per element, as one numba loop
over the candidates: the same operations in the same order, so the same IEEE values (XLA's own
sin, cos and reduction orders aside: within a few ulps).

Values are numpy arrays of names (the source's scalar locals or literals), one per element:
reshape, slice, broadcast, concatenate, transpose and their kind only move names about; an
arithmetic operation writes one statement per element, once (a repeated expression is the local
of its first: the evaluator computes a row's frame for each of its parts). Float literals and
the jaxpr's constants (the cloud's origin, the model's fixed values) are read from an argument,
one local per distinct value, not written into the source, so the source, and numba's cached
machine code, depend on the model's structure alone (and on which of its values are equal).

`source(fn, dim, n_scalars)` traces fn(theta (dim,), *scalars) -> a 1-d float64 array and
returns (source, consts) or raises Unsupported: a primitive not written out here (loops,
gathers, sorts...), another float width, or more than MAX_STATEMENTS statements.
"""
from __future__ import annotations

import re

import numpy as np

from genfit.jaxcfg import jax

MAX_STATEMENTS = 40000  # beyond, numba's compile of one function takes longer than XLA would need


class Unsupported(Exception):
    pass


def _kind(dtype) -> str:
    dt = np.dtype(dtype)
    if dt == np.float64:
        return "f"
    if dt.kind in "iu":
        return "i"
    if dt == np.bool_:
        return "b"
    raise Unsupported(f"dtype {dt}")


_UNARY = {  # float operations, one argument
    "neg": "(-{0})", "abs": "abs({0})", "sqrt": "math.sqrt({0})", "exp": "math.exp({0})", "log": "math.log({0})",
    "log1p": "math.log1p({0})", "expm1": "math.expm1({0})", "sin": "math.sin({0})", "cos": "math.cos({0})",
    "tan": "math.tan({0})", "asin": "math.asin({0})", "acos": "math.acos({0})", "atan": "math.atan({0})",
    "sinh": "math.sinh({0})", "cosh": "math.cosh({0})", "tanh": "math.tanh({0})", "floor": "np.floor({0})",
    "ceil": "np.ceil({0})", "sign": "np.sign({0})", "rsqrt": "(1.0 / math.sqrt({0}))", "square": "({0} * {0})",
    "exp2": "np.exp2({0})", "is_finite": "np.isfinite({0})", "erf": "math.erf({0})",
    "logistic": "(1.0 / (1.0 + np.exp(-{0})))", "copy": "{0}", "copy_p": "{0}",
}
_BINARY = {
    "add": "({0} + {1})", "sub": "({0} - {1})", "mul": "({0} * {1})", "atan2": "math.atan2({0}, {1})",
    "pow": "np.power({0}, {1})", "lt": "({0} < {1})", "le": "({0} <= {1})", "gt": "({0} > {1})",
    "ge": "({0} >= {1})", "eq": "({0} == {1})", "ne": "({0} != {1})", "and": "({0} & {1})",
    "or": "({0} | {1})", "xor": "({0} ^ {1})", "nextafter": "np.nextafter({0}, {1})",
}
_COMPARE = {"lt", "le", "gt", "ge", "eq", "ne", "is_finite"}
_CALLS = {"jit", "pjit", "closed_call", "core_call", "remat", "checkpoint", "custom_jvp_call",
          "custom_vjp_call", "custom_vjp_call_jaxpr"}

_HELPERS = '''@njit(cache=True, nogil=True, error_model='numpy')
def _fmax(a, b):  # XLA's max: NaN when either is
    if a != a or b != b:
        return a + b
    return a if a > b else b


@njit(cache=True, nogil=True, error_model='numpy')
def _fmin(a, b):
    if a != a or b != b:
        return a + b
    return a if a < b else b


@njit(cache=True, nogil=True, error_model='numpy')
def _round_away(x):  # XLA's round (rounding_method 0): halves away from zero
    t = np.trunc(x)
    return t + np.copysign(1.0, x) if abs(x - t) >= 0.5 else t


@njit(cache=True, nogil=True, error_model='numpy')
def _idiv(a, b):  # XLA's integer division rounds toward zero
    if b == 0:
        return 0
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


@njit(cache=True, nogil=True, error_model='numpy')
def _irem(a, b):
    return a - b * _idiv(a, b) if b != 0 else a
'''


_HELPER_CALLS = re.compile(r"def (_\w+)\(")
_BARE = re.compile(r"-?[\w.\[\], ]+")  # a name, literal or element: no statement of its own
_NAME = re.compile(r"\bv\d+\b")


class _Writer:
    def __init__(self):
        self.lines: list[str] = []
        self.consts: list[float] = []
        self._index: dict = {}
        self._seen: dict[str, str] = {}
        self.n = 0

    def const(self, v: float, share: bool = True) -> str:
        """A float constant: a local read from the consts argument before the loop, one per value
        for the jaxpr's literals, one per element for its constant arrays (the cloud's origin:
        a new origin whose coordinate equals a literal must not change the source)."""
        key = np.float64(v).tobytes() if share else len(self.consts)
        if key not in self._index:
            self._index[key] = len(self.consts)
            self.consts.append(float(v))
        return f"k{self._index[key]}"

    def let(self, expr: str) -> str:
        """A local holding expr; a bare name or literal is itself, an expression written
        before its local (the evaluator computes a row's frame once per part: 2,244 statements
        of the temple's table are 604 distinct ones)."""
        if _BARE.fullmatch(expr):
            return expr
        if expr in self._seen:
            return self._seen[expr]
        if len(self.lines) >= MAX_STATEMENTS:
            raise Unsupported(f"more than {MAX_STATEMENTS} statements")
        name = f"v{self.n}"
        self.n += 1
        self.lines.append((name, expr))
        self._seen[expr] = name
        return name

    def live(self, outs) -> list[str]:
        """The statements the outputs need, in order."""
        need = set(outs)
        keep = []
        for name, expr in reversed(self.lines):
            if name in need:
                keep.append(f"{name} = {expr}")
                need.update(_NAME.findall(expr))
        return keep[::-1]


class _Val:
    """A value: names (an object array of the value's shape) and its kind (f, i or b)."""
    __slots__ = ("names", "kind")

    def __init__(self, names: np.ndarray, kind: str):
        self.names, self.kind = names, kind


def _literal(w: _Writer, value, dtype, share: bool = True) -> _Val:
    k = _kind(dtype)
    arr = np.asarray(value)
    flat = arr.reshape(-1)
    if k == "f":
        out = [w.const(x, share) for x in flat]
    elif k == "i":
        out = [str(int(x)) for x in flat]
    else:
        out = ["True" if bool(x) else "False" for x in flat]
    return _Val(np.array(out, dtype=object).reshape(arr.shape), k)


def _elementwise(w: _Writer, tmpl: str, args: list[_Val], shape, kind: str) -> _Val:
    names = [np.broadcast_to(a.names, shape) if a.names.shape != tuple(shape) else a.names for a in args]
    out = np.empty(shape, dtype=object)
    for idx in np.ndindex(*shape):
        out[idx] = w.let(tmpl.format(*[n[idx] for n in names]))
    return _Val(out, kind)


def _integer_pow(x: str, y: int, w: _Writer) -> str:
    """x ** y as XLA writes it: repeated squaring, 1 / x^-y for y < 0."""
    if y == 0:
        return w.let("1.0")
    acc, base, e = None, x, abs(y)
    while e:
        if e & 1:
            acc = base if acc is None else w.let(f"({acc} * {base})")
        e >>= 1
        if e:
            base = w.let(f"({base} * {base})")
    return w.let(f"(1.0 / {acc})") if y < 0 else acc


def _reduce(w: _Writer, v: _Val, axes, op: str, kind: str) -> _Val:
    axes = tuple(int(a) for a in axes)
    keep = [d for d in range(v.names.ndim) if d not in axes]
    moved = np.moveaxis(v.names, axes, list(range(v.names.ndim - len(axes), v.names.ndim))) if axes else v.names
    shape = tuple(v.names.shape[d] for d in keep)
    flat = moved.reshape(shape + (-1,))
    out = np.empty(shape, dtype=object)
    for idx in np.ndindex(*shape):
        terms = list(flat[idx])
        if not terms:
            raise Unsupported("an empty reduction")
        acc = terms[0]
        for t in terms[1:]:
            acc = w.let(op.format(acc, t))
        out[idx] = acc if len(terms) > 1 else w.let(acc)
    return _Val(out, kind)


def _dot_general(w: _Writer, a: _Val, b: _Val, dims, shape) -> _Val:
    (lc, rc), (lb, rb) = dims
    lc, rc, lb, rb = (tuple(int(x) for x in t) for t in (lc, rc, lb, rb))
    lf = [d for d in range(a.names.ndim) if d not in lc + lb]
    rf = [d for d in range(b.names.ndim) if d not in rc + rb]
    A = np.transpose(a.names, lb + tuple(lf) + lc)  # batch, free, contracted
    B = np.transpose(b.names, rb + tuple(rf) + rc)
    nb, nk = len(lb), int(np.prod([a.names.shape[d] for d in lc], dtype=int))
    A = A.reshape(A.shape[:nb + len(lf)] + (nk,))
    B = B.reshape(B.shape[:nb + len(rf)] + (nk,))
    out = np.empty(shape, dtype=object)
    for idx in np.ndindex(*shape):
        bi, li, ri = idx[:nb], idx[nb:nb + len(lf)], idx[nb + len(lf):]
        xs, ys = A[bi + li], B[bi + ri]
        if nk == 0:
            out[idx] = w.let("0.0")
            continue
        acc = w.let(f"({xs[0]} * {ys[0]})")
        for x, y in zip(xs[1:], ys[1:]):
            acc = w.let(f"({acc} + {x} * {y})")
        out[idx] = acc
    return _Val(out, a.kind)


def _pad(names: np.ndarray, fill: str, config) -> np.ndarray:
    """lax.pad: per axis (low, high, interior); a negative low or high crops."""
    out = names
    for ax, (lo, hi, interior) in enumerate(config):
        n = out.shape[ax]
        size = n + max(n - 1, 0) * interior
        shape = list(out.shape)
        shape[ax] = size
        grown = np.full(shape, fill, dtype=object)
        idx = [slice(None)] * out.ndim
        idx[ax] = slice(0, size, interior + 1)
        grown[tuple(idx)] = out
        pads = [(0, 0)] * out.ndim
        pads[ax] = (max(lo, 0), max(hi, 0))
        grown = np.pad(grown, pads, constant_values=fill) if lo > 0 or hi > 0 else grown
        idx[ax] = slice(-min(lo, 0), grown.shape[ax] + min(hi, 0))
        out = grown[tuple(idx)]
    return out


def _eqn(w: _Writer, e, args: list[_Val]) -> list[_Val]:
    name, p = e.primitive.name, e.params
    outs = e.outvars
    shape = tuple(outs[0].aval.shape) if outs else ()
    kind = _kind(outs[0].aval.dtype) if outs else "f"
    a0 = args[0] if args else None
    if name in _CALLS:
        sub = p.get("jaxpr") or p.get("call_jaxpr") or p.get("fun_jaxpr")
        if sub is None:
            raise Unsupported(f"{name} without a jaxpr")
        jx, consts = (sub.jaxpr, list(sub.consts)) if hasattr(sub, "consts") else (sub, [])
        return _walk(w, jx, [_literal(w, c, np.asarray(c).dtype) for c in consts] + args)
    if name in ("reshape", "squeeze", "expand_dims"):
        src = a0.names
        if name == "reshape" and p.get("dimensions") is not None:
            src = np.transpose(src, p["dimensions"])
        return [_Val(src.reshape(shape), a0.kind)]
    if name == "broadcast_in_dim":
        bd = tuple(int(d) for d in p["broadcast_dimensions"])
        src = a0.names
        view = [1] * len(shape)
        for i, d in enumerate(bd):
            view[d] = src.shape[i]
        return [_Val(np.broadcast_to(src.reshape(view), shape).copy(), a0.kind)]
    if name == "slice":
        st = p["strides"] or (1,) * len(shape)
        sl = tuple(slice(int(a), int(b), int(s)) for a, b, s in zip(p["start_indices"], p["limit_indices"], st))
        return [_Val(a0.names[sl], a0.kind)]
    if name == "concatenate":
        return [_Val(np.concatenate([a.names for a in args], axis=int(p["dimension"])), kind)]
    if name == "stack":
        return [_Val(np.stack([a.names for a in args], axis=int(p["axis"])), kind)]
    if name == "transpose":
        return [_Val(np.transpose(a0.names, p["permutation"]), a0.kind)]
    if name == "rev":
        return [_Val(np.flip(a0.names, axis=tuple(p["dimensions"])), a0.kind)]
    if name == "split":
        cuts = np.cumsum(p["sizes"])[:-1]
        return [_Val(x, a0.kind) for x in np.split(a0.names, cuts, axis=int(p["axis"]))]
    if name == "pad":
        return [_Val(_pad(a0.names, args[1].names.item(), p["padding_config"]), kind)]
    if name == "iota":
        dim = int(p["dimension"])
        idx = np.indices(shape)[dim] if shape else np.zeros(())
        return [_literal(w, idx, p["dtype"])]
    if name == "convert_element_type":
        to = _kind(p["new_dtype"])
        tmpl = {("f", "f"): None, ("i", "i"): None, ("b", "b"): None, ("f", "i"): "int({0})",
                ("b", "i"): "int({0})", ("i", "f"): "float({0})", ("b", "f"): "(1.0 if {0} else 0.0)",
                ("f", "b"): "({0} != 0.0)", ("i", "b"): "({0} != 0)"}[(a0.kind, to)]
        return [a0 if tmpl is None else _elementwise(w, tmpl, [a0], shape, to)]
    if name in _UNARY:
        if name in ("neg", "abs", "sign", "copy", "copy_p") or a0.kind == "f":
            return [_elementwise(w, _UNARY[name], [a0], shape, kind)]
        raise Unsupported(f"{name} on {a0.kind}")
    if name == "not":
        return [_elementwise(w, "(not {0})" if a0.kind == "b" else "(~{0})", [a0], shape, kind)]
    if name == "integer_pow":
        out = np.empty(shape, dtype=object)
        src = np.broadcast_to(a0.names, shape)
        for idx in np.ndindex(*shape):
            out[idx] = _integer_pow(src[idx], int(p["y"]), w)
        return [_Val(out, kind)]
    if name == "round":
        tmpl = "np.rint({0})" if int(p["rounding_method"]) == 1 else "_round_away({0})"
        return [_elementwise(w, tmpl, [a0], shape, kind)]
    if name in ("max", "min"):
        tmpl = ("_fmax({0}, {1})" if name == "max" else "_fmin({0}, {1})") if kind == "f" else \
            ("max({0}, {1})" if name == "max" else "min({0}, {1})")
        return [_elementwise(w, tmpl, args, shape, kind)]
    if name == "div":
        return [_elementwise(w, "({0} / {1})" if kind == "f" else "_idiv({0}, {1})", args, shape, kind)]
    if name == "rem":
        return [_elementwise(w, "np.fmod({0}, {1})" if kind == "f" else "_irem({0}, {1})", args, shape, kind)]
    if name in _BINARY:
        if name in ("atan2", "pow", "nextafter") and kind != "f":
            raise Unsupported(f"{name} on {kind}")
        return [_elementwise(w, _BINARY[name], args, shape, kind)]
    if name == "select_n":
        pred, cases = args[0], args[1:]
        if pred.kind == "b":
            if len(cases) != 2:
                raise Unsupported("select_n of a bool over more than two cases")
            return [_elementwise(w, "({2} if {0} else {1})", [pred] + cases, shape, kind)]
        tmpl = "{%d}" % len(cases)
        for i in range(len(cases) - 2, -1, -1):
            tmpl = "({%d} if {0} == %d else %s)" % (i + 1, i, tmpl)
        return [_elementwise(w, tmpl, [pred] + cases, shape, kind)]
    if name == "clamp":
        lo_, x, hi_ = args
        f = kind == "f"
        tmpl = "_fmin(_fmax({1}, {0}), {2})" if f else "min(max({1}, {0}), {2})"
        return [_elementwise(w, tmpl, [lo_, x, hi_], shape, kind)]
    if name == "reduce_sum":
        return [_reduce(w, a0, p["axes"], "({0} + {1})", kind)]
    if name == "reduce_prod":
        return [_reduce(w, a0, p["axes"], "({0} * {1})", kind)]
    if name in ("reduce_max", "reduce_min"):
        op = ("_fmax({0}, {1})" if name == "reduce_max" else "_fmin({0}, {1})") if kind == "f" else \
            ("max({0}, {1})" if name == "reduce_max" else "min({0}, {1})")
        return [_reduce(w, a0, p["axes"], op, kind)]
    if name in ("reduce_and", "reduce_or"):
        return [_reduce(w, a0, p["axes"], "({0} & {1})" if name == "reduce_and" else "({0} | {1})", kind)]
    if name == "dot_general":
        if a0.kind != "f" or args[1].kind != "f":
            raise Unsupported("dot_general of integers")
        return [_dot_general(w, a0, args[1], p["dimension_numbers"], shape)]
    if name == "cond":
        index, ops = args[0], args[1:]
        branches = [_walk(w, br.jaxpr, [_literal(w, c, np.asarray(c).dtype) for c in br.consts] + ops)
                    for br in p["branches"]]
        res = []
        for k, o in enumerate(outs):
            per = [b[k] for b in branches]
            sh, kd = tuple(o.aval.shape), _kind(o.aval.dtype)
            if index.kind == "b" and len(per) == 2:
                res.append(_elementwise(w, "({2} if {0} else {1})", [index] + per, sh, kd))
                continue
            tmpl = "{%d}" % len(per)
            for i in range(len(per) - 2, -1, -1):
                tmpl = "({%d} if {0} == %d else %s)" % (i + 1, i, tmpl)
            res.append(_elementwise(w, tmpl, [index] + per, sh, kd))
        return res
    raise Unsupported(f"primitive {name}")


def _walk(w: _Writer, jaxpr, args: list[_Val]) -> list[_Val]:
    from jax._src import core
    env: dict = {}

    def read(v):
        if isinstance(v, core.Literal):
            return _literal(w, v.val, v.aval.dtype)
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
    if any(_kind(v.aval.dtype) != "f" for v in jx.invars):
        raise Unsupported("non-float arguments")
    w = _Writer()
    consts = [_literal(w, c, np.asarray(c).dtype, share=False) for c in closed.consts]
    theta = _Val(np.array([f"t{i}" for i in range(dim)], dtype=object), "f")
    ins = [theta] + [_Val(np.array(s, dtype=object), "f") for s in scalars]
    (out,) = _walk(w, jx, consts + ins)
    if out.kind != "f":
        out = _elementwise(w, "float({0})", [out], out.names.shape, "f")
    loop = [f"t{i} = th[r, {i}]" for i in range(dim)] + w.live(out.names.reshape(-1)) + \
        [f"out[r, {i}] = {n}" for i, n in enumerate(out.names)]
    body = "\n".join(loop)
    helpers = [h for h in _HELPERS.split("\n\n\n") if any(f"{f}(" in body for f in _HELPER_CALLS.findall(h))]
    src = ["import math", "import numpy as np", "from numba import njit", "", *helpers, "",
           "@njit(cache=True, nogil=True, error_model='numpy')",
           f"def {name}(th, {', '.join(scalars)}, c, out):",
           *(f"    k{i} = c[{i}]" for i in range(len(w.consts))),
           "    for r in range(th.shape[0]):",
           *("        " + ln for ln in loop)]
    return "\n".join(src) + "\n", np.asarray(w.consts, float)
