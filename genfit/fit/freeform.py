"""Paper 2's model-to-data matching: a freeform template against a region of interest.

e(theta) = sum_i w_i min_j |s_i(theta) - v_j| / sum_i w_i: the mean distance from n samples s_i on
the template (fixed surface parameters, area weights w_i) to the nearest data point v_j of the
region of interest, the integral form of the directed Hausdorff distance. It measures from the
model, so data beyond the template cost nothing; `require` constraints keep the template from
degenerating (collapsing onto a few points scores e = 0), as paper 2 warns.

The nearest data point is found by brute force inside one XLA program (n x m distances, no index
to rebuild, see _nearest_rows): at paper 2's sizes (595 samples, 1154 points) that is ~0.7 M
distances, about half a millisecond, and the minimum is differentiable almost everywhere, so the
polish uses gradients.
The search that drives it lives in fit.match.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from genfit.diagnostics import UsageError
from genfit.fit.objective import BATCH
from genfit.jaxcfg import jax, jnp
from genfit.problem import FitProblem

TEMPLATE_SAMPLES = 595                   # paper 2's n
FORMULA = "e = sum_i w_i min_j |s_i - v_j| / sum_i w_i (template samples s_i, area weights w_i, data v_j)"


def _pad(data: np.ndarray):
    n = len(data)
    m = 128 * -(-n // 128)  # the region is fixed during a fit: little padding, one compilation
    pts = np.concatenate([data, np.repeat(data[:1], m - n, axis=0)]) if m > n else data
    mask = np.zeros(m, bool)
    mask[:n] = True
    return pts, mask


@dataclass
class ModelToData:
    """The metric with the interface of fit.objective.Objective (s2 and rho are ignored), so the
    global search and the polish drive it unchanged."""

    n_template: int
    _value: object
    _grad: object
    _batch: object
    consts: object = None  # (penalty, cover): arguments, not constants of the program, so a
    kind: str = "model-to-data"  # new region reuses the compiled program (persistent cache)

    def value(self, theta, points, s2=0.0, rho=0.0, size: int = 0):
        p, m = _pad(np.asarray(points, float))
        return self._value(jnp.asarray(theta, float), p, m, self.consts)

    def values(self, thetas, points, s2=0.0, rho=0.0, single: bool = False):
        thetas = np.asarray(thetas, float)  # single: ignored (the nearest points are found in float32)
        if len(thetas) == 0:
            return np.zeros(0)
        p, m = _pad(np.asarray(points, float))
        k = BATCH * -(-len(thetas) // BATCH)
        batch = np.concatenate([thetas, np.repeat(thetas[:1], k - len(thetas), axis=0)])
        return np.asarray(self._batch(batch, p, m, self.consts))[:len(thetas)]

    def value_and_grad(self, theta, points, s2=0.0, rho=0.0, size: int = 0, free=None):
        p, m = _pad(np.asarray(points, float))
        t = jnp.asarray(theta, float)
        return self._value(t, p, m, self.consts), self._grad(t, p, m, self.consts)


def data_surface(data: np.ndarray, k: int = 10) -> np.ndarray:
    """Rows (x, y, z, nx, ny, nz, r) of the region: each point with the normal of its k nearest
    neighbours' plane (PCA) and r, its distance to the 4th nearest (the local point spacing).
    (A local quadric instead of the plane was tried: at paper 2's density, 0.6 mm spacing on a
    3 mm ridge, its neighbourhood flattens the ridge and biases w and h more, not less.)"""
    from scipy.spatial import cKDTree
    tree = cKDTree(data)
    k = min(k, len(data))
    dist, nn = tree.query(data, k=k)
    nb = data[nn] - data[nn].mean(1, keepdims=True)
    normals = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))[1][:, :, 0]
    r = dist[:, min(4, k - 1)]
    return np.concatenate([data, normals, r[:, None]], axis=1)


INDEX_BITS_MAX = 16  # regions of up to 2^16 points take the packed minimum (_nearest_rows)


def _nearest_rows(d2, rows):
    """rows[argmin_j d2[i, j]] for each i; d2 (m, n) float32, >= 0 and finite (an inf would
    become a NaN once its low bits carry an index).

    For n <= 2^INDEX_BITS_MAX the index rides in the low mantissa bits of d2 and one float
    minimum finds value and index together: on XLA CPU that fuses with the distances (595 x 1280:
    0.5-0.6 ms against 1.1-1.3 ms for a one-hot product, 1.7 ms for argmin and a gather). Points
    whose squared distances agree to 2^(bits - 23) relative (0.02% at 1280 points) tie, and the
    lower index wins. Larger regions take the one-hot product."""
    n = d2.shape[1]
    bits = max(1, int(np.ceil(np.log2(n))))
    if bits > INDEX_BITS_MAX:
        hot = (d2 <= jnp.min(d2, axis=1, keepdims=True)).astype(jnp.float32)
        return (hot @ rows.astype(jnp.float32)) / jnp.sum(hot, axis=1, keepdims=True)
    low = (1 << bits) - 1
    key = (jax.lax.bitcast_convert_type(d2, jnp.int32) & ~low) | jnp.arange(n, dtype=jnp.int32)[None, :]
    best = jax.lax.bitcast_convert_type(jnp.min(jax.lax.bitcast_convert_type(key, jnp.float32), axis=1), jnp.int32)
    return jnp.take(rows, best & low, axis=0)


def make_model_to_data(problem: FitProblem, n_template: int, penalty: float, surface: bool = True,
                       cover: float | None = None) -> ModelToData:
    """The metric over packed data rows (see data_surface). surface=False: paper 2's literal
    distance to the nearest data point. surface=True: to that point's tangent plane, plus how far
    the sample lies beyond the point's own patch (its spacing r) within the plane, so a sample
    past the data's edge still pays; at a match it is near the noise, not the point spacing.
    penalty: what a candidate violating a `require` costs at least (say the region's size), so
    it is worse than any template that is merely far from the data.
    cover: for the global search only, add the mean over the region's points of their distance
    to the nearest template sample, capped at `cover` (m). The directed distance alone cannot
    tell a flattened template lying on the flat base from the ridge on the ridge (both match
    the data they touch); the points the template leaves unexplained can."""
    if problem.template is None:
        raise UsageError("this model cannot be sampled for the model-to-data metric", field="--metric")
    viol = problem.violation or (lambda theta: 0.0)

    use_cover = cover is not None

    def e(theta, rows, mask, consts):
        penalty, cap = consts[0], consts[1]
        s, w = problem.template(theta, n_template)
        # the nearest data point of each sample, chosen in float32 (coordinates are relative to
        # the region, so 1e-7 relative is nanometres); distances themselves are float64
        s32, d32 = jax.lax.stop_gradient(s).astype(jnp.float32), rows[:, :3].astype(jnp.float32)
        d2 = jnp.sum(s32 * s32, 1)[:, None] - 2 * s32 @ d32.T + jnp.sum(d32 * d32, 1)[None, :]
        d2 = jnp.where(mask[None, :], jnp.maximum(d2, 0.0), 1e38)  # finite: see _nearest_rows
        near = jax.lax.stop_gradient(_nearest_rows(d2, rows).astype(s.dtype))
        off = s - near[:, :3]
        if surface:
            along = jnp.sum(off * near[:, 3:6], axis=1)
            side = jnp.sqrt(jnp.maximum(jnp.sum(off * off, 1) - along ** 2, 0.0) + 1e-30)
            beyond = jnp.maximum(side - near[:, 6], 0.0)
            dmin = jnp.sqrt(along ** 2 + beyond ** 2 + 1e-18)
        else:
            dmin = jnp.sqrt(jnp.sum(off * off, 1) + 1e-30)
        val = jnp.sum(w * dmin) / jnp.maximum(jnp.sum(w), 1e-30)
        if use_cover:
            back = jnp.sqrt(jnp.maximum(jnp.min(jnp.where(w[:, None] > 0, d2, jnp.inf), axis=0), 0.0))
            back = jnp.where(mask, jnp.minimum(back, cap), 0.0)
            val = val + jnp.sum(back) / jnp.sum(mask)
        v = viol(theta)
        return val + jnp.where(v > 0, penalty * (1.0 + v / penalty), 0.0)

    # a plain loop over the candidates: vmapped chunks (fit.objective.chunked_map) made the ridge's
    # search 1.9x slower (the nearest-row gather batches badly)
    batch = jax.jit(lambda thetas, data, mask, c: jax.lax.map(lambda t: e(t, data, mask, c), thetas))
    return ModelToData(n_template, jax.jit(e), jax.jit(jax.grad(e)), batch,
                       jnp.asarray([penalty, cover if use_cover else 0.0], float))


def time_one(obj: ModelToData, theta, data, reps: int = 20) -> float:
    """Median time of one evaluation at full density (ms), for the record."""
    p, m = _pad(np.asarray(data, float))
    t = jnp.asarray(theta, float)
    obj._value(t, p, m, obj.consts).block_until_ready()
    times = []
    for _ in range(reps):
        a = time.perf_counter()
        obj._value(t, p, m, obj.consts).block_until_ready()
        times.append(time.perf_counter() - a)
    return float(np.median(times) * 1000)

