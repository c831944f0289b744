"""Rigid frames (R, t) in JAX: columns of R are the local x, y, z axes in world coordinates."""
from __future__ import annotations

from genfit.jaxcfg import jnp

_EPS = 1e-24


def normalize(v):
    return v / jnp.sqrt(jnp.maximum(jnp.sum(v * v), _EPS))


def frame_from_z(z):
    """A right-handed frame whose z axis is `z` (normalised); x chosen smoothly away from z."""
    z = normalize(jnp.asarray(z, float))
    helper = jnp.where(jnp.abs(z[0]) < 0.9, jnp.array([1.0, 0.0, 0.0]), jnp.array([0.0, 1.0, 0.0]))
    return frame_zx(z, helper)


def frame_zx(z, x):
    """Frame with z along `z` and x along the part of `x` orthogonal to it."""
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
