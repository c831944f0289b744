"""Paper 1's objective F = sum_i 1 - exp(-d_i^2 / sigma^2), and least squares for comparison."""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from genfit.cloud import bbox
from genfit.jaxcfg import jax, jnp
from genfit.problem import FitProblem

OBJECTIVES = ("robust", "lsq")
FORWARD_MODE_MAX_DIM = 24


BATCH = 16  # candidates scored side by side in one vectorised step (chunked_map)


def chunked_map(f, thetas):
    """f over the rows of thetas (a multiple of BATCH): a loop inside XLA over chunks of BATCH
    candidates, each chunk vmapped. On XLA CPU a plain lax.map runs one candidate's kernel at a
    time and a whole vmap holds every candidate's temporaries; chunks of 16 were the fastest of
    the three for every standard model (one DE generation on 10k points, float32: a plane 12.7 ->
    1.2 ms, a 6-step stairway 104 -> 13 ms, a box 37 -> 28 ms, a column row 4.9 -> 4.5 ms)."""
    dim = thetas.shape[1]
    return jax.lax.map(jax.vmap(f), thetas.reshape(-1, BATCH, dim)).reshape(-1)


def robust_sum(d2, s2, w):
    """Paper 1's sum of 1 - exp(-d^2 / sigma^2) over points with weights w (0: padding)."""
    return jnp.sum(w * -jnp.expm1(-d2 / s2))


def sigma_for_noise(eps: float) -> float:
    """sigma with psi(eps) = 1/2: a point at the noise distance weighs half (paper 1)."""
    return eps / math.sqrt(math.log(2.0))


def padded_size(n: int) -> int:
    """The size a batch of candidates' points (`values`: the global search's subsample, fixed per
    fit) is padded to: a ladder of 2^(k/4), at most 19% padding. Other point sets go in `blocks`."""
    if n <= 1024:
        return 1024
    return int(math.ceil(2 ** (math.ceil(4 * math.log2(n)) / 4)))


def pad_points(points):
    """(points padded to padded_size by repeating the first, weights: 1 for the real points, 0
    for the padding)."""
    return _pad_to(points, padded_size(len(points)))


def _pad_to(points, m: int):
    """(points padded to m rows by repeating the first, weights: 1 for the real rows, 0 for the
    padding)."""
    points = np.asarray(points, float)
    n = len(points)
    w = np.zeros(m)
    w[:n] = 1.0
    if m > n:
        fill = points[:1] if n else np.zeros((1, 3))
        points = np.concatenate([points, np.repeat(fill, m - n, axis=0)])
    return points, w


@dataclass
class Objective:
    """value(theta, points, s2, rho), values(thetas (S, dim), points, s2, rho) -> (S,),
    value_and_grad(theta, points, s2, rho, free); rho: background density of the area prior (see
    make_objective).

    The sums over points run over blocks of a few fixed sizes (`blocks`), the terms of theta
    alone (prior, `require` penalty) counted with the first: every point set, whatever its size,
    runs on one of a few compiled programs per kernel. In a fresh process each new shape costs
    its trace and lowering (0.1-0.7 s for a column row, even when XLA's disk cache holds the
    program): the near-sets of a scene's polish had needed ~40 of them."""

    kind: str
    _block: Callable       # theta, points, s2, w, rho, n, first -> one block's share of F
    _block_grad: Callable  # its gradient in theta
    _batch: Callable
    _curv: tuple | None = None   # (points' part, prior's part), see _curvature
    warmed: bool = False         # its polish programs compiled ahead (fit.warm)
    native: Callable | None = None  # the problem's `native` (native_of): value, values, value_and_grad

    def _shares(self, f, theta, points, s2, rho):
        """f over the blocks of points; the terms of theta alone are counted with the first."""
        theta, n = np.asarray(theta, float), float(len(points))
        return [f(theta, blk, float(s2), w, float(rho), n, float(i == 0))
                for i, (blk, w) in enumerate(blocks(points))]

    def _nat(self):
        return self.native(robust_terms) if self.native is not None else None

    def value(self, theta, points, s2, rho=0.0):
        nat = self._nat()
        out = nat.values(np.asarray(theta, float)[None], points, s2, rho, double=True) if nat is not None else None
        if out is not None:
            return float(out[0])
        return float(sum(float(v) for v in self._shares(self._block, theta, points, s2, rho)))

    def kernel_value(self, theta, points, s2, w, rho=0.0):
        """F over (device) points with weights w in one call, no blocks: the kernel alone, as
        the benchmarks time one evaluation."""
        return self._block(theta, points, s2, w, rho, jnp.sum(w), 1.0)

    def values(self, thetas, points, s2, rho=0.0, single: bool = False):
        """Objective of each row of thetas in one call (see chunked_map), no dispatch per
        candidate.
        single: evaluate in float32, 2.4x faster on XLA CPU (a 96-candidate generation of an
        11-column row on 10k points: 5.6 ms against 13.4 ms); for the global search, on points
        whose coordinates float32 resolves far below sigma (see `single_ok`).
        Batches are padded to a multiple of BATCH (repeating the first row), which also bounds
        recompiles."""
        thetas = np.asarray(thetas, float)
        if len(thetas) == 0:
            return np.zeros(0)
        nat = self._nat()
        out = nat.values(thetas, points, s2, rho, double=not single) if nat is not None else None
        if out is not None:
            return out
        p, w = pad_points(points)
        m = BATCH * -(-len(thetas) // BATCH)
        batch = np.concatenate([thetas, np.repeat(thetas[:1], m - len(thetas), axis=0)])
        if single:
            f = np.float32
            return np.asarray(self._batch(batch.astype(f), p.astype(f), f(s2), w.astype(f), f(rho)),
                              float)[:len(thetas)]
        return np.asarray(self._batch(batch, p, s2, w, rho))[:len(thetas)]

    def value_and_grad(self, theta, points, s2, rho=0.0, free=None):
        """(F, dF/dtheta); free: a (dim,) mask of the components the caller reads (the native
        kernel differences those alone, the others 0; XLA's gradient has them all)."""
        nat = self._nat()
        out = nat.value_and_grad(theta, points, s2, rho, free=free) if nat is not None else None
        if out is not None:
            return out
        g = sum(np.asarray(v, float) for v in self._shares(self._block_grad, theta, points, s2, rho))
        return self.value(theta, points, s2, rho), g

    def curvature(self, theta, points, s2, basis, rho=0.0):
        """(gradient (k,), Gauss-Newton Hessian (k, k), violation) of the robust objective along the
        k rows of `basis` (unit vectors of the free parameters), for fit.polish.newton; the
        points' part from the native kernel's squared distances and their central differences
        (Native.sq_gradients: on the 2M temple's row 0.03 s where XLA's forward mode over
        `blocks` took 0.13 s), else XLA's."""
        pts_part, prior_part = self._curv
        theta, basis = np.asarray(theta, float), np.asarray(basis, float)
        nat = self._nat()
        ug = nat.sq_gradients(theta, points, basis) if nat is not None else None
        if ug is not None:
            u, G = ug
            r, c = gn_weights(u, s2, np)
            g, H = G @ r, (G * c) @ G.T
        else:
            g, H = block_sums(lambda blk, w: pts_part(theta, blk, float(s2), w, basis), points)
        gp, Hp, v = prior_part(theta, float(rho), float(s2), basis)
        return g + np.asarray(gp), H + np.asarray(Hp), float(v)


@functools.lru_cache(maxsize=32)
def batch_violation(violation):
    """thetas (S, dim) -> (S,) `require` violations, jitted once per problem."""
    return jax.jit(jax.vmap(violation))


BLOCKS = (2048, 4096, 8192, 16384, 32768)  # the sizes `blocks` cuts point sets into


def block_size(n: int) -> int:
    """The BLOCKS size `blocks` cuts n points into: the smallest that holds them, else the largest."""
    return next((b for b in BLOCKS if b >= n), BLOCKS[-1])


def blocks(points: np.ndarray):
    """(points, weights) blocks of one of the BLOCKS sizes (the smallest that holds them all, else
    the largest), padded by repeating the first point with weight 0, so that sums over changing
    point sets run on at most len(BLOCKS) compiled programs per kernel."""
    n = len(points)
    size = block_size(n)
    for i in range(0, max(n, 1), size):
        yield _pad_to(points[i:i + size], size)


def over_blocks(f, points: np.ndarray) -> np.ndarray:
    """f (points (m, 3) -> (m, ...)) over the rows of points, in `blocks`, the padding's rows
    dropped: one compiled program per block size, whatever len(points)."""
    if len(points) == 0:
        return np.zeros(0)
    out = [np.asarray(f(blk))[:int(w.sum())] for blk, w in blocks(points)]  # real rows come first
    return out[0] if len(out) == 1 else np.concatenate(out)


def robust_terms(violation, area, s2, rho, n):
    """The robust objective's terms of theta alone, from its `require` violation and surface
    area: the area prior rho sqrt(pi) sigma A, and n (1 + v) for a violated `require` (worse than
    explaining no point at all); the XLA blocks and the native kernels' table both add these."""
    return rho * math.sqrt(math.pi) * jnp.sqrt(s2) * area + jnp.where(violation > 0, n * (1 + violation), 0.0)


def native_of(problem: FitProblem):
    """The problem's native kernels (compiler.native) for the robust objective, or None."""
    return problem.native(robust_terms) if problem.native is not None else None


def sqdistances(problem: FitProblem, theta, points: np.ndarray) -> np.ndarray:
    """(n,) squared distances of the points to the model at theta, float64: the problem's native
    kernel where it has one (compiler.native), else its XLA distance over `blocks`."""
    nat = native_of(problem)
    d2 = nat.sqdistances(theta, points) if nat is not None else None
    return d2 if d2 is not None else over_blocks(lambda q: problem.sqdistance(theta, q), points)


def distances(problem: FitProblem, theta, points: np.ndarray) -> np.ndarray:
    return np.sqrt(sqdistances(problem, theta, points))


CULL_SIGMAS = 6.0  # culled passes drop the points beyond 6 sigma: each counts 1 to within exp(-36)


def culled_value(problem: FitProblem, theta, grid, s2: float, rho: float = 0.0,
                 double: bool = True) -> float | None:
    """The robust objective at theta over the grid's alive points (fit.grid.CellGrid), visiting
    only the cells within CULL_SIGMAS sigma of the model: the native kernel sums their points
    where they lie in the grid's cell order (no gathering), and every other alive point counts
    1. None where the problem has no native kernel (the caller gathers: grid.near). Equal to the
    full scan to within exp(-36) per point. double: float64 (the polish's), else float32 (the
    search's)."""
    nat = native_of(problem)
    if nat is None or nat.kernel(double) is None or nat.kernel(True, True) is None:
        return None
    theta = np.asarray(theta, float)[None]
    tab = nat.table(theta, s2, rho, grid.n_alive)  # the parts' frames, once for the cells and their points
    r0, r1, m = grid.ranges(lambda q: np.sqrt(nat.sqdistances(theta[0], q, tab)), CULL_SIGMAS * math.sqrt(s2))
    v = nat.ranged_values(theta, grid.soa(double), r0, r1, s2, rho, grid.n_alive, double, tab)
    return None if v is None else float(v[0]) + grid.n_alive - m


def block_sums(f, points: np.ndarray) -> list[np.ndarray]:
    """The sums over `blocks` of f(block, weights) -> a tuple of arrays (weights 0 on padding)."""
    sums = None
    for blk, w in blocks(points):
        parts = [np.asarray(v, float) for v in f(blk, w)]
        sums = parts if sums is None else [a + b for a, b in zip(sums, parts)]
    return sums


def single_ok(points: np.ndarray, sigma: float) -> bool:
    """Whether float32 resolves the points' coordinates (relative to the problem's origin) to
    within 1e-3 sigma: a 40 m scene at 1 cm does; a georeferenced cloud fitted in its own
    coordinates does not."""
    return bool(len(points)) and float(np.abs(points).max()) * 2.0 ** -24 < 1e-3 * sigma


def box_volume(points: np.ndarray, box=None) -> float:
    """Volume of the points' box (m^3), each side at least 1% of the diagonal, so a flat scan
    still has a volume. box: (lo, hi) of the points, where the caller has it (a pass over 2M
    points costs ~20 ms)."""
    lo, hi = bbox(points) if box is None else (np.asarray(box[0], float), np.asarray(box[1], float))
    ext = hi - lo
    ext = np.maximum(ext, 0.01 * float(np.linalg.norm(ext)) + 1e-12)
    return float(np.prod(ext))


def background_density(points: np.ndarray, n_represented: int) -> float:
    """Points per m^3 if `n_represented` points filled the cloud's box evenly (see box_volume)."""
    return float(n_represented / box_volume(points))


def shell_density(d: np.ndarray, area: float, inner: float, outer: float) -> float:
    """Points per m^3 between `inner` and `outer` from a surface of `area` m^2, given the points'
    distances d to it: the clutter around a fitted model (the shell's volume taken as
    2 area (outer - inner), both sides; its edges make it a little more, so the estimate errs
    high). 0 for a model without area (planes)."""
    if area <= 0:
        return 0.0
    n = int(np.count_nonzero((d >= inner) & (d < outer)))
    return n / (2.0 * area * (outer - inner))


def make_objective(problem: FitProblem, kind: str = "robust") -> Objective:
    """Robust: F = sum_i 1 - exp(-d_i^2/sigma^2) + rho sqrt(pi) sigma A(theta).

    The second term is the area prior: A is the model's surface area and rho a background density
    of points per m^3 (the scan's mean, `background_density`). Points spread at density rho
    would put rho sqrt(pi) sigma A into the first sum's savings near any surface, so the prior
    exactly cancels what a surface gains from clutter: open tubes, frusta and stair treads no
    longer grow into empty space to collect stray points (paper 1: "a taller column always
    collects more points"), while a real surface, far denser than the scan's mean, is unaffected.
    """
    return _objective(problem.sqdistance, problem.violation, problem.area, problem.spec.dim, kind,
                      problem.native if kind == "robust" else None)


@functools.lru_cache(maxsize=32)
def _objective(sq, violation, area_fn, dim: int, kind: str, native=None) -> Objective:
    """make_objective's jitted functions, built once per problem's closures: a fresh jax.jit per
    fit re-traced and re-lowered every kernel for each instance and seed (~0.5-1 s a fit at 2M
    points, even with XLA's disk cache hit)."""
    viol = violation or (lambda theta: 0.0)
    area = area_fn or (lambda theta: 0.0)

    if kind == "robust":
        def block(theta, points, s2, w, rho, n, first):
            return robust_sum(sq(theta, points), s2, w) + first * robust_terms(viol(theta), area(theta), s2, rho, n)
    elif kind == "lsq":
        def block(theta, points, s2, w, rho, n, first):
            v = viol(theta)
            return jnp.sum(w * sq(theta, points)) * (1 + jnp.where(v > 0, 1e3 * (1 + v), 0.0))
    else:
        raise ValueError(kind)

    def f(theta, points, s2, w, rho):
        return block(theta, points, s2, w, rho, jnp.sum(w), 1.0)
    # forward mode for the few parameters of a model: on XLA CPU it is ~2x faster than reverse
    # mode here (185k points: 31 ms against 60 ms), reverse mode's many n-sized temporaries cost.
    # Not jax.value_and_grad: on XLA CPU its fused program returned NaN gradients for some point
    # counts (a stairway, 27,555 padded points) where jit(grad) is finite; one more forward pass
    d = jax.jacfwd if dim <= FORWARD_MODE_MAX_DIM else jax.grad
    batch = jax.jit(lambda thetas, *a: chunked_map(lambda t: f(t, *a), thetas))
    curv = _curvature(sq, viol, area) if kind == "robust" else None
    return Objective(kind, jax.jit(block), jax.jit(d(block)), batch, curv, native=native)


def gn_weights(u, s2: float, xp):
    """(rho'(u), rho'(u) / (2 u) + rho''(u)) per point, u its squared distance: the weights of
    grad u and of grad u grad u^T in the Gauss-Newton gradient and Hessian (see _curvature);
    xp: numpy or jax.numpy."""
    r = xp.exp(-u / s2) / s2
    return r, r * (0.5 / xp.maximum(u, 1e-30) - 1.0 / s2)


def _curvature(sq, viol, area):
    """(points' part, prior's part) of Objective.curvature, jitted.

    points' part: theta, points, s2, w, basis (k, dim) -> (g, H): the gradient of the sum along
    the basis and its Gauss-Newton Hessian

        H = sum_i w_i (rho'(u_i) / (2 u_i) + rho''(u_i)) g_i g_i^T,

    u_i = d_i^2, g_i its gradient, rho(u) = 1 - exp(-u / sigma^2): the exact Hessian but for the
    curvature of the distance itself (d grad^2 d, small where the points are). One forward-mode
    pass per basis vector, each reduced as it comes: no (n, k) Jacobian is held (on XLA CPU a
    stacked jacfwd was 4x slower).
    prior's part: theta, rho, s2, basis -> gradient and Hessian of rho sqrt(pi) sigma A(theta),
    and the `require` violation."""
    def pts_part(theta, points, s2, w, basis):
        u = sq(theta, points)
        r, c = gn_weights(u, s2, jnp)
        r, c = w * r, w * c
        cols = [jax.jvp(lambda t: sq(t, points), (theta,), (b,))[1] for b in basis]
        g = jnp.stack([jnp.sum(r * a) for a in cols])
        H = jnp.stack([jnp.stack([jnp.sum(c * a * b) for b in cols]) for a in cols])
        return g, H

    def prior_part(theta, rho, s2, basis):
        def prior(t):
            return math.sqrt(math.pi) * jnp.sqrt(s2) * rho * area(t)
        return jax.grad(prior)(theta) @ basis.T, basis @ jax.hessian(prior)(theta) @ basis.T, viol(theta)
    return jax.jit(pts_part), jax.jit(prior_part)
