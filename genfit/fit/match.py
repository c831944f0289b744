"""Matching a freeform template to a region of interest (paper 2), from no initial values.

Coarse to fine, as paper 2 proposes: differential evolution on sparse subsamples of template and
data (70 and 230 points, paper 2's sparse case) with a quarter of the population started from
the principal-axes alignments of template and region (`pose_seeds`) and a small search around
each; the best rescored at full density and polished on the model-to-data metric (fit.freeform). With the data-to-model metric (the
default), the result is polished once more on the robust objective of paper 1 with exact
point-to-patch distances: the data's point spacing no longer enters, and the standard errors come
from that objective's curvature (fit.uncertainty), whichever metric was chosen.
"""
from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from genfit.fit.freeform import TEMPLATE_SAMPLES, data_surface, make_model_to_data, time_one
from genfit.fit.objective import batch_violation, robust_sum
from genfit.fit.polish import polish
from genfit.fit.de import evolve_scipy
from genfit.fit.search import _feasible_init, anneal_search, distinct
from genfit.jaxcfg import jax, jnp
from genfit.problem import FitProblem

COARSE_TEMPLATE, COARSE_DATA = 70, 230   # paper 2's sparse case
SEED_GENS = 60                           # generations of the search around each pose seed
THREADS = 2                              # the searches and polishes run side by side
MATCH_POINTS = 2000                      # the model-to-data stages' data (paper 2's regions: ~1150)
POLISH_POINTS = 10000                    # the robust polish's; the errors and inliers use every point
POLISHED = 2                             # distinct candidates polished on the model-to-data metric


def pose_offset(spec) -> int | None:
    """Where the model's one free `pose` parameter starts in theta (None: none, or several)."""
    k, found = 0, []
    for p in spec.free:
        if p.type == "pose":
            found.append(k)
        k += p.size
    return found[0] if len(found) == 1 else None


def _around(k: int, seed, lo, hi, dpos: float, drot: float):
    """Bounds around a seed's pose (theta[k:k+6]: position +- dpos, rotation vector +- drot),
    every other parameter over its own bounds."""
    blo, bhi = lo.copy(), hi.copy()
    for a, b, half in ((k, k + 3, dpos), (k + 3, k + 6, drot)):
        blo[a:b] = np.maximum(lo[a:b], seed[a:b] - half)
        bhi[a:b] = np.minimum(hi[a:b], seed[a:b] + half)
    return blo, bhi


def pose_seeds(problem: FitProblem, data: np.ndarray) -> list[np.ndarray]:
    """Candidate values of theta aligning the template's principal axes with the data's: for a
    model with one `pose` parameter, the four proper rotations taking the template's PCA frame
    (at the middle of the other parameters' bounds) to the region's, each placing the template's
    centroid on the data's. A classic start for rigid registration; the search refines them."""
    from scipy.spatial.transform import Rotation

    k = pose_offset(problem.spec)
    if k is None:
        return []
    lo, hi = problem.spec.bounds()
    base = (lo + hi) / 2
    origin = np.asarray(problem.origin)
    base[k:k + 6] = np.r_[origin, 0.0, 0.0, 0.0]  # identity pose: samples in the template's own frame
    s, w = (np.asarray(a) for a in jax.jit(lambda t: problem.template(t, 400))(base))

    def frame(x, wt):
        c = np.sum(wt[:, None] * x, 0) / np.sum(wt)
        cov = np.einsum("n,ni,nj->ij", wt, x - c, x - c)
        return c, np.linalg.eigh(cov)[1][:, ::-1]  # columns: largest spread first

    ct, Et = frame(s, w)
    cd, Ed = frame(data, np.ones(len(data)))
    out = []
    for f in ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)):
        R = Ed @ np.diag(f) @ Et.T
        if np.linalg.det(R) < 0:
            R = Ed @ np.diag(np.array(f) * (1, 1, -1)) @ Et.T
        theta = base.copy()
        theta[k:k + 3] = cd + origin - R @ ct
        theta[k + 3:k + 6] = Rotation.from_matrix(R).as_rotvec()
        out.append(np.clip(theta, lo, hi))
    return out


def _seeded_population(seeds, n_pop, lo, hi, integ, rng, feasible) -> np.ndarray:
    """A random population with a quarter of its members near the seeds (positions within 5% of
    the bounds' span, rotation vectors within 0.15 rad, other parameters anywhere)."""
    span = np.where(hi > lo, hi - lo, 1.0)
    pop = _feasible_init(n_pop, lo, span, integ, rng, feasible)
    if not seeds:
        return pop
    m = max(len(seeds), n_pop // 4)
    for i in range(m):
        x = pop[i].copy()
        s = seeds[i % len(seeds)]
        near = np.abs(s - (lo + hi) / 2) < 1e-12  # the seed's own free choices: keep the random draw
        x = np.where(near, x, s + rng.normal(0, 1, len(s)) * np.minimum(0.05 * span, 0.15))
        if i < len(seeds):
            x = np.where(near, x, s)
        pop[i] = np.clip(x, lo, hi)
    return pop


def fit_model_to_data(problem: FitProblem, data: np.ndarray, rng: np.random.Generator,
                      n_template: int = TEMPLATE_SAMPLES, popsize: int = 15, coarse_gens: int = 100,
                      say=None) -> dict:
    """Global search on sparse subsamples, candidates rescored and polished at full density;
    returns theta, e and the figures of each stage."""
    lo, hi = problem.spec.bounds()
    integ = problem.spec.integrality()
    diag = float(np.linalg.norm(data.max(0) - data.min(0)))
    rows = data_surface(data)
    sub = rows if len(rows) <= COARSE_DATA else rows[rng.choice(len(rows), COARSE_DATA, replace=False)]
    n_coarse = min(COARSE_TEMPLATE, n_template)
    # the search's cover cap: twice the larger of the data's and the template samples' spacing
    spacing = float(np.median(rows[:, 6])) / 1.1

    def cap(n_data, n_t):
        s_d = spacing * np.sqrt(len(rows) / n_data)
        return 2.0 * max(s_d, s_d * np.sqrt(n_data / n_t))
    coarse = make_model_to_data(problem, n_coarse, diag, cover=cap(len(sub), n_coarse))
    fine_search = make_model_to_data(problem, n_template, diag, cover=cap(len(rows), n_template))
    fine = make_model_to_data(problem, n_template, diag)
    points_only = make_model_to_data(problem, n_template, diag, False)
    feasible = None
    if problem.violation is not None and problem.meta.get("n_requires"):
        viol = batch_violation(problem.violation)
        feasible = lambda x: np.asarray(viol(x)) <= 0  # noqa: E731
    stages = []
    t0 = time.perf_counter()
    seeds = pose_seeds(problem, data)
    n_pop = max(popsize * len(lo), 20)
    init = _seeded_population(seeds, n_pop, lo, hi, integ, rng, feasible)
    # the wide search and one small search around each seed: position within 15% of the region's
    # size, rotation within 20 deg, the shape anywhere (a wide search alone can settle on a
    # flattened template). They are independent: two threads share them (XLA releases the GIL
    # while it evaluates a generation), each with its own generator drawn here, so the result
    # does not depend on the scheduling.
    jobs = [(lo, hi, init, popsize, coarse_gens)]
    for sd in seeds:
        blo, bhi = _around(pose_offset(problem.spec), sd, lo, hi, 0.15 * diag, 0.35)
        start = _feasible_init(n_pop // 2, blo, np.where(bhi > blo, bhi - blo, 1.0), integ, rng, feasible)
        start[0] = np.clip(sd, blo, bhi)
        jobs.append((blo, bhi, start, popsize // 2, SEED_GENS))
    gens = [np.random.default_rng(int(rng.integers(2**63))) for _ in jobs]

    def search(job, g):
        blo, bhi, start, ps, n_gens = job
        return anneal_search(coarse, sub, blo, bhi, integ, [1.0], g, popsize=ps, gens_per_stage=n_gens,
                             init=start, engine=evolve_scipy)[0]
    with ThreadPoolExecutor(max_workers=THREADS) as ex:
        pools = list(ex.map(search, jobs, gens))
    pool = np.concatenate(pools)
    score = fine_search.values(pool, rows)
    pop = pool[np.argsort(score)[:n_pop]]
    stages.append({"stage": "coarse", "template_samples": coarse.n_template, "data_points": len(sub),
                   "searches": len(pools), "score": float(np.min(score)), "seconds": time.perf_counter() - t0})
    if say:
        say(f"model-to-data, coarse: score {np.min(score) * 1000:.3f} mm")
    t2 = time.perf_counter()
    best, best_j = pop[0], float("inf")

    def polished(cand):
        theta, _ = polish(fine, cand, rows, 0.0, lo, hi, integ, maxiter=40)
        return theta, float(fine_search.value(theta, rows))  # chosen by the search's score: see `cover`
    with ThreadPoolExecutor(max_workers=THREADS) as ex:
        for theta, j in ex.map(polished, distinct(pop, np.zeros(len(pop)), lo, hi, POLISHED)):
            if j < best_j:
                best, best_j = theta, j
    best_e = float(fine.value(best, rows))
    stages.append({"stage": "polish", "e": best_e, "score": best_j, "seconds": time.perf_counter() - t2})
    if say:
        say(f"model-to-data, polished: e = {best_e * 1000:.4f} mm")
    n_s = int(jax.eval_shape(lambda t: problem.template(t, n_template)[1], best).shape[0])
    return {"theta": best, "e": best_e, "pose_seeds": len(seeds), "stages": stages, "rows": rows,
            "measure": {"surface": fine, "points": points_only},
            "search_s": t2 - t0, "polish_s": time.perf_counter() - t2, "n_template": n_s,
            "n_data": int(len(data)), "evaluation_ms": time_one(fine, best, rows)}


def has_freeform(problem: FitProblem) -> bool:
    """Models with B-spline patches or a pose parameter are matched as templates (this module):
    the spine's search would spend minutes on exact point-to-patch distances."""
    return bool(problem.meta.get("freeform")) or any(p.type == "pose" for p in problem.spec.free)


class _WarmRobust:
    """Paper 1's robust objective over a fixed region with the B-spline feet of the previous
    round as the closest-point search's start (paper 2's warm start of correspondences): each
    round is a smooth function of theta, and one call costs a few Newton steps, not a search."""

    def __init__(self, problem: FitProblem):
        viol = problem.violation or (lambda theta: 0.0)

        def f(theta, points, uv, s2, w):
            v = viol(theta)
            return robust_sum(problem.sqdistance_warm(theta, points, uv), s2, w) + \
                jnp.where(v > 0, jnp.sum(w) * (1 + v), 0.0)
        self._v = jax.jit(f)
        self._vg = jax.jit(jax.value_and_grad(f))
        self.uv = None
        self.w = None

    def pad(self, points: np.ndarray):
        """Points padded to a multiple of 128 (zero weight), so regions of similar size share
        compiled programs; returns the padded points."""
        from genfit.fit.freeform import _pad
        p, mask = _pad(np.asarray(points, float))
        self.w = jnp.asarray(mask, float)
        return jnp.asarray(p)

    def value(self, theta, points, s2, rho=0.0, size=0):
        return self._v(jnp.asarray(theta, float), points, self.uv, s2, self.w)

    def values(self, thetas, points, s2, rho=0.0, single: bool = False):
        return np.array([float(self.value(t, points, s2)) for t in thetas])

    def value_and_grad(self, theta, points, s2, rho=0.0, size=0, free=None):
        return self._vg(jnp.asarray(theta, float), points, self.uv, s2, self.w)


_robust_exact = jax.jit(robust_sum)  # paper 1's sum over a region's exact distances


def _slide(problem: FitProblem, theta, pts, w, s2: float, lo, hi, steps: int = 8):
    """The template moved along its longest axis by up to 10% of its length, in `steps` steps
    each way, keeping the best start for the polish. Along a ridge only its faded ends tell the
    position, and a wide sigma blurs them: a polish alone can stop a millimetre off. Each shift
    is scored with exact closest points (a fresh tessellation search, not the warm feet: those
    lag a shifted template by the shift)."""
    k = pose_offset(problem.spec)
    if k is None:
        return theta
    s, a = (np.asarray(x) for x in problem.template(jnp.asarray(theta, float), 200))
    c = np.sum(a[:, None] * s, 0) / np.sum(a)
    cov = np.einsum("n,ni,nj->ij", a, s - c, s - c) / np.sum(a)
    val, vec = np.linalg.eigh(cov)
    axis, length = vec[:, -1], np.sqrt(12 * val[-1])  # a uniform strip of length L has variance L^2/12
    shifts = np.linspace(-0.1, 0.1, 2 * steps + 1) * length
    cands = np.repeat(np.asarray(theta, float)[None], len(shifts), axis=0)
    cands[:, k:k + 3] += shifts[:, None] * axis[None, :]
    cands = np.clip(cands, lo, hi)
    def score(x):  # independent evaluations: two threads (XLA and the k-d tree release the GIL)
        return float(_robust_exact(problem.sqdistance(jnp.asarray(x, float), pts), s2, w))
    with ThreadPoolExecutor(max_workers=2) as ex:
        f = list(ex.map(score, cands))
    return cands[int(np.argmin(f))]


def warm_errors(problem: FitProblem, theta, points: np.ndarray, sigma: float):
    """(distances (n,), standard errors (dim,)) at the optimum, with the closest-point search
    started at the feet found once (fit.uncertainty's sandwich on that Jacobian): the exact
    kernel's tessellation search under jacfwd cost ~3 s of a ~10 s fit."""
    from genfit.fit.freeform import _pad
    from genfit.fit.uncertainty import CUT, sandwich_errors
    n = len(points)
    P = jnp.asarray(_pad(np.asarray(points, float))[0])
    t = jnp.asarray(theta, float)
    uv = problem.feet(t, P)

    def dist(th):
        return jnp.sqrt(jnp.maximum(problem.sqdistance_warm(th, P, uv), 1e-30))
    d = np.asarray(jax.jit(dist)(t))[:n]
    lo, hi = problem.spec.bounds()
    free = ~problem.spec.integrality() & (hi > lo)
    se = np.zeros(len(theta))
    keep = d < CUT * sigma
    if int(keep.sum()) <= int(free.sum()):
        se[free] = np.inf
        return d, se
    J = np.asarray(jax.jit(jax.jacfwd(dist))(t))[:n][keep][:, free]
    se[free] = sandwich_errors(J, d[keep], sigma)
    return d, se


def polish_data_to_model(problem: FitProblem, theta, points: np.ndarray, sigma: float,
                         rounds: int = 2) -> tuple[np.ndarray, float]:
    """Paper 1's robust objective over the region, at 16, 4 and 1 sigma (the first wide enough to
    pull a template shifted along its ridge back, where the ridge fades out); at each sigma a few
    rounds, the feet recomputed from scratch between rounds. Before the 4 and 1 sigma stages,
    and once more at the end, the template slides along its ridge (`_slide`): a polish can stop
    in a basin a millimetre or two along it, and the end's slide is kept only if its polish
    lowers the objective."""
    obj = _WarmRobust(problem)
    lo, hi = problem.spec.bounds()
    integ = problem.spec.integrality()
    pts = obj.pad(points)

    def stage(theta, s):
        for _ in range(rounds):
            obj.uv = problem.feet(jnp.asarray(theta, float), pts)
            new, _ = polish(obj, theta, pts, s * s, lo, hi, integ, maxiter=50)
            moved = np.max(np.abs(new - theta) / np.where(hi > lo, hi - lo, 1.0))
            theta = new
            if moved < 1e-7:
                break
        return theta

    def final(theta):
        obj.uv = problem.feet(jnp.asarray(theta, float), pts)
        return float(obj.value(theta, pts, sigma * sigma))

    for s in (16 * sigma, 4 * sigma, sigma):
        if s < 16 * sigma:
            theta = _slide(problem, theta, pts, obj.w, s * s, lo, hi)
        theta = stage(theta, s)
    f = final(theta)
    moved = _slide(problem, theta, pts, obj.w, sigma * sigma, lo, hi)
    if not np.array_equal(moved, theta):
        other = stage(moved, sigma)
        f_other = final(other)
        if f_other < f:
            theta, f = other, f_other
    return theta, f


def _subset(points: np.ndarray, n: int, rng) -> np.ndarray:
    """At most n of the points, drawn at random (all of them, in order, when there are fewer)."""
    if len(points) <= n:
        return points
    return points[np.sort(rng.choice(len(points), n, replace=False))]


def fit_template(problem: FitProblem, cloud, cfg):
    """One template matched to the region (the cloud, already cut to the region of interest)."""
    from genfit.diagnostics import InputError, UsageError
    from genfit.fit.objective import sigma_for_noise
    from genfit.fit.pool import INLIER_SIGMAS, instance_of
    from genfit.fit.run import noise_level
    from genfit.fit.freeform import FORMULA
    from genfit.result import FitResult

    t_start = time.perf_counter()
    if cfg.instances != 1:
        raise UsageError("a freeform template is matched once per region of interest", field="--instances",
                         hint="select each region with --roi or --roi-points and fit it on its own")
    if cfg.metric not in METRICS:
        raise UsageError(f"unknown metric '{cfg.metric}'", field="--metric", hint=" or ".join(METRICS))
    rng = np.random.default_rng(cfg.seed)
    points = cloud.points
    if len(points) < max(10, problem.spec.dim + 1):
        raise InputError(f"the region of interest holds {len(points)} points: too few to fit "
                         f"{problem.spec.dim} parameters", file=cloud.path)
    eps, eps_src = noise_level(points, cfg, rng)
    say = cfg.progress
    # a whole scan (a rigid mesh's) is matched on random subsets: the brute-force nearest points
    # of the model-to-data metric cost samples x points per evaluation
    match = _subset(points, MATCH_POINTS, rng)
    run = fit_model_to_data(problem, match, rng, n_template=cfg.template_samples, say=say)
    theta = run["theta"]
    sigma = sigma_for_noise(eps)
    t_polish = time.perf_counter()
    # the search's candidate can be millimetres off in the shape (the model-to-data metric is
    # flat across a widened, lowered ridge far from the data); paper 1's objective, which every
    # unexplained ridge point costs, finds the basin, whichever metric gives the answer
    theta, f_value = polish_data_to_model(problem, theta, _subset(points, POLISH_POINTS, rng), sigma)
    if cfg.metric == "model-to-data":
        lo, hi = problem.spec.bounds()
        theta, _ = polish(run["measure"]["surface"], theta, run["rows"], 0.0, lo, hi, problem.spec.integrality(),
                          maxiter=60)
    d2m_s = time.perf_counter() - t_polish
    rows, n_t = run["rows"], run["n_template"]
    e_surface = float(run["measure"]["surface"].value(theta, rows))
    e_points = float(run["measure"]["points"].value(theta, rows))
    d, se = warm_errors(problem, theta, points, sigma)
    inst, _ = instance_of(problem, theta, points, eps, sigma, 0, d=d, se=se)
    objective = {
        "type": cfg.metric,
        "formula": METRICS[cfg.metric],
        "model_to_data": {"formula": FORMULA, "e_surface": e_surface, "e_points": e_points,
                          "meaning": "mean distance from the template's area-weighted samples to the region: "
                                     "e_points to the nearest data point (paper 2's e), e_surface to that "
                                     "point's tangent plane (10 neighbours)",
                          "template_samples": n_t, "data_points": run["n_data"],
                          "evaluation_ms": run["evaluation_ms"]},
        "search": {"stages": run["stages"], "pose_seeds": run["pose_seeds"],
                   "rule": "differential evolution on the model-to-data metric, coarse (70 template samples, "
                           "230 data points), the best rescored at full density and polished by L-BFGS-B" +
                           "; then paper 1's robust objective at 16, 4 and 1 sigma" +
                           ("; then L-BFGS-B on the model-to-data metric" if cfg.metric == "model-to-data" else "")},
        "noise": eps, "noise_source": eps_src, "sigma": sigma, "inlier_threshold": INLIER_SIGMAS * sigma,
        "value": e_surface if cfg.metric == "model-to-data" else f_value,
        "uncertainty": "standard errors from the robust data-to-model objective's curvature at the optimum "
                       "(fit.uncertainty), whichever metric was minimised",
    }
    t_end = time.perf_counter()
    return FitResult(model={}, cloud=cloud.info(), objective=objective, instances=[inst],
                     timing={"total_s": t_end - t_start, "search_s": run["search_s"],
                             "polish_s": run["polish_s"] + d2m_s},
                     settings={"seed": cfg.seed, "instances": 1, "metric": cfg.metric,
                               "template_samples": cfg.template_samples})


METRICS = {
    "data-to-model": "sum 1 - exp(-d^2/sigma^2), d from each point of the region to the model (paper 1)",
    "model-to-data": "mean over the template's samples of the distance to the region's surface (paper 2)",
}
