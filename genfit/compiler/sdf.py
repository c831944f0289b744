"""Squared unsigned distance from local points to each primitive's surface (JAX).

Each kernel takes the packed parameter vector of its kind (see compiler.kinds.LAYOUT) and points `q : (n, 3)`
already in the primitive's local frame, and returns `(n,)` squared distances in m^2. Working with
squares keeps the objective smooth where the distance is zero.
"""
from __future__ import annotations

from genfit.compiler import bspline, mesh
from genfit.jaxcfg import jnp

_EPS = 1e-24


def _sqrt(u):
    return jnp.sqrt(jnp.maximum(u, _EPS))


def _rho(q):
    return _sqrt(q[:, 0] ** 2 + q[:, 1] ** 2)


def _seg2(px, py, ax, ay, bx, by):
    """Squared distance from 2-D points to the segment a-b (profile of a surface of revolution)."""
    dx, dy = bx - ax, by - ay
    t = jnp.clip(((px - ax) * dx + (py - ay) * dy) / jnp.maximum(dx * dx + dy * dy, _EPS), 0.0, 1.0)
    return (px - ax - t * dx) ** 2 + (py - ay - t * dy) ** 2


def plane(p, q):
    return q[:, 2] ** 2


def rectangle(p, q):
    dx = jnp.maximum(jnp.abs(q[:, 0]) - p[0] / 2, 0.0)
    dy = jnp.maximum(jnp.abs(q[:, 1]) - p[1] / 2, 0.0)
    return dx * dx + dy * dy + q[:, 2] ** 2


def disc(p, q):
    dr = jnp.maximum(_rho(q) - p[0], 0.0)
    return dr * dr + q[:, 2] ** 2


def box(p, q):
    d = jnp.abs(q) - p[:3] / 2
    outside = jnp.sum(jnp.maximum(d, 0.0) ** 2, axis=1)
    inside = jnp.minimum(jnp.max(d, axis=1), 0.0) ** 2
    return outside + inside


def _revolved(q, r0, r1, h, caps):
    rho, z = _rho(q), q[:, 2]
    side = _seg2(rho, z, r0, 0.0, r1, h)
    bottom = jnp.maximum(rho - r0, 0.0) ** 2 + z * z
    top = jnp.maximum(rho - r1, 0.0) ** 2 + (z - h) ** 2
    return jnp.where(caps > 0.5, jnp.minimum(side, jnp.minimum(bottom, top)), side)


def cylinder(p, q):
    return _revolved(q, p[0], p[0], p[1], p[2])


def cone(p, q):
    return _revolved(q, p[0], p[1], p[2], p[3])


def sphere(p, q):
    return (_sqrt(jnp.sum(q * q, axis=1)) - p[0]) ** 2


def torus(p, q):
    return (_sqrt((_rho(q) - p[0]) ** 2 + q[:, 2] ** 2) - p[1]) ** 2


KERNELS = {"plane": plane, "rectangle": rectangle, "disc": disc, "box": box,
           "cylinder": cylinder, "cone": cone, "sphere": sphere, "torus": torus}


# Surface area of one instance from its packed parameters (m^2). A plane is unbounded: 0, it is
# never penalised for its extent (see fit.objective's area term).
_PI = 3.141592653589793


def _cone_area(p):
    r0, r1, h, caps = p[0], p[1], p[2], p[3]
    side = _PI * (r0 + r1) * _sqrt(h * h + (r0 - r1) ** 2)
    return side + jnp.where(caps > 0.5, _PI * (r0 * r0 + r1 * r1), 0.0)


AREAS = {
    "plane": lambda p: jnp.asarray(0.0),
    "rectangle": lambda p: p[0] * p[1],
    "disc": lambda p: _PI * p[0] ** 2,
    "box": lambda p: 2 * (p[0] * p[1] + p[1] * p[2] + p[2] * p[0]),
    "cylinder": lambda p: 2 * _PI * p[0] * p[1] + jnp.where(p[2] > 0.5, 2 * _PI * p[0] ** 2, 0.0),
    "cone": _cone_area,
    "sphere": lambda p: 4 * _PI * p[0] ** 2,
    "torus": lambda p: 4 * _PI ** 2 * p[0] * p[1],
}


def kernel(kind: str):
    """The squared-distance kernel of a kind, B-spline patches (`bspline[du,dv,nu,nv]`) and rigid
    meshes (`mesh[...]`) included."""
    if bspline.is_bspline(kind):
        return bspline.kernel(kind)
    if mesh.is_mesh(kind):
        return mesh.kernel(kind)
    return KERNELS[kind]


def area(kind: str):
    if bspline.is_bspline(kind):
        return bspline.area_fn(kind)
    if mesh.is_mesh(kind):
        return mesh.area_fn(kind)
    return AREAS[kind]


def has_feet(kind: str) -> bool:
    """Kinds whose distance starts from a search that a fit warm-starts (see warm_kernel)."""
    return bspline.is_bspline(kind) or mesh.is_mesh(kind)


def feet(kind: str):
    """(p, q) -> the closest-point search's result for q: (n, 2) patch parameters, or (n, K)
    candidate triangles."""
    return bspline.feet(kind) if bspline.is_bspline(kind) else mesh.feet(kind)


def warm_kernel(kind: str):
    """(p, q, feet) -> squared distances, the search started from `feet`."""
    return bspline.kernel_warm(kind) if bspline.is_bspline(kind) else mesh.kernel_warm(kind)
