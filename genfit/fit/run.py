"""fit(problem, cloud, config) -> FitResult: noise level, global search, polish, instances."""
from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np

from genfit.cloud import Cloud
from genfit.noise import METHOD as NOISE_METHOD, estimate_noise, noise_scale
from genfit.diagnostics import FitFailure, InputError
from genfit.fit.objective import (CULL_SIGMAS, background_density, batch_violation, box_volume, culled_value,
                                  make_objective, native_of, sigma_for_noise, single_ok, sqdistances)
from genfit.fit.degenerate import PLANE_RULE, has_curved_parts, plane_pieces
from genfit.fit.grid import MIN_CULL_POINTS, CellGrid
from genfit.fit.hypotheses import (AGREE_RULE as HYPOTHESES_AGREE_RULE, RULE as HYPOTHESES_RULE, curved_kind,
                                   region_bounds, regions, self_check, stands_out)
from genfit.fit.compose import composed_search
from genfit.fit.auto import (AUTO_RULE, DUPLICATE_RULE, NOTHING, REJECTED, RESTART_RULE, SIBLING_RULE, auto_rejects,
                             chance_inliers, doubt, sibling_bounds)
from genfit.fit.moves import IntegerMoves, descend
from genfit.fit.final import final_polish
from genfit.fit.polish import polish
from genfit.fit.pool import INLIER_SIGMAS, Pool, dist_fn as _dist
from genfit.fit.search import anneal_search, distinct
from genfit.fit.warm import warm_search, warm_up
from genfit.problem import FitProblem, ScanInfo
from genfit.result import FitResult

MAX_PLANES_OUT = 3   # degenerate candidates (fit.degenerate) replaced by a new search, per instance
POLISH_THREADS = 2   # the distinct DE candidates are polished side by side
HARMONIC_ITERS = 30  # L-BFGS iterations for a halved or doubled count before it is compared
HARMONIC_TRIES = 3   # of those, the best this many (unpolished) are polished
MAX_DUPLICATES = 3   # duplicates tolerated before the extraction stops
RESTART_SUBSAMPLE = 2  # a search again sees this many times the subsample (a short row in the Theseus-like temple:
                       # 2.7% of the points left, ~270 of 10,000 at the first search's)
GIVE_UP_RULE = ("--instances auto: a search none of whose best distinct members explains at least 2 c + 5 sqrt(c) "
                "points of its subsample (the rule an instance is kept by), c what chance would put within 2.5 of "
                "its last sigma, is not polished; its best is judged as it is (a real object's candidate holds "
                "several times c already)")

@dataclass
class FitConfig:
    noise: float | None = None          # eps in m; None: estimated from the cloud
    noise_source: str | None = None     # how `noise` was obtained, when not from --noise
    objective: str = "robust"           # or "lsq"
    seed: int = 0
    instances: int | str = 1            # N or "auto"
    subsample: int = 10000              # points seen by the global search
    polish_subsample: int = 30000       # points on which candidates are polished and compared
    popsize: int = 15
    gens_per_stage: int = 40
    min_generations: int = 160          # DE generations in all, however few sigma stages there are
    candidates: int = 2                 # distinct DE members carried into the polish
    restarts: int = 2                   # new searches for a doubtful result (see RESTART_RULE)
    sigma0: float = 0.01                # first sigma of the schedule, as a fraction of the scan diagonal
    min_inliers: int = 30
    metric: str = "data-to-model"      # or "model-to-data" (paper 2; see fit.match)
    template_samples: int = 595        # model-to-data: samples on the template (paper 2's n)
    cull: bool = True                   # grid culling of whole-cloud passes (fit.grid; robust objective)
    progress: object = None             # callable(message: str) or None
    extra: dict = field(default_factory=dict)


def _say(cfg: FitConfig, msg: str) -> None:
    if cfg.progress:
        cfg.progress(msg)


def _schedule(sigma0: float, sigma_f: float, factor: float = 0.5) -> list[float]:
    """sigma0, sigma0/2, ... then sigma_f; a stage within 1.5x of sigma_f is left out (it would
    redo the final one)."""
    out, s = [], sigma0
    while s > sigma_f * 1.5 or not out:
        out.append(s)
        s *= factor
    return out + [sigma_f]


def _near(problem: FitProblem, theta, points, cut: float) -> np.ndarray:
    return points[sqdistances(problem, theta, points) < cut * cut]


def fit_one(problem: FitProblem, points: np.ndarray, eps: float, cfg: FitConfig, rng,
            grid: CellGrid | None = None, bounds: tuple[np.ndarray, np.ndarray] | None = None,
            give_up: bool = False, hypotheses: bool = True) -> dict:
    """One instance: DE with annealed sigma on a subsample, then polish of the best distinct members.
    grid: `points` bucketed (fit.grid), for the passes over all of them. bounds: (lo, hi) within
    the problem's own for the global search alone (fit.auto.sibling_bounds); the polish ranges
    over the problem's bounds, so a size the data want outside the narrowed range gets there.
    give_up: where the search found nothing (GIVE_UP_RULE), its best is returned unpolished
    (run["unpolished"]): --instances auto's last searches, whose polish cost 2-3x a real row's.
    hypotheses: the model also searched on regions drawn from the data (fit.hypotheses), whose
    results join the DE's candidates; run["source"] says where the winner came from."""
    obj = make_objective(problem, cfg.objective)
    lo, hi = problem.spec.bounds()
    slo, shi = bounds if bounds is not None else (lo, hi)
    integ = problem.spec.integrality()
    sigma_f = sigma_for_noise(eps)
    info = ScanInfo.of(points)
    diag = info.diag
    sigma0 = max(cfg.sigma0 * diag, 4 * sigma_f)
    sched = _schedule(sigma0, sigma_f)
    sub = points if len(points) <= cfg.subsample else points[rng.choice(len(points), cfg.subsample, replace=False)]
    vol = box_volume(points, (info.lo, info.hi))  # background densities below: n / vol
    rho_sub = len(sub) / vol
    t0 = time.perf_counter()
    if problem.spec.dim == 0:
        best = np.zeros(0)
        rho_all = len(points) / vol
        return {"theta": best, "value": float(obj.value(best, points, sigma_f ** 2, rho_all)), "sigma": sigma_f,
                "schedule": sched, "search_s": 0.0, "polish_s": 0.0, "history": []}
    history = []

    def stage(k, s, f):
        history.append({"stage": k, "sigma": s, "objective": f})
        _say(cfg, f"global search: sigma {s * 1000:.1f} mm, objective {f:.1f}")

    # the subsample cannot resolve sigma below its own point spacing: stop DE at 2 sigma_f
    de_sched = [s for s in sched if s >= 2 * sigma_f] or [sched[0]]
    feasible = None
    if problem.violation is not None and problem.meta.get("n_requires"):
        nat = native_of(problem) if cfg.objective == "robust" else None
        viol = nat.violations if nat is not None else batch_violation(problem.violation)  # the table's column
        feasible = lambda x: np.asarray(viol(x)) <= 0  # noqa: E731
    moves = IntegerMoves(problem, lo, hi, integ)
    warm = None
    if len(points) > cfg.subsample and not obj.warmed:
        obj.warmed = True  # a long search: the polish's programs compile meanwhile (fit.warm)
        warm = warm_up(problem, obj, lo, hi, integ, len(sub), sigma_f, rho_sub)

    def improve(theta, s):  # the strata's and stages' champions: discrete moves (see anneal_search)
        if not moves.ok:
            return None
        x = _improve_integers(obj, moves, theta, sub, s * s, feasible, rho_sub)
        return x, float(obj.value(x, sub, s * s, rho_sub))

    pop, en = anneal_search(obj, sub, slo, shi, integ, de_sched, rng, popsize=cfg.popsize,
                            gens_per_stage=max(cfg.gens_per_stage, -(-cfg.min_generations // len(de_sched))),
                            on_stage=stage, feasible=feasible, rho=rho_sub,
                            strata_gens=cfg.gens_per_stage,
                            single=cfg.objective == "robust" and single_ok(sub, de_sched[-1]), improve=improve)
    s2_de = de_sched[-1] ** 2
    t1 = time.perf_counter()
    rho_all = len(points) / vol

    def score(theta, pts, rho):
        """Objective over all of `pts` at the noise level: far points count 1 each (robust)."""
        near = _near(problem, theta, pts, CULL_SIGMAS * sigma_f)
        v = float(obj.value(theta, near, sigma_f ** 2, rho))
        return v + (len(pts) - len(near) if cfg.objective == "robust" else 0)

    def at_noise(theta):
        """The objective over every point at the noise level (the run's value)."""
        if grid is None:
            return score(theta, points, rho_all)
        v = culled_value(problem, theta, grid, sigma_f ** 2, rho_all) if cfg.objective == "robust" else None
        if v is not None:
            return v
        nr = grid.near(_dist(problem, theta), CULL_SIGMAS * sigma_f)  # beyond, a point counts 1 (to exp(-36))
        return float(obj.value(theta, nr.points, sigma_f ** 2, rho_all)) + nr.n_far

    cands = distinct(pop, en, lo, hi, cfg.candidates)
    sources = ["parameter box (differential evolution)"] * len(cands)
    check = hypotheses and curved_kind(problem) is not None
    if check:  # normals at the noise's scale of the points searched (planes taken out change it)
        neighbours = _neighbours(noise_scale(points, rng))
        for reg in regions(problem, points, eps, rng, neighbours):
            local = fit_one(problem, reg.points, eps, replace(cfg, candidates=1, progress=None), rng,
                            bounds=region_bounds(problem, reg), hypotheses=False)
            cands.append(local["theta"])
            sources.append(reg.source)
    if give_up and _found_nothing(problem, cands, sub, de_sched[-1]):
        best, best_v = pop[0], at_noise(pop[0])
        if warm is not None:
            warm.stop()
        history.append({"stage": "gave up", "rule": GIVE_UP_RULE, "objective": best_v})
        return {"theta": best, "value": best_v, "sigma": sigma_f, "schedule": sched, "search_s": t1 - t0,
                "polish_s": time.perf_counter() - t1, "history": history, "unpolished": True}
    polish_sched = [s for s in sched if s <= de_sched[-1]]
    # candidates are polished and compared on a larger subsample; the winner alone on every point
    psub = points if len(points) <= cfg.polish_subsample else \
        points[rng.choice(len(points), cfg.polish_subsample, replace=False)]
    rho_p = len(psub) / vol

    def stages(theta):
        for s in polish_sched:
            near = _near(problem, theta, psub, 5 * s)
            if len(near) == 0:
                break
            theta, _ = polish(obj, theta, near, s * s, lo, hi, integ, rho=rho_p)
        return theta

    def candidate(cand):
        theta = stages(_improve_integers(obj, moves, cand.copy(), sub, s2_de, feasible, rho_sub, harmonics=2,
                                         lo=lo, hi=hi, integ=integ))
        # once polished, the parts sit where a move can extend them exactly: try the moves again
        moved = _improve_integers(obj, moves, theta, sub, s2_de, feasible, rho_sub)
        if not np.array_equal(moved, theta):
            theta = stages(moved)
        return theta, score(theta, psub, rho_p)
    # the candidates are independent: two threads polish them side by side (XLA releases the GIL
    # while it evaluates), and the first best wins whatever the scheduling
    with ThreadPoolExecutor(max_workers=POLISH_THREADS) as ex:
        done = list(ex.map(candidate, cands))
    values = [v for _, v in done]
    k, agree, doubtful = (self_check(problem, [t for t, _ in done], values, psub, INLIER_SIGMAS * sigma_f, neighbours)
                          if check else (int(np.argmin(values)), None, None))
    best, source = done[k][0], sources[k]
    best = final_polish(problem, obj, moves, best, points, psub, grid, sigma_f, rho_all, lo, hi, integ, history)
    best_v = at_noise(best)
    if warm is not None:
        warm.stop()
    t2 = time.perf_counter()
    history.append({"stage": "polish", "sigma": sigma_f, "objective": best_v})
    return {"theta": best, "value": best_v, "sigma": sigma_f, "schedule": sched,
            "search_s": t1 - t0, "polish_s": t2 - t1, "history": history, "source": source,
            **({"normal_agreement": agree} if agree is not None else {}),
            **({"doubtful": doubtful} if doubtful else {})}


def _neighbours(scale) -> int:
    """Normals are taken at the scale the noise is read at: a LiDAR ring's 16 points are a ribbon."""
    return scale.neighbours if scale is not None else 16


def _found_nothing(problem: FitProblem, cands: list[np.ndarray], sub: np.ndarray, sigma: float) -> bool:
    """Whether none of the search's distinct best members explains as many points of its
    subsample as --instances auto keeps an instance for (fit.auto.auto_rejects: 2 c + 5 sqrt(c),
    c what chance would put there, fit.auto.chance_inliers) within INLIER_SIGMAS of the search's
    own last sigma, where a rough candidate on a real object already holds its points. On the 2M
    temple a real row's hold 9-13 c (3 columns: 235-255 points of 10,000 against c = 20), the
    last searches' 1.7-1.8 c (69 against 38: above c + 5 sqrt(c), the bar before session 20,
    by one point, and its polish cost 0.7 s)."""
    thr = INLIER_SIGMAS * sigma
    for theta in cands:
        n_in = int(np.count_nonzero(sqdistances(problem, theta, sub) < thr * thr))
        if not auto_rejects(n_in, chance_inliers(problem, theta, sub, thr), 0.0)[0]:
            return False
    return bool(cands)


def _improve_integers(obj, moves: IntegerMoves, theta, points, s2: float, feasible, rho: float = 0.0,
                      max_moves: int = 6, harmonics: int = 0, lo=None, hi=None, integ=None):
    """Greedy discrete neighbour moves (see fit.moves) while they lower the objective; then, for
    `harmonics` rounds, the counts cut to a half or a third and doubled or tripled
    (moves.harmonics), each polished briefly, against the same polish of the candidate itself:
    two rounds take a row of thin columns at two thirds of the real spacing to a third of it
    (every other real column), then to the real row."""
    def ok(c):
        return feasible is None or bool(feasible(c[None])[0])
    theta, _ = descend(obj, moves, theta, points, s2, ok, rho, max_moves)
    cands = [c for c in moves.harmonics(theta) if ok(c)] if harmonics else []
    if cands:  # the two best as they come, polished, against the candidate polished alike
        raw = obj.values(np.stack(cands), points, s2, rho)
        cands = [cands[i] for i in np.argsort(raw)[:HARMONIC_TRIES]]
        _, vbest = polish(obj, theta, points, s2, lo, hi, integ, maxiter=HARMONIC_ITERS, rho=rho)
        best = theta
        for c in cands:
            pc, vc = polish(obj, c, points, s2, lo, hi, integ, maxiter=HARMONIC_ITERS, rho=rho)
            if vc < vbest and ok(pc):
                best, vbest = pc, vc
        if best is not theta:
            theta = _improve_integers(obj, moves, best, points, s2, feasible, rho, max_moves, harmonics - 1, lo, hi, integ)
    return theta


def noise_level(points: np.ndarray, cfg: FitConfig, rng, grid: CellGrid | None = None) -> tuple[float, str]:
    """The noise level eps (m) and where it came from: --noise, or estimated from the cloud (with
    the neighbourhoods' blocks from `grid`'s cells where there is one)."""
    if cfg.noise is not None:
        return float(cfg.noise), cfg.noise_source or "given (--noise)"
    eps = estimate_noise(points, rng, blocks=grid.noise_blocks if grid is not None else None)
    if eps > 0:
        return eps, NOISE_METHOD
    return (1e-3 * ScanInfo.of(points).diag,
            "fallback (0.1% of the scan diagonal): too few points to measure the noise")


def fit(problem: FitProblem, cloud: Cloud, cfg: FitConfig) -> FitResult:
    """Fit `problem` to `cloud`: one instance, N instances, or 'auto' (extract, discount, repeat).
    Freeform templates (B-spline patches, a pose) and the model-to-data metric go to fit.match."""
    from genfit.fit.match import fit_template, has_freeform
    if cfg.metric != "data-to-model" or has_freeform(problem):
        return fit_template(problem, cloud, cfg)
    t_start = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    points = cloud.points
    if len(points) < max(10, problem.spec.dim + 1):
        raise InputError(f"only {len(points)} points: too few to fit {problem.spec.dim} parameters",
                         file=cloud.path)
    nat = native_of(problem) if cfg.objective == "robust" else None
    if nat is not None:
        nat.preload()
    lo, hi = problem.spec.bounds()
    early = warm_search(problem, nat, lo, hi, problem.spec.integrality(), cfg.popsize)
    n_max = 1 if cfg.instances == 1 else (10**6 if cfg.instances == "auto" else int(cfg.instances))
    # the grid pays for itself over an extraction's many passes; one instance makes ~4 (2M points:
    # building it 0.4 s, a plane's fit 1.5 s with it and 1.17 s without, a row's 3.5 s either way)
    pool = Pool(points, cfg.cull and cfg.objective == "robust" and len(points) >= MIN_CULL_POINTS
                and cfg.instances != 1)
    eps, eps_src = noise_level(points, cfg, rng, pool.grid)
    early.stop()  # what it has not reached yet, the search traces itself
    instances, runs, stop, planes_out, duplicates, restarts = [], [], None, [], [], []
    auto, gave_up = cfg.instances == "auto", []

    def search(remaining, bounds=None, again=False):
        c = replace(cfg, subsample=RESTART_SUBSAMPLE * cfg.subsample) if again else cfg
        run = composed_search(problem, cloud, remaining, eps, c, rng, pool.grid, fit, fit_one) \
            if idx == 0 and not again and bounds is None else None  # fit.compose.COMPOSE_RULE
        run = run or fit_one(problem, remaining, eps, c, rng, pool.grid, bounds=bounds, give_up=auto)
        if run.get("unpolished"):
            gave_up.append(idx)
        return run
    for idx in range(n_max + MAX_DUPLICATES):
        if len(instances) >= n_max or len(duplicates) > MAX_DUPLICATES:
            break
        remaining = pool.points
        if len(remaining) < max(cfg.min_inliers, problem.spec.dim + 1):
            break
        _say(cfg, f"instance {idx}: {len(remaining)} points")
        run = search(remaining)
        rejections = 0
        siblings = sibling_bounds(problem, [r["theta"] for r in runs])
        for k in range(cfg.restarts):
            why = doubt(problem, run, remaining, pool, cfg.instances == "auto", cfg.min_inliers)
            if why is None:
                break
            nothing = why.endswith(NOTHING)
            rejections = rejections + 1 if nothing or why.endswith(REJECTED) else 0
            narrow = siblings if k == 0 else None  # SIBLING_RULE
            if rejections == 2 or (nothing and narrow is None):  # most likely nothing is left
                break
            _say(cfg, f"instance {idx}: {why}; searching again" +
                 (" with " + ", ".join(f"{n} {a:.4g}..{b:.4g}" for n, (a, b) in narrow[2].items()) if narrow else ""))
            again = search(remaining, narrow[:2] if narrow else None, again=True)
            restarts.append({"instance": idx, "why": why, "objective": run["value"], "again": again["value"],
                             **({"bounds": narrow[2]} if narrow else {})})
            run = again if again["value"] < run["value"] else run
        for attempt in range(MAX_PLANES_OUT + 1):
            thr = INLIER_SIGMAS * run["sigma"]
            near, background = pool.inliers(problem, run["theta"], thr, background=auto)
            n_in = int(near.sum())
            chance = chance_inliers(problem, run["theta"], remaining, thr)
            by_chance, by_background = auto_rejects(n_in, chance, background) if auto else (False, False)
            rejected = n_in < cfg.min_inliers or by_chance or by_background
            # a curved candidate lying on a big plane (a roller on a table): see fit.degenerate
            pieces = None if rejected or attempt == MAX_PLANES_OUT or not has_curved_parts(problem.parts(run["theta"])) \
                else plane_pieces(remaining, near, thr, rng)
            if pieces is None:
                break
            for piece in pieces:
                planes_out.append({"instance": idx, **piece.to_dict(cloud.offset)})
                _say(cfg, f"instance {idx}: took out a plane of {int(piece.band.sum())} points (the candidate lay on it)")
            pool.take_out(np.logical_or.reduce([piece.band for piece in pieces]))
            remaining = pool.points
            if len(remaining) < max(cfg.min_inliers, problem.spec.dim + 1):
                if not instances:
                    raise FitFailure(f"no instance of {problem.model} found: every candidate lay on a plane of the "
                                     "scan, and once the planes are taken out too few points are left",
                                     file=cloud.path, hint="the scan may hold only planar structure; check --roi")
                break
            run = {**search(remaining), "after_planes": True}
        if len(remaining) < max(cfg.min_inliers, problem.spec.dim + 1):
            break
        if rejected:
            if not instances:
                why = (f"hardly more than the {chance:.0f} that points spread evenly over the scan's box would put "
                        "within the same distance" if by_chance else
                        f"hardly more than the {background:.0f} that the points around it would put there"
                        if by_background else "")
                raise FitFailure(f"no instance of {problem.model} found: the best candidate explains only "
                                 f"{int(near.sum())} points within {thr * 1000:.1f} mm" + (f", {why}" if why else ""),
                                 file=cloud.path, hint="check --noise, the units of the cloud, or narrow --bound")
            stop = {"instance": idx, "inliers": n_in, "chance": chance, "background": background}
            break
        k, n_old = pool.explained_by(problem, run["theta"], thr)
        if n_old > n_in:  # mostly an earlier instance's points: the same object again
            duplicates.append({"candidate": idx, "duplicate_of": instances[k].id, "inliers_new": n_in,
                               "inliers_of_it": n_old})
            _say(cfg, f"instance {idx}: a duplicate of {instances[k].id} ({n_old} of its inliers against "
                      f"{n_in} new ones); its new inliers are taken out")
            pool.take_out(near)
            continue
        inst = pool.take_instance(problem, run["theta"], eps, run["sigma"], len(instances))
        instances.append(inst)
        runs.append(run)
    if not instances:  # nothing was ever searched for: too few points left
        raise FitFailure(f"no instance of {problem.model} found: {len(pool.points)} points, fewer than the "
                         f"{max(cfg.min_inliers, problem.spec.dim + 1)} an instance needs",
                         file=cloud.path, hint="check --roi and the cloud")
    t_end = time.perf_counter()
    robust = cfg.objective == "robust"
    prior = {"rho": background_density(points, len(points)),
             "meaning": "A: model surface area (planes 0); rho: the scan's mean points per m^3"}
    objective = {"type": cfg.objective,
                 "formula": "sum 1 - exp(-d^2/sigma^2) + rho sqrt(pi) sigma A" if robust else "sum d^2",
                 "area_prior": prior if robust else None, "noise": eps, "noise_source": eps_src, "sigma": sigma_for_noise(eps),
                 "sigma_schedule": runs[0]["schedule"] if runs else [],
                 "value": runs[0]["value"] if runs else None,
                 "history": runs[0]["history"] if runs else [],
                 "inlier_threshold": INLIER_SIGMAS * sigma_for_noise(eps)}
    timing = {"total_s": t_end - t_start, "search_s": sum(r["search_s"] for r in runs),
              "polish_s": sum(r["polish_s"] for r in runs)}
    doubts = [f"{inst.id}: no candidate passed the self-check (settings.sources.check); this one is the best by the "
              f"objective, but {run['doubtful']}: it may be an accidental fit through other surfaces (narrow --bound "
              f"or --roi to the object)" for inst, run in zip(instances, runs) if run.get("doubtful")]
    after = [(inst, run) for inst, run in zip(instances, runs) if run.get("after_planes") and not run.get("doubtful")]
    whole = points if len(points) <= 200_000 or not after else points[rng.choice(len(points), 200_000, replace=False)]
    doubts += [f"{inst.id}: on the whole scan it does not stand out of the points around it (2 b + 5 sqrt(b), b the "
               f"points 1 to 4 inlier distances from it, / 3): it was found once planes had been taken out "
               f"(settings.planes_taken_out), and may be made of what they left (narrow --bound or --roi to the object)"
               for inst, run in after if not stands_out(problem, run["theta"], whole, INLIER_SIGMAS * run["sigma"])]
    result = FitResult(model={}, cloud=cloud.info(), objective=objective, instances=instances, timing=timing,
                     settings={"seed": cfg.seed, "instances": cfg.instances, "subsample": cfg.subsample,
                               "grid_culling": pool.describe(),
                               **({"auto_stop": {**stop, "rule": AUTO_RULE}}
                                  if stop and cfg.instances == "auto" else {}),
                               **({"planes_taken_out": {"rule": PLANE_RULE, "planes": planes_out}}
                                  if planes_out else {}),
                               **({"duplicates": {"rule": DUPLICATE_RULE, "candidates": duplicates}}
                                  if duplicates else {}),
                               **({"restarts": {"rule": RESTART_RULE, "siblings": SIBLING_RULE, "searches": restarts}}
                                  if restarts else {}),
                               **({"gave_up": {"rule": GIVE_UP_RULE, "instances": gave_up}} if gave_up else {}),
                               "sources": {"rule": HYPOTHESES_RULE, "check": HYPOTHESES_AGREE_RULE,
                                           "instances": [{"instance": inst.id, "source": run.get("source")}
                                                         for inst, run in zip(instances, runs)]}})
    if doubts:
        result.status.setdefault("warnings", []).extend(doubts)
    return result
