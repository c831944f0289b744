"""A composed model's first search, from its components' instances (COMPOSE_RULE).

The temple is four ColumnRow parts on a platform: eleven parameters, two of them counts, and a
search over all of them on the scan settles on combs of thin columns (the 200k temple, base and
height set: 23-24 x 10-14 columns of 5-25 cm, objective 145,000-147,000 against the truth's
121,700). Its component alone is found reliably (`column_row --instances auto`: 28 of 28
columns). So the composite is searched in three steps:

1. the component's instances on the scan (fit.run.fit, --instances auto), and the origins of
   their parts (a column's foot): a few dozen points;
2. the composite's parameters searched so that the origins of its component parts and those
   points match (the annealed search of fit.search on a robust two-sided distance between the
   two sets, its part origins from the native table: ~ms a generation);
3. the parameters the origins do not move (a radius, a platform's margins and thickness) searched
   on the scan with the others held where step 2 put them, then the usual polish over every
   parameter (fit.run.fit_one).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from genfit.diagnostics import GenfitError
from genfit.fit.moves import IntegerMoves, central_steps, descend, frames_many
from genfit.fit.objective import batch_violation
from genfit.fit.search import anneal_search

COMPOSE_RULE = ("a model whose top-level parts call another model (its component) is first searched from "
                "the component's instances (--instances auto): its parameters so that its component parts' "
                "origins lie on the instances' part origins (a robust two-sided distance between the two "
                "sets), then the parameters those origins do not move on the scan with the others held, "
                "then polished over every parameter")
STAGES = 5  # the origins' sigma from the instances' part spacing down to SIGMA_NOISE noise levels
SIGMA_NOISE = 3.0


def theta_of(problem, params: dict) -> np.ndarray:
    """An instance's `params` (fit.pool.instance_of) as the problem's theta."""
    return np.concatenate([np.asarray(params[p.name], float).reshape(-1) for p in problem.spec.free]) \
        if problem.spec.free else np.zeros(0)


def _targets(comp, cloud, eps: float, cfg, fit_fn) -> tuple[np.ndarray, np.ndarray, list] | None:
    """The component's instances, fitted at the caller's noise level: ((m, 3) the origins of
    their active parts, (3,) the axes the fit measured (_measured), each instance's id, inliers
    and counts), or None."""
    say = cfg.progress
    sub_cfg = replace(cfg, instances="auto", noise=eps, noise_source="the composite's",
                      extra={**cfg.extra, "compose": False},
                      progress=(lambda m: say(f"{comp.name}: {m}")) if say else None)
    try:
        res = fit_fn(comp.problem, cloud, sub_cfg)
    except GenfitError:
        return None
    if not res.instances or comp.problem.part_frames is None:
        return None
    thetas = np.stack([theta_of(comp.problem, i.params) for i in res.instances])
    t, act = frames_many(comp.problem.part_frames, thetas)
    ints = [p.name for p in comp.problem.spec.free if p.integer]
    return t[act], _measured(comp.problem, thetas), \
        [{"id": i.id, "inliers": i.inliers, **{k: i.params[k] for k in ints}} for i in res.instances]


def _shifts(origins, theta: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((len(cols), n_parts, 3) how far each part origin moves as each parameter cols[i] moves
    (central differences, fit.moves' steps), (n_parts,) the parts active at theta). origins:
    thetas (S, dim) -> ((S, n_parts, 3), (S, n_parts)), as IntegerMoves.origins."""
    rows, _ = central_steps(theta, cols)
    t, act = origins(np.vstack([theta[None], rows]))
    k = len(cols)
    return np.abs(t[1:k + 1] - t[k + 1:]), act[0]


def _measured(problem, thetas: np.ndarray) -> np.ndarray:
    """Which axes of the component's part origins its fit measured: those that one of its free
    continuous parameters moves, at one of its instances. A column row's feet stand at its
    `base`, which the row takes as given (set, or the scan's floor by default): their height is
    then not the scan's but the setting's, and the match leaves it out."""
    lo, hi = problem.spec.bounds()
    cols = np.flatnonzero(~problem.spec.integrality() & (hi > lo))
    out = np.zeros(3, bool)
    for theta in thetas if len(cols) else ():
        d, live = _shifts(lambda x: frames_many(problem.part_frames, x), theta, cols)
        out |= d[:, live].max(axis=(0, 1), initial=0.0) > 1e-9
    return out


class _Match:
    """The search's objective for step 2 (Objective.values' call): over the candidates' active
    component parts P and the targets T, sum_P psi(d(p, T)) + sum_T psi(d(t, P)), psi(d) = 1 -
    exp(-d^2 / sigma^2), so that a part off the targets and a target without a part both cost
    one; a candidate that breaks a `require` costs every part and target. Only the axes the
    component's fit measured count (_measured)."""

    def __init__(self, moves: IntegerMoves, family: np.ndarray, targets: np.ndarray, axes: np.ndarray, viol):
        self.moves, self.family, self.axes, self.viol = moves, family, axes, viol
        self.T = targets[:, axes]

    def values(self, x, points=None, s2=1.0, rho=0.0, single=False) -> np.ndarray:
        x = np.atleast_2d(np.asarray(x, float))
        t, act = self.moves.origins(x)
        P, a = t[:, self.family][:, :, self.axes], act[:, self.family]
        d2 = np.sum((P[:, :, None, :] - self.T[None, None]) ** 2, axis=-1)  # (S, parts, targets)
        psi_p = np.where(a, 1.0 - np.exp(-d2.min(axis=2) / s2), 0.0).sum(axis=1)
        d2 = np.where(a[:, :, None], d2, np.inf)
        psi_t = (1.0 - np.exp(-d2.min(axis=1) / s2)).sum(axis=1)
        out = psi_p + psi_t
        if self.viol is not None:
            out = np.where(np.asarray(self.viol(x)) > 0, len(self.T) + self.family.sum(), out)
        return out

    def value(self, x, points=None, s2=1.0, rho=0.0) -> float:
        return float(self.values(np.asarray(x)[None], points, s2, rho)[0])


def _spacing(T: np.ndarray) -> float:
    """The median distance from a target to its nearest other one."""
    d = np.sqrt(np.sum((T[:, None] - T[None]) ** 2, axis=-1))
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))


def _held(moves: IntegerMoves, family: np.ndarray, axes: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """bool over theta: the integers, and the continuous parameters that move the component
    parts' origins along the measured axes at theta (those the match placed)."""
    held = moves.integ.copy()
    d, live = _shifts(moves.origins, theta, moves.cont)
    held[moves.cont] = d[:, live & family][:, :, axes].max(axis=(1, 2), initial=0.0) > 1e-9
    return held


def composed_search(problem, cloud, points, eps: float, cfg, rng, grid, fit_fn, fit_one_fn) -> dict | None:
    """fit_one's run for `problem` found through its components (module doc), or None when it
    has none or their instances cannot be found (the caller searches as usual)."""
    comps = problem.meta.get("components")
    if comps is None or not cfg.extra.get("compose", True) or problem.part_frames is None or problem.spec.dim == 0:
        return None
    lo, hi = problem.spec.bounds()
    integ = problem.spec.integrality()
    moves = IntegerMoves(problem, lo, hi, integ)
    try:  # a component that does not compile on its own is no component
        comps = comps() if len(moves.cont) else []
    except GenfitError:
        return None
    if len(comps) != 1:
        return None
    comp = comps[0]
    family = np.array([any(lab.startswith(p + "/") for p in comp.parts) for lab in problem.part_labels])
    found = _targets(comp, cloud, eps, cfg, fit_fn) if family.any() else None
    if found is None or len(found[0]) < 2 or not found[1].any():
        return None
    T, axes, instances = found
    if cfg.progress:
        cfg.progress(f"{problem.model}: searching for {len(T)} {comp.name} part origins")
    viol = batch_violation(problem.violation) if problem.violation is not None and \
        problem.meta.get("n_requires") else None
    match = _Match(moves, family, T, axes, viol)
    top, bottom = _spacing(T[:, axes]), SIGMA_NOISE * eps
    sigmas = list(np.geomspace(top, min(bottom, top), STAGES)) if top > bottom else [top]
    feasible = (lambda x: np.asarray(viol(x)) <= 0) if viol is not None else None  # noqa: E731

    def improve(theta, s):  # the integer moves on the match (a broken `require` already costs all)
        return descend(match, moves, theta, None, s * s, lambda c: True)
    pop, en = anneal_search(match, None, lo, hi, integ, sigmas, rng, popsize=cfg.popsize,
                            gens_per_stage=cfg.gens_per_stage, feasible=feasible, improve=improve)
    seed = pop[0]
    held = _held(moves, family, axes, seed)
    slo, shi = np.where(held, seed, lo), np.where(held, seed, hi)
    run = fit_one_fn(problem, points, eps, cfg, rng, grid, bounds=(slo, shi))
    run["history"].insert(0, {"stage": "composed", "rule": COMPOSE_RULE, "component": comp.name,
                              "instances": instances, "targets": int(len(T)), "match": float(en[0]),
                              "match_sigma": float(sigmas[-1]),
                              "held": [n for n, h in zip(problem.spec.names(), held) if h]})
    return run
