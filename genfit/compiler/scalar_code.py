"""The scalar code compiler.scalarize writes: values as numpy arrays of names (a source's scalar
locals or literals, one per element), the statements that compute them (each distinct expression
once, the statements the outputs need kept), and the element-wise, reduction and contraction
rules XLA computes them by (NaN through max and min, rounding, integer division toward zero,
integer powers by repeated squaring)."""
from __future__ import annotations

import re

import numpy as np

MAX_STATEMENTS = 40000  # beyond, numba's compile of one function takes longer than XLA would need


class Unsupported(Exception):
    pass


def kind_of(dtype) -> str:
    dt = np.dtype(dtype)
    if dt == np.float64:
        return "f"
    if dt.kind in "iu":
        return "i"
    if dt == np.bool_:
        return "b"
    raise Unsupported(f"dtype {dt}")


UNARY = {  # float operations, one argument
    "neg": "(-{0})", "abs": "abs({0})", "sqrt": "math.sqrt({0})", "exp": "math.exp({0})", "log": "math.log({0})",
    "log1p": "math.log1p({0})", "expm1": "math.expm1({0})", "sin": "math.sin({0})", "cos": "math.cos({0})",
    "tan": "math.tan({0})", "asin": "math.asin({0})", "acos": "math.acos({0})", "atan": "math.atan({0})",
    "sinh": "math.sinh({0})", "cosh": "math.cosh({0})", "tanh": "math.tanh({0})", "floor": "np.floor({0})",
    "ceil": "np.ceil({0})", "sign": "np.sign({0})", "rsqrt": "(1.0 / math.sqrt({0}))", "square": "({0} * {0})",
    "exp2": "np.exp2({0})", "is_finite": "np.isfinite({0})", "erf": "math.erf({0})",
    "logistic": "(1.0 / (1.0 + np.exp(-{0})))", "copy": "{0}", "copy_p": "{0}",
}
BINARY = {
    "add": "({0} + {1})", "sub": "({0} - {1})", "mul": "({0} * {1})", "atan2": "math.atan2({0}, {1})",
    "pow": "np.power({0}, {1})", "lt": "({0} < {1})", "le": "({0} <= {1})", "gt": "({0} > {1})",
    "ge": "({0} >= {1})", "eq": "({0} == {1})", "ne": "({0} != {1})", "and": "({0} & {1})",
    "or": "({0} | {1})", "xor": "({0} ^ {1})", "nextafter": "np.nextafter({0}, {1})",
}
CALLS = {"jit", "pjit", "closed_call", "core_call", "remat", "checkpoint", "custom_jvp_call",
         "custom_vjp_call", "custom_vjp_call_jaxpr"}
MIN_MAX = {  # (float: XLA's NaN-propagating helpers, integer or bool: Python's)
    "max": ("_fmax({0}, {1})", "max({0}, {1})"), "min": ("_fmin({0}, {1})", "min({0}, {1})"),
}

HELPERS = '''@njit(cache=True, nogil=True, error_model='numpy')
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


_HELPER_NAME = re.compile(r"def (_\w+)\(")
_BARE = re.compile(r"-?[\w.]+")  # a name or a literal: no statement of its own
_NAME = re.compile(r"\bv\d+\b")


class Writer:
    def __init__(self):
        self.lines: list[tuple[str, str]] = []  # (local, expression)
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


class Val:
    """A value: names (an object array of the value's shape) and its kind (f, i or b)."""
    __slots__ = ("names", "kind")

    def __init__(self, names: np.ndarray, kind: str):
        self.names, self.kind = names, kind


def literal(w: Writer, value, dtype, share: bool = True) -> Val:
    k = kind_of(dtype)
    arr = np.asarray(value)
    flat = arr.reshape(-1)
    if k == "f":
        out = [w.const(x, share) for x in flat]
    elif k == "i":
        out = [str(int(x)) for x in flat]
    else:
        out = ["True" if bool(x) else "False" for x in flat]
    return Val(np.array(out, dtype=object).reshape(arr.shape), k)


def elementwise(w: Writer, tmpl: str, args: list[Val], shape, kind: str) -> Val:
    names = [np.broadcast_to(a.names, shape) if a.names.shape != tuple(shape) else a.names for a in args]
    out = np.empty(shape, dtype=object)
    for idx in np.ndindex(*shape):
        out[idx] = w.let(tmpl.format(*[n[idx] for n in names]))
    return Val(out, kind)


def integer_pow(x: str, y: int, w: Writer) -> str:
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


def reduce(w: Writer, v: Val, axes, op: str, kind: str) -> Val:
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
        out[idx] = acc
    return Val(out, kind)


def dot_general(w: Writer, a: Val, b: Val, dims, shape) -> Val:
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
    return Val(out, a.kind)


def pad(names: np.ndarray, fill: str, config) -> np.ndarray:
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


def helpers_for(body: str) -> list[str]:
    """The HELPERS definitions `body` calls, with those they call in turn (_irem calls _idiv)."""
    defs = {_HELPER_NAME.search(h).group(1): h for h in HELPERS.split("\n\n\n")}
    need, text = set(), body
    while True:
        more = {f for f in defs if f not in need and f"{f}(" in text}
        if not more:
            return [h for f, h in defs.items() if f in need]
        need |= more
        text = "\n".join(defs[f] for f in more)


def choose(n: int) -> str:
    """The template of select_n over n cases: {0} the index, {1}..{n} the cases."""
    tmpl = "{%d}" % n
    for i in range(n - 2, -1, -1):
        tmpl = "({%d} if {0} == %d else %s)" % (i + 1, i, tmpl)
    return tmpl
