"""Surface samples of a model at fixed surface parameters (JAX): paper 2's template points.

The model-to-data metric measures from n samples on the model to the data, so the samples must
move with theta, differentiably, and stay put on the surface between calls: each part is sampled
at one fixed grid of its own surface parameters, each sample weighted by the area it stands for
(the integral form of paper 2's directed distance).
"""
from __future__ import annotations

import math

import numpy as np

from genfit.compiler import bspline, mesh
from genfit.diagnostics import ModelError
from genfit.jaxcfg import jnp

SAMPLED_KINDS = ("B-spline patches (bspline)", "meshes (mesh)", "rectangle")


def local_samples(kind: str, p, n: int):
    """(points (m, 3) in the part's frame, area weights (m,)) for about n samples."""
    if bspline.is_bspline(kind):
        return bspline.template_samples(kind, p, n)
    if mesh.is_mesh(kind):
        return mesh.template_samples(kind, n)
    if kind == "rectangle":
        m = max(2, int(math.ceil(math.sqrt(n))))
        g = (np.arange(m) + 0.5) / m - 0.5
        U, V = (a.reshape(-1) for a in np.meshgrid(g, g, indexing="ij"))
        pts = jnp.stack([U * p[0], V * p[1], jnp.zeros(m * m)], axis=1)
        return pts, jnp.full(m * m, 1.0 / (m * m)) * p[0] * p[1]
    raise ModelError(f"the model-to-data metric samples the model's surface, and a {kind} part cannot be "
                     f"sampled yet", None, hint="it works with " + " and ".join(SAMPLED_KINDS) +
                     "; use --metric data-to-model for other shapes")


def model_samples(parts, n: int, origin):
    """Samples of all parts (each gets n / len(parts)) relative to `origin`: points (m, 3) and
    weights (m,), zero for parts an integer parameter switches off."""
    k = max(4, n // max(len(parts), 1))
    pts, wts = [], []
    for q in parts:
        loc, w = local_samples(q.kind, q.p, k)
        pts.append(loc @ jnp.asarray(q.R).T + (q.t - origin))
        wts.append(w if q.mask is True else jnp.where(q.mask, w, 0.0))
    return jnp.concatenate(pts), jnp.concatenate(wts)
