"""The cloud's points not yet explained, and the instance an explanation makes (used by fit.run):
inliers, their background, standard errors, and which earlier instance a candidate's points
belong to (duplicates)."""
from __future__ import annotations

import numpy as np

from genfit.fit.grid import CellGrid
from genfit.fit.objective import CULL_SIGMAS, distances
from genfit.fit.uncertainty import standard_errors
from genfit.problem import FitProblem
from genfit.result import Instance

INLIER_SIGMAS = 2.5  # a point within 2.5 sigma (about 3 noise levels) of the surface is an inlier
SHELL = 4.0          # --instances auto: the background is counted from 1 to SHELL inlier distances out


def dist_fn(problem: FitProblem, theta):
    """points (m, 3) -> (m,) their distances to the model at theta (objective.distances)."""
    return lambda q: distances(problem, theta, q)


def instance_of(problem: FitProblem, theta, points, eps: float, sigma: float, idx: int,
              d=None, se=None) -> tuple[Instance, np.ndarray]:
    """d, se: the points' distances and the standard errors, when the caller has them."""
    spec = problem.spec
    lo, hi = spec.bounds()
    d = dist_fn(problem, theta)(points) if d is None else d
    thr = INLIER_SIGMAS * sigma
    inl = d < thr
    near = d < CULL_SIGMAS * sigma  # beyond, a point carries exp(-36) of the score and no error weight
    if not near.all():  # a whole cloud (one instance, no grid): the near points alone from here on
        points, d = points[near], d[near]
    se = standard_errors(problem, theta, points, sigma, spec.integrality(), lo, hi, d=d) if se is None else se
    names = spec.free
    stderr, k = {}, 0
    for p in names:
        v = se[k:k + p.size]
        k += p.size
        vals = [None if not np.isfinite(x) else float(x) for x in v]
        stderr[p.name] = vals[0] if p.size == 1 else vals
    for p in spec.params:
        if not p.free:
            stderr.setdefault(p.name, 0.0 if p.size == 1 else [0.0] * p.size)
    score = float(np.sum(np.exp(-(d ** 2) / sigma ** 2)))
    parts = [{"label": f"{problem.model}_{idx}/{q['label']}", "class": q["class"], "primitive": q["primitive"]}
             for q in problem.parts(theta)]
    n_in = int(inl.sum())
    rms = float(np.sqrt(np.mean(d[d < thr] ** 2))) if n_in else None  # d: the near points' by now
    inst = Instance(f"{problem.model}_{idx}", spec.to_user(theta), stderr, score, n_in, rms, parts)
    return inst, inl


class Pool:
    """The cloud's points not yet explained (by an instance, or a plane taken out), kept in sync
    with their grid (fit.grid) when culling: the passes over all of them visit only the cells near
    the model."""

    def __init__(self, points: np.ndarray, cull: bool):
        self.all = points
        self.alive = np.ones(len(points), bool)
        self.owner = np.full(len(points), -1)  # the instance that explained each point (-2: a plane taken out)
        self._points = points
        self.grid = CellGrid(points) if cull else None

    def _remove(self, index: np.ndarray, owner: int = -2) -> None:
        self.alive[index] = False
        self.owner[index] = owner
        if self.grid is not None:
            self.grid.remove(index)
        self._points = None  # gathered again when next asked for (after the last instance, never)

    @property
    def points(self) -> np.ndarray:
        """The points not yet explained (a copy of those alive, made when first asked for after a
        removal: 2M points 0.03 s by np.compress, where a boolean index of the (n, 3) rows took
        0.09-0.19 s)."""
        if self._points is None:
            self._points = np.compress(self.alive, self.all, axis=0)
            self._points.flags.writeable = False  # frozen: cloud.bbox computes its box once
        return self._points

    def take_out(self, mask: np.ndarray) -> None:
        """Remove the points `mask` (bool over self.points)."""
        self._remove(np.flatnonzero(self.alive)[mask])

    def inliers(self, problem: FitProblem, theta, t: float, background: bool = False) -> tuple[np.ndarray, float]:
        """(bool over self.points: within t of the model, and with background=True its background:
        the points 1 to SHELL distances t out, scaled to a band of width 2 t, i.e. what its
        surroundings would put among its inliers; else 0). One pass over the points for both. A
        real surface stands out of its background (a column of the Theseus-like temple: 12x); fat
        columns spanning the temple, whose inliers are outliers and rings on the platform and the
        roof, do not (1.3-1.8x)."""
        reach = SHELL * t if background else t
        if self.grid is None:
            d = dist_fn(problem, theta)(self.points)
            mask, n_shell = d < t, int(np.count_nonzero((d >= t) & (d < reach)))
        else:
            nr = self.grid.near(dist_fn(problem, theta), reach)
            m = np.zeros(len(self.all), bool)
            m[nr.index[nr.d < t]] = True
            mask, n_shell = m[self.alive], int(np.count_nonzero(nr.d >= t))
        return mask, (n_shell / (SHELL - 1) if background else 0.0)

    def take_instance(self, problem: FitProblem, theta, eps: float, sigma: float, idx: int) -> Instance:
        """The instance at theta, its inliers removed from the pool."""
        if self.grid is None:
            inst, inl = instance_of(problem, theta, self.points, eps, sigma, idx)
            self._remove(np.flatnonzero(self.alive)[inl], idx)
            return inst
        nr = self.grid.near(dist_fn(problem, theta), CULL_SIGMAS * sigma)
        inst, inl = instance_of(problem, theta, nr.points, eps, sigma, idx, d=nr.d)
        self._remove(nr.index[inl], idx)
        return inst

    def explained_by(self, problem: FitProblem, theta, t: float) -> tuple[int, int]:
        """(k, n): of the points within t of the model that earlier instances explained, the most
        are instance k's, n of them (k = -1, n = 0 when none)."""
        taken = np.flatnonzero(self.owner >= 0)
        if not len(taken):
            return -1, 0
        d = dist_fn(problem, theta)(self.all[taken])
        counts = np.bincount(self.owner[taken[d < t]], minlength=self.owner.max() + 1)
        k = int(np.argmax(counts))
        return k, int(counts[k])

    def describe(self) -> dict | None:
        g = self.grid
        return None if g is None else {"cell_m": g.h, "cells": g.n_cells, "rule": "cells whose centre lies "
                                       "beyond cut + half their diagonal hold no point within cut"}
