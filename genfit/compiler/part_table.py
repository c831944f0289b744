"""The native part table's rows (compiler.native): for each candidate, the evaluator's parts
packed slot by slot (frame, origin less the points' origin, a translational loop's step, range
and nearest-only flag, the kind's parameters, the mask), then the objective's terms of theta
alone. One traceable function of theta: the JAX table vmaps it, compiler.scalarize writes it
out as numba code."""
from __future__ import annotations

import importlib.util

import numpy as np

from genfit.compiler.evaluate import PartArray
from genfit.compiler.kernelgen import KINDS, Slot
from genfit.compiler.kinds import LAYOUT
from genfit.compiler.native import Native, enabled
from genfit.jaxcfg import jax, jnp

_REVOLVED_EXTENT = {  # radius of a surface of revolution about its local z, from its packed parameters
    "disc": lambda p: p[0], "cylinder": lambda p: p[0], "cone": lambda p: jnp.maximum(p[0], p[1]),
    "sphere": lambda p: p[0], "torus": lambda p: p[0] + p[1],
}


def build(fast_parts, violation, terms, origin, dim: int) -> Native | None:
    """The Native of a problem, or None where its parts are not all native kinds.
    fast_parts: theta -> the evaluator's parts with translational loops as PartArrays (traceable);
    violation: theta -> its `require` violation; terms: violation, theta, s2, rho, n -> the
    objective's terms of theta alone (traceable); origin: the points' origin in the cloud's frame."""
    if not enabled() or importlib.util.find_spec("numba") is None:
        return None
    slots: list[Slot] = []

    def row(theta):
        parts = fast_parts(theta)
        slots.clear()
        cols, off = [], 0
        for q in parts:
            kind = q.kind
            if kind not in KINDS:
                raise _Unsupported(kind)
            arr = isinstance(q, PartArray)
            s = Slot(kind, arr, q.mask is True, off)
            slots.append(s)
            off += s.width
            cols += [jnp.reshape(jnp.asarray(q.R, float), (9,)),
                     jnp.reshape(jnp.asarray(q.t0 if arr else q.t, float) - origin, (3,))]
            if arr:
                dt = jnp.asarray(q.dt, float)
                cols += [dt, jnp.reshape(jnp.asarray(q.start, float), (1,)),
                         jnp.reshape(jnp.asarray(q.stop, float), (1,)), jnp.reshape(_nearest_only(q), (1,))]
            cols += [jnp.reshape(jnp.asarray(q.p, float), (len(LAYOUT[kind]),)),
                     jnp.reshape(jnp.asarray(1.0 if q.mask is True else q.mask, float), (1,))]
        return jnp.concatenate(cols) if cols else jnp.zeros(0)

    origin = jnp.asarray(np.asarray(origin, float))
    try:
        jax.eval_shape(row, jax.ShapeDtypeStruct((dim,), jnp.float64))
    except _Unsupported:
        return None
    structure = tuple(slots)
    if not structure:
        return None

    def one(theta, s2, rho, n):  # a candidate's row of the table, its violation, the terms of theta alone last
        v = violation(theta)
        return jnp.concatenate([row(theta), jnp.reshape(v, (1,)), jnp.reshape(terms(v, theta, s2, rho, n), (1,))])

    def table(thetas, s2, rho, n):
        return jax.vmap(lambda theta: one(theta, s2, rho, n))(thetas)
    return Native(structure, jax.jit(table), one, dim)


class _Unsupported(Exception):
    pass


def _nearest_only(q: PartArray):
    """1 where the nearest instance alone gives the row's distance: a surface of revolution whose
    axis is perpendicular to the row (a sphere: any) and whose radius is at most half the
    spacing; else the kernel also evaluates both neighbours."""
    if q.kind not in _REVOLVED_EXTENT:
        return jnp.asarray(0.0)
    dt = jnp.asarray(q.dt, float)
    spacing = jnp.sqrt(jnp.sum(dt * dt))
    ext = _REVOLVED_EXTENT[q.kind](jnp.asarray(q.p, float))
    ok = ext <= spacing / 2
    if q.kind != "sphere":
        axis = jnp.asarray(q.R, float)[:, 2]
        ok = jnp.logical_and(ok, jnp.abs(jnp.dot(axis, dt)) <= 1e-6 * spacing)
    return jnp.where(ok, 1.0, 0.0)
