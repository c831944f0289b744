"""Rigid frames (R, t) in JAX: columns of R are the local x, y, z axes in world coordinates.

A frame of constant axes (numpy arrays: the evaluator's `+z`, numbers) is computed in numpy
(compiler.canonical's, the frames of result.json's primitives):
a column row's 40 columns traced ~30 JAX operations each for the same vertical frame (~0.4 s
of a fresh process's compile), and the part table (compiler.part_table) gets the frame as
constants instead of operations."""
from __future__ import annotations

import numpy as np

from genfit.compiler import canonical
from genfit.jaxcfg import jnp

_EPS = canonical.EPS


def _constant(*vs) -> bool:
    return all(isinstance(v, (np.ndarray, float, int, tuple, list)) for v in vs)


def normalize(v):
    if _constant(v):
        return canonical.normalized(v)
    return v / jnp.sqrt(jnp.maximum(jnp.sum(v * v), _EPS))


def frame_from_z(z):
    """A right-handed frame whose z axis is `z` (normalised); x chosen smoothly away from z."""
    if _constant(z):
        return canonical.frame_from_z(z)
    z = normalize(jnp.asarray(z, float))
    helper = jnp.where(jnp.abs(z[0]) < 0.9, jnp.array([1.0, 0.0, 0.0]), jnp.array([0.0, 1.0, 0.0]))
    return frame_zx(z, helper)


def frame_zx(z, x):
    """Frame with z along `z` and x along the part of `x` orthogonal to it."""
    if _constant(z, x):
        return canonical.frame_zx(z, x)
    z = normalize(jnp.asarray(z, float))
    x = jnp.asarray(x, float)
    x = normalize(x - jnp.dot(x, z) * z)
    y = jnp.cross(z, x)
    return jnp.stack([x, y, z], axis=1)


def rot_axis(axis, angle):
    """Rotation by `angle` (rad) about `axis` (Rodrigues)."""
    k = normalize(jnp.asarray(axis, float))
    kx = jnp.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return jnp.eye(3) + jnp.sin(angle) * kx + (1 - jnp.cos(angle)) * (kx @ kx)


def rot_ypr(yaw, pitch, roll):
    """R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return rot_axis(jnp.array([0.0, 0.0, 1.0]), yaw) @ rot_axis(jnp.array([0.0, 1.0, 0.0]), pitch) \
        @ rot_axis(jnp.array([1.0, 0.0, 0.0]), roll)


def compose(a, b):
    """(Ra, ta) after (Rb, tb)."""
    (ra, ta), (rb, tb) = a, b
    return ra @ rb, ra @ tb + ta


def rot_vec(r):
    """Rotation of the rotation vector r (axis times angle, rad): the exponential map. Smooth,
    with no gimbal lock, for |r| < 2 pi; the box [-pi, pi]^3 holds every orientation."""
    r = jnp.asarray(r, float)
    th2 = jnp.sum(r * r)
    th = jnp.sqrt(jnp.maximum(th2, _EPS))
    small = th2 < 1e-8
    a = jnp.where(small, 1 - th2 / 6, jnp.sin(th) / th)
    b = jnp.where(small, 0.5 - th2 / 24, (1 - jnp.cos(th)) / jnp.where(small, 1.0, th2))
    k = jnp.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    return jnp.eye(3) + a * k + b * (k @ k)
