"""Tensor-product B-spline surface patches: basis, evaluation, closest point, area, samples.

A patch has a control net `(nu, nv, 3)` and degrees `(du, dv)` on clamped uniform knot vectors
over [0, 1] (the surface passes through the net's corners). Its kind string carries that static
structure, `bspline[du,dv,nu,nv]`, so compiled kernels know their shapes; the packed parameters
are the net, flattened, in the part's local frame.

The distance from a point to the patch is the distance to its closest point: start at the
nearest sample of a tessellation (8 per knot span and direction), then Gauss-Newton steps on
(u, v) clamped to the domain, so points beyond the patch measure to its boundary. The parameters
of the foot point are held constant for the derivatives (envelope theorem: the derivative of a
minimum over (u, v) is the partial derivative at the minimiser), so gradients reach the net and
the pose through the surface point alone.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from genfit.compiler.kinds import is_bspline, kind_name, knots, parse_kind  # noqa: F401 (bspline.knots ...)
from genfit.jaxcfg import jax, jnp

GRID_PER_SPAN = 8       # tessellation samples per knot span (start points of the closest-point search)
NEWTON_STEPS = 5
_EPS = 1e-24


def basis(u, t: np.ndarray, d: int, xp=jnp):
    """Cox-de Boor: values of all n = len(t) - d - 1 basis functions at u (m,) -> (m, n).
    xp: jax.numpy (traced) or numpy (static tables); the knots are static."""
    L = len(t)
    u = xp.where(u < 0.0, 0.0, xp.where(u > 1.0, 1.0, u))  # not clip: its derivative is 1/2 at 0 and 1
    left, right = t[:-1], t[1:]
    N = ((u[:, None] >= left) & (u[:, None] < right)).astype(float)
    last = np.zeros(L - 1)
    last[np.nonzero(t[:-1] < t[1:])[0][-1]] = 1.0  # u = 1 belongs to the last non-empty span
    N = xp.where(u[:, None] >= 1.0, last, N)
    for k in range(1, d + 1):
        da = t[k:L - 1] - t[:L - 1 - k]
        db = t[k + 1:L] - t[1:L - k]
        a = xp.where(da > 0, (u[:, None] - t[:L - 1 - k]) / np.where(da > 0, da, 1.0), 0.0)
        b = xp.where(db > 0, (t[k + 1:L] - u[:, None]) / np.where(db > 0, db, 1.0), 0.0)
        N = a * N[:, :-1] + b * N[:, 1:]
    return N


@lru_cache(maxsize=64)
def span_tables(n: int, d: int) -> np.ndarray:
    """(n - d, d + 1, d + 1): on knot span s of the clamped uniform knots, the d + 1 basis
    functions that do not vanish there (N_s .. N_s+d) as polynomials in the span's own coordinate
    x in [0, 1], coefficient of x^p last. Exact: fitted through d + 1 Cox-de Boor values per span
    (each piece is a polynomial of degree d)."""
    t, ns = knots(n, d), n - d
    x = np.linspace(0.0, 1.0, d + 1) if d else np.array([0.5])
    V = np.vander(x, d + 1, increasing=True)
    out = np.zeros((ns, d + 1, d + 1))
    for s in range(ns):
        vals = basis((s + x) / ns, t, d, np)[:, s:s + d + 1]  # (points, functions)
        out[s] = np.linalg.solve(V, vals).T
    return out


def patch_poly(net, du: int, dv: int):
    """The patch as one bivariate polynomial per pair of knot spans: (nsu * nsv, (du + 1) *
    (dv + 1) * 3) coefficients of x^p y^q, linear in the net; computed once per theta, so a point
    costs one row gather and two Horner passes (on XLA CPU about half the time of contracting the
    whole basis with the whole net, and the same for any net size)."""
    nu, nv = net.shape[0], net.shape[1]
    nsu, nsv = nu - du, nv - dv
    iu = np.arange(nsu)[:, None] + np.arange(du + 1)[None]
    iv = np.arange(nsv)[:, None] + np.arange(dv + 1)[None]
    P = net[iu[:, None, :, None], iv[None, :, None, :]]  # (nsu, nsv, du+1, dv+1, 3)
    A = jnp.einsum("sap,tbq,stabk->stpqk", span_tables(nu, du), span_tables(nv, dv), P)
    return A.reshape(nsu * nsv, (du + 1) * (dv + 1) * 3)


def _span(u, ns: int):
    """Span index and local coordinate of u, clamped to [0, 1] (u = 1 in the last span)."""
    u = jnp.where(u < 0.0, 0.0, jnp.where(u > 1.0, 1.0, u))
    y = u * ns
    s = jnp.clip(jnp.floor(y), 0, ns - 1)
    return s.astype(jnp.int32), y - s


def _horner(c, x, deg: int):
    """sum_p c[:, p] x^p and its x-derivative, c (m, deg + 1, ...)."""
    x = x.reshape(x.shape + (1,) * (c.ndim - 2))
    val, der = c[:, deg], deg * c[:, deg]
    for p in range(deg - 1, -1, -1):
        val = val * x + c[:, p]
        if p > 0:
            der = der * x + p * c[:, p]
    return val, (der if deg else jnp.zeros_like(val))


def surface_poly(A, u, v, shape: tuple[int, int, int, int]):
    """S(u, v), Su, Sv (m, 3) from patch_poly's coefficients; shape = (du, dv, nu, nv)."""
    du, dv, nu, nv = shape
    nsu, nsv = nu - du, nv - dv
    su, x = _span(u, nsu)
    sv, y = _span(v, nsv)
    c = jnp.take(A, su * nsv + sv, axis=0).reshape(-1, du + 1, dv + 1, 3)
    cy, dcy = _horner(jnp.swapaxes(c, 1, 2), y, dv)  # (m, du+1, 3): Horner over y first
    S, Sx = _horner(cy, x, du)
    Sy, _ = _horner(dcy, x, du)
    return S, Sx * nsu, Sy * nsv


def surface(net, u, v, du: int, dv: int):
    """Points S(u, v) (m, 3) with first derivatives Su, Sv (m, 3) of the net (nu, nv, 3)."""
    nu, nv = net.shape[0], net.shape[1]
    return surface_poly(patch_poly(net, du, dv), u, v, (du, dv, nu, nv))


@lru_cache(maxsize=64)
def _static(du: int, dv: int, nu: int, nv: int):
    tu, tv = knots(nu, du), knots(nv, dv)
    gu = np.linspace(0, 1, GRID_PER_SPAN * (nu - du) + 1)
    gv = np.linspace(0, 1, GRID_PER_SPAN * (nv - dv) + 1)
    Bu, Bv = basis(gu, tu, du, np), basis(gv, tv, dv, np)
    return tu, tv, gu, gv, Bu, Bv


def grid_points(net, du: int, dv: int):
    """The tessellation (Gu, Gv, 3) and its parameters."""
    nu, nv = net.shape[0], net.shape[1]
    _, _, gu, gv, Bu, Bv = _static(du, dv, nu, nv)
    return jnp.einsum("ai,ijk,bj->abk", Bu, net, Bv), gu, gv


def closest_uv(net, q, du: int, dv: int):
    """(u, v) of the closest surface point to each of q (n, 3), not differentiated."""
    net = jax.lax.stop_gradient(net)
    q = jax.lax.stop_gradient(q)
    G, gu, gv = grid_points(net, du, dv)
    flat = G.reshape(-1, 3)
    d2 = jnp.sum(q * q, 1)[:, None] - 2 * q @ flat.T + jnp.sum(flat * flat, 1)[None, :]
    k = jnp.argmin(d2, axis=1)
    u = jnp.asarray(gu)[k // len(gv)]
    v = jnp.asarray(gv)[k % len(gv)]
    return newton_uv(patch_poly(net, du, dv), q, u, v, (du, dv, net.shape[0], net.shape[1]), NEWTON_STEPS)


def newton_uv(A, q, u, v, shape: tuple[int, int, int, int], steps: int):
    """Gauss-Newton steps on the foot parameters (u, v) of q, from the given start, clamped to
    the domain; a step moves at most two tessellation cells; at an edge of the domain a step
    pushing outward becomes a step along the edge; the best (u, v) seen is returned, so no step
    makes the distance worse than the start's. A: patch_poly's coefficients, shape = (du, dv,
    nu, nv). Not differentiated."""
    A, q = jax.lax.stop_gradient(A), jax.lax.stop_gradient(q)
    du, dv, nu, nv = shape
    hu, hv = 2.0 / (GRID_PER_SPAN * (nu - du)), 2.0 / (GRID_PER_SPAN * (nv - dv))

    def step(_, c):
        # one loop body, traced and compiled once (unrolled, the steps made every program that
        # measures to a patch several times larger: slower to trace, lower and load from cache)
        u, v, best_u, best_v, best_d = c
        S, Su, Sv = surface_poly(A, u, v, shape)
        r = S - q
        d2 = jnp.sum(r * r, 1)
        better = d2 < best_d
        best_u, best_v = jnp.where(better, u, best_u), jnp.where(better, v, best_v)
        best_d = jnp.minimum(d2, best_d)
        a, b, c = jnp.sum(Su * Su, 1), jnp.sum(Su * Sv, 1), jnp.sum(Sv * Sv, 1)
        gu_, gv_ = jnp.sum(Su * r, 1), jnp.sum(Sv * r, 1)
        lam = 1e-9 * (a + c) + _EPS
        det = (a + lam) * (c + lam) - b * b
        det = jnp.where(jnp.abs(det) > _EPS, det, _EPS)
        su = -((c + lam) * gu_ - b * gv_) / det
        sv = -((a + lam) * gv_ - b * gu_) / det
        out_u = ((u <= 0.0) & (su < 0)) | ((u >= 1.0) & (su > 0))
        out_v = ((v <= 0.0) & (sv < 0)) | ((v >= 1.0) & (sv > 0))
        su, sv = jnp.where(out_v, -gu_ / (a + lam), su), jnp.where(out_u, -gv_ / (c + lam), sv)
        su, sv = jnp.where(out_u, 0.0, su), jnp.where(out_v, 0.0, sv)
        u = jnp.clip(u + jnp.clip(su, -hu, hu), 0.0, 1.0)
        v = jnp.clip(v + jnp.clip(sv, -hv, hv), 0.0, 1.0)
        return u, v, best_u, best_v, best_d

    # steps + 1 evaluations: the start and each step's result (the last step's move is unused)
    init = (u, v, u, v, jnp.full(q.shape[:1], jnp.inf, dtype=q.dtype))
    _, _, best_u, best_v, _ = jax.lax.fori_loop(0, steps + 1, step, init)
    return jax.lax.stop_gradient(best_u), jax.lax.stop_gradient(best_v)


WARM_STEPS = 2  # Newton steps from the last call's foot points (paper 2's warm start)


@lru_cache(maxsize=64)
def kernel_warm(kind: str):
    """(p, q, uv (n, 2)) -> squared distances, starting the closest-point search at uv (the feet of
    a nearby theta) instead of the tessellation: no grid search."""
    du, dv, nu, nv = parse_kind(kind)

    def f(p, q, uv):
        A = patch_poly(jnp.reshape(p, (nu, nv, 3)), du, dv)
        u, v = newton_uv(A, q, uv[:, 0], uv[:, 1], (du, dv, nu, nv), WARM_STEPS)
        S, _, _ = surface_poly(A, u, v, (du, dv, nu, nv))
        return jnp.sum((S - q) ** 2, axis=1)
    return f


@lru_cache(maxsize=64)
def feet(kind: str):
    """(p, q) -> (n, 2) foot parameters of the closest points."""
    du, dv, nu, nv = parse_kind(kind)

    def f(p, q):
        return jnp.stack(closest_uv(jnp.reshape(p, (nu, nv, 3)), q, du, dv), axis=1)
    return f


@lru_cache(maxsize=64)
def kernel(kind: str):
    """Squared distance kernel (p, q) -> (n,) of a patch kind (see sdf.KERNELS)."""
    du, dv, nu, nv = parse_kind(kind)

    def f(p, q):
        net = jnp.reshape(p, (nu, nv, 3))
        u, v = closest_uv(net, q, du, dv)
        S, _, _ = surface(net, u, v, du, dv)
        return jnp.sum((S - q) ** 2, axis=1)
    return f


def area_fn(kind: str):
    """Surface area (m^2) from the tessellation's quads."""
    du, dv, nu, nv = parse_kind(kind)

    def f(p):
        G, _, _ = grid_points(jnp.reshape(p, (nu, nv, 3)), du, dv)
        a = G[1:, 1:] - G[:-1, :-1]
        b = G[:-1, 1:] - G[1:, :-1]
        c = jnp.cross(a, b)
        return 0.5 * jnp.sum(jnp.sqrt(jnp.sum(c * c, axis=-1) + _EPS))
    return f


def template_grid(kind: str, n: int):
    """About n parameter pairs at the centres of an even grid, with the shape (mu, mv) chosen
    from the net's proportions; static (numpy)."""
    du, dv, nu, nv = parse_kind(kind)
    ratio = max(nu - du, 1) / max(nv - dv, 1)
    mu = max(2, int(round(np.sqrt(n * ratio))))
    mv = max(2, int(round(n / mu)))
    u = (np.arange(mu) + 0.5) / mu
    v = (np.arange(mv) + 0.5) / mv
    U, V = np.meshgrid(u, v, indexing="ij")
    return U.reshape(-1), V.reshape(-1), 1.0 / (mu * mv)


def basis_deriv_np(u: np.ndarray, t: np.ndarray, d: int) -> np.ndarray:
    """Derivatives of the n basis functions at u (numpy): d/du N_i,d = d N_i,d-1 / (t_i+d - t_i)
    - d N_i+1,d-1 / (t_i+d+1 - t_i+1)."""
    n = len(t) - d - 1
    if d == 0:
        return np.zeros((len(u), n))
    low = basis(u, t, d - 1, np)  # n + 1 functions of degree d - 1 on the same knots
    a = t[d:d + n] - t[:n]
    b = t[d + 1:d + 1 + n] - t[1:n + 1]
    return d * (np.where(a > 0, low[:, :n] / np.where(a > 0, a, 1), 0)
                - np.where(b > 0, low[:, 1:n + 1] / np.where(b > 0, b, 1), 0))


@lru_cache(maxsize=64)
def _template_tables(kind: str, n: int):
    du, dv, nu, nv = parse_kind(kind)
    u, v, cell = template_grid(kind, n)
    tu, tv = knots(nu, du), knots(nv, dv)
    return (basis(u, tu, du, np), basis_deriv_np(u, tu, du), basis(v, tv, dv, np), basis_deriv_np(v, tv, dv), cell)


def template_samples(kind: str, p, n: int):
    """Points (m, 3) on the patch at about n fixed parameters (template_grid) and their area
    weights |Su x Sv| du dv (m,): the samples of paper 2's integral distance. The basis tables
    are static, so a call is three small contractions."""
    du, dv, nu, nv = parse_kind(kind)
    Bu, dBu, Bv, dBv, cell = _template_tables(kind, n)
    net = jnp.reshape(p, (nu, nv, 3))
    S = jnp.einsum("mi,ijk,mj->mk", Bu, net, Bv)
    Su = jnp.einsum("mi,ijk,mj->mk", dBu, net, Bv)
    Sv = jnp.einsum("mi,ijk,mj->mk", Bu, net, dBv)
    c = jnp.cross(Su, Sv)
    return S, jnp.sqrt(jnp.sum(c * c, axis=1) + _EPS) * cell


def sample(kind: str, p: np.ndarray, m: int, rng: np.random.Generator):
    """m points uniform by area on the patch, with unit normals (Su x Sv), numpy."""
    du, dv, nu, nv = parse_kind(kind)
    net = jnp.asarray(np.reshape(p, (nu, nv, 3)))
    u, v = rng.random(4 * m + 64), rng.random(4 * m + 64)
    S, Su, Sv = (np.asarray(a) for a in surface(net, jnp.asarray(u), jnp.asarray(v), du, dv))
    c = np.cross(Su, Sv)
    w = np.linalg.norm(c, axis=1)
    if not np.isfinite(w).all() or w.sum() <= 0:
        raise ValueError("the B-spline patch has no area (its control net is degenerate)")
    pick = rng.choice(len(u), size=m, p=w / w.sum())
    nrm = c[pick] / np.maximum(w[pick, None], 1e-300)
    return S[pick], nrm


def area_np(kind: str, p: np.ndarray) -> float:
    """Area of the tessellation (numpy, exact zero for a net without area)."""
    du, dv, nu, nv = parse_kind(kind)
    _, _, _, _, Bu, Bv = _static(du, dv, nu, nv)
    G = np.einsum("ai,ijk,bj->abk", Bu, np.reshape(np.asarray(p, float), (nu, nv, 3)), Bv)
    c = np.cross(G[1:, 1:] - G[:-1, :-1], G[:-1, 1:] - G[1:, :-1])
    return float(0.5 * np.sum(np.linalg.norm(c, axis=-1)))
