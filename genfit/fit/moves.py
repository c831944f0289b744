"""Discrete neighbour moves on integer parameters that count repeated parts.

DE rarely changes a count and the positions that go with it in one step, so it settles on a
row with one column too few (ten of eleven right, the eleventh missing) or one shifted by a
column. A move sets the count to n +- 1 and re-solves the continuous parameters so that the parts
already found stay where they are (the repeated part `column[k]` keeps its place as `column[k]`
or `column[k + 1]`: growing or shrinking at either end), which places the new part by the
model's own rule. Moves are kept while they lower the objective.
"""
from __future__ import annotations

import functools
import weakref

import numpy as np

from genfit.fit.objective import native_of
from genfit.fit.origins import INDEX, TableOrigins
from genfit.jaxcfg import jax



def _pairs(labels: list[str], new_index, family: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Indices (a, b): part a of the old candidate is part b of the new one (`name[k]` ->
    `name[new_index(k)]`; new_index returns None for a part with no place in the new one), for
    the parts named `family` only if given."""
    repeated, where = _repeated(tuple(labels))
    a, b = [], []
    for i, name, k in repeated:
        if family is None or name == family:
            k2 = new_index(k)
            j = None if k2 is None else where.get((name, k2))
            if j is not None:
                a.append(i)
                b.append(j)
    return np.asarray(a, int), np.asarray(b, int)


@functools.lru_cache(maxsize=64)
def _repeated(labels: tuple[str, ...]) -> tuple[list, dict]:
    """([(i, name, k)] for the labels `name[k]`, {(name, k): i}): read once per model, where the
    moves pair them ~60 times per search."""
    found = [(i, m.group(1), int(m.group(2))) for i, m in enumerate(map(INDEX.match, labels)) if m]
    return found, {(name, k): i for i, name, k in found}


ROWS = 64  # candidates per call of the batched part origins (one shape: one trace per problem)


@functools.lru_cache(maxsize=32)
def _batched(frames):
    """thetas (ROWS, dim) -> ((ROWS, n_parts, 3) part origins, (ROWS, n_parts) activity):
    `frames` vmapped, jitted once per problem. Its trace reuses the model's (frames calls the
    traced evaluation); a jitted jacfwd cost a trace of its own in every fresh process (0.7 s
    for a column row, more for a stairway)."""
    return jax.jit(jax.vmap(frames))


def frames_many(frames, thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(S, n_parts, 3) part origins and (S, n_parts) activity of the rows of thetas, in calls of
    ROWS rows (the last padded with its first row): a move's candidates, their steps and their
    checks take one call each where one call per candidate had cost ~0.1 ms apiece."""
    thetas = np.atleast_2d(np.asarray(thetas, float))
    S = len(thetas)
    m = ROWS * max(1, -(-S // ROWS))
    if m > S:
        thetas = np.concatenate([thetas, np.repeat(thetas[:1], m - S, axis=0)])
    f = _batched(frames)
    out = [f(thetas[i:i + ROWS]) for i in range(0, m, ROWS)]
    t = np.concatenate([np.asarray(o[0], float) for o in out])[:S]
    act = np.concatenate([np.asarray(o[1], bool) for o in out])[:S]
    return t, act


def _bounded_step(J: np.ndarray, r0: np.ndarray, dlo: np.ndarray, dhi: np.ndarray) -> np.ndarray:
    """The step d within [dlo, dhi] that minimises |r0 + J d|, and of those the shortest: a
    parameter the origins do not depend on (a radius) stays where it was. (A tiny ridge, 1e-6
    of J's norm, picks it; bvls alone put such a parameter at a bound.)"""
    from scipy.optimize import lsq_linear
    lam = 1e-6 * max(1.0, float(np.linalg.norm(J)))
    A = np.vstack([J, lam * np.eye(J.shape[1])])
    b = np.concatenate([-r0, np.zeros(J.shape[1])])
    return np.clip(lsq_linear(A, b, bounds=(np.minimum(dlo, 0.0), np.maximum(dhi, 0.0)), method="bvls").x, dlo, dhi)


def central_steps(theta: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The central differences' rows (theta + steps, then theta - steps) and their steps h."""
    h = 1e-6 * np.maximum(1.0, np.abs(theta[cols]))
    steps = np.zeros((len(cols), len(theta)))
    steps[np.arange(len(cols)), cols] = h
    return np.vstack([theta + steps, theta - steps]), h


def _jacobian(t: np.ndarray, h: np.ndarray) -> np.ndarray:
    """(n_parts, 3, k) from the origins (2 k, n_parts, 3) at central_steps' rows."""
    k = len(h)
    return np.moveaxis((t[:k] - t[k:]) / (2 * h[:, None, None]), 0, -1)


_TABLES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()  # native kernel set -> {bounds: TableOrigins}


def _table_origins(problem, lo, hi, integ):
    """The problem's TableOrigins (fit.origins), built once per native kernel set, or None."""
    nat = native_of(problem)
    if nat is None:
        return None
    memo = _TABLES.setdefault(nat, {})
    key = (tuple(lo), tuple(hi))
    if key not in memo:
        memo[key] = TableOrigins.build(problem, nat, lo, hi, integ)
    return memo[key]


class IntegerMoves:
    def __init__(self, problem, lo: np.ndarray, hi: np.ndarray, integrality: np.ndarray):
        self.frames = problem.part_frames
        self.labels = problem.part_labels
        self.lo, self.hi, self.integ = lo, hi, integrality
        self.cont = np.flatnonzero(~integrality & (hi > lo))
        self.ints = np.flatnonzero(integrality & (hi > lo))
        self.ok = self.frames is not None and len(self.ints) > 0 and len(self.cont) > 0 and \
            any(INDEX.match(lab) for lab in self.labels)
        self.families = sorted({m.group(1) for m in map(INDEX.match, self.labels) if m})
        self._family = np.array([m.group(1) if m else "" for m in map(INDEX.match, self.labels)], dtype=object)
        self._problem = problem
        self._table = None

    def origins(self, thetas) -> tuple[np.ndarray, np.ndarray]:
        """(S, n_parts, 3) part origins and (S, n_parts) activity of the rows of thetas: from the
        native part table where it reproduces the frames (fit.origins), else the vmapped frames."""
        if self._table is None:
            self._table = _table_origins(self._problem, self.lo, self.hi, self.integ) or False
        return self._table(thetas) if self._table else frames_many(self.frames, thetas)

    def neighbours(self, theta: np.ndarray) -> list[np.ndarray]:
        """Candidates with one integer parameter moved by +-1, the other parts kept in place."""
        return self._moved(theta, lambda n: [(n + d, lambda k, s=s: k + s, None) for d in (-1, 1)
                                              for s in sorted({0, d})])

    def harmonics(self, theta: np.ndarray) -> list[np.ndarray]:
        """Candidates with one integer parameter halved or cut to a third (every other or every
        third part of one name kept in place, at each offset), doubled or tripled. A flight of
        twice as many half-height steps has a riser on each real riser and every other tread on a
        real tread: a trap as deep as the shifted row. So is a row of thin columns at a third, or
        two thirds, of the real spacing (the 2M-point temple, 2 of 10 seeds): a third of it is the
        real row or every other column of it, which doubling completes (see run._improve_integers,
        which tries these twice in a row). Part centres only match to within a fraction of a
        step here, so these candidates want a polish before they are compared."""
        def moves_of(n):
            out = [(2 * n, lambda k: 2 * k, None), (3 * n - 2, lambda k: 3 * k, None)]
            for q in (2, 3):
                out += [(np.floor((n + q - 1 - p) / q), lambda k, p=p, q=q: (k - p) // q if k % q == p else None, fam)
                        for fam in self.families for p in range(q)]
            return out
        return self._moved(theta, moves_of)

    def _moved(self, theta, moves_of) -> list[np.ndarray]:
        """The moves' candidates, each re-solved so that its parts paired with the old ones stay in
        place. One Gauss-Newton step for every candidate at once (three batched calls: the
        candidates' origins, their steps, the steps' checks), or where it leaves the bounds the
        linearisation's bounded optimum: exact for a row's origins (linear in its parameters).
        Only where the check finds the origins nonlinear does scipy's dogbox go on (~17 ms a
        solve)."""
        if not self.ok:
            return []
        jobs = []
        for j in self.ints:
            for n, new_index, fam in moves_of(theta[j]):
                if n < self.lo[j] or n > self.hi[j] or n == theta[j]:
                    continue
                cand = theta.copy()
                cand[j] = n
                cand[self.cont] = np.clip(cand[self.cont], self.lo[self.cont], self.hi[self.cont])
                jobs.append((cand,) + _pairs(self.labels, new_index, fam))
        if not jobs:
            return []
        t, act = self.origins(np.vstack([theta[None]] + [c[None] for c, _, _ in jobs]))
        t_old, m_old = t[0], act[0]
        cont, lo, hi = self.cont, self.lo[self.cont], self.hi[self.cont]
        live = []  # (cand, b, target, residual at cand)
        for (cand, a, b), t_new, m_new in zip(jobs, t[1:], act[1:]):
            for sel in self._anchors(a, m_old, m_new):
                keep = m_old[a] & m_new[b] & sel
                if keep.sum() >= 2:
                    live.append((cand, b[keep], t_old[a[keep]], (t_new[b[keep]] - t_old[a[keep]]).ravel()))
        if not live:
            return []
        rows, hs = zip(*(central_steps(cand, cont) for cand, *_ in live))
        tj = self.origins(np.vstack(rows))[0]
        k2 = 2 * len(cont)
        xs, predicted = [], []
        for i, (cand, b, target, r0) in enumerate(live):
            J = _jacobian(tj[i * k2:(i + 1) * k2], hs[i])[b].reshape(-1, len(cont))
            u0 = cand[cont]
            u = u0 - np.linalg.lstsq(J, r0, rcond=None)[0]
            if not (np.all(u >= lo) and np.all(u <= hi)):  # the step leaves the bounds: the linearisation's
                u = u0 + _bounded_step(J, r0, lo - u0, hi - u0)  # bounded optimum
            x = cand.copy()
            x[cont] = u
            xs.append(x)
            predicted.append(r0 + J @ (u - u0))
        tx = self.origins(np.vstack(xs))[0]
        out = []
        for (cand, b, target, r0), x, t_x, pred in zip(live, xs, tx, predicted):
            # checked: the origins at x are the linearisation's (a row's, linear in its parameters)
            if np.linalg.norm((t_x[b] - target).ravel() - pred) <= 1e-7 * max(1.0, float(np.linalg.norm(r0))):
                out.append(x)
                continue
            x = self._solve(cand, b, target, cand[cont])
            if x is not None:
                out.append(x)
        return out

    def _anchors(self, a, m_old, m_new) -> list[np.ndarray]:
        """Which of the pairs a (old parts) hold the candidate in place: all of them, and where the
        move changed the number of some names' active parts but not of others, also those of the
        unchanged names alone. A temple whose short rows hold 2 columns where there are 3: grown to
        3, the long rows keep their places and the short rows' spacing follows from them, where
        holding the 2 wrong columns too shifts the whole plan (the 200k temple: 147,590 against
        121,692 for the long rows held, below the 4-column plan's 126,682)."""
        every = np.ones(len(a), bool)
        if len(self.families) < 2:
            return [every]
        fam = self._family
        changed = {f for f in self.families if int(m_old[fam == f].sum()) != int(m_new[fam == f].sum())}
        if not changed or len(changed) == len(self.families):
            return [every]
        return [every, ~np.isin(fam[a], sorted(changed))]

    def _solve(self, cand, b, target, u0):
        """The candidate whose parts b lie on `target`, by bounded least squares from u0."""
        cont, lo, hi = self.cont, self.lo[self.cont], self.hi[self.cont]

        def res(u):
            th = cand.copy()
            th[cont] = u
            return (self.origins(th[None])[0][0][b] - target).ravel()

        def jac(u):
            th = cand.copy()
            th[cont] = u
            rows, h = central_steps(th, cont)
            return _jacobian(self.origins(rows)[0], h)[b].reshape(-1, len(cont))
        from scipy.optimize import least_squares
        try:
            # dogbox: 2 evaluations for these (linear) targets; scipy 1.17's trf stopped at 30, 5e-6 short of a bound
            r = least_squares(res, np.clip(u0, lo, hi), jac=jac, bounds=(lo, hi), max_nfev=30, method="dogbox")
        except ValueError:
            return None
        out = cand.copy()
        out[cont] = r.x
        return out


def descend(obj, moves: IntegerMoves, theta: np.ndarray, points, s2: float, ok, rho: float = 0.0,
            max_moves: int = 6) -> tuple[np.ndarray, float]:
    """Greedy neighbour moves (IntegerMoves.neighbours, those ok(candidate) allows) while the
    best of them lowers obj's value (Objective.value / values, or any object with those calls):
    (theta, its value)."""
    v = float(obj.value(theta, points, s2, rho))
    for _ in range(max_moves):
        cands = [c for c in moves.neighbours(theta) if ok(c)]
        if not cands:
            break
        vals = obj.values(np.stack(cands), points, s2, rho)
        i = int(np.argmin(vals))
        if not vals[i] < v:
            break
        theta, v = cands[i], float(vals[i])
    return theta, v


WEAK = 0.1  # an end part with under this share of its siblings' median support is pruned


def weak_end(labels: list[str], active: np.ndarray, support: np.ndarray) -> int | None:
    """Index of an active end part `name[k]` (the lowest or highest active k of its name, with at
    least 3 active siblings) whose support (inliers on that part) is below WEAK x the median of
    its name's active parts; None when every end is supported."""
    groups: dict[str, list[tuple[int, int]]] = {}
    for i, lab in enumerate(labels):
        m = INDEX.match(lab)
        if m and active[i]:
            groups.setdefault(m.group(1), []).append((int(m.group(2)), i))
    for parts in groups.values():
        if len(parts) < 3:
            continue
        parts.sort()
        med = float(np.median([support[i] for _, i in parts]))
        for _, i in (parts[0], parts[-1]):
            if support[i] < WEAK * med:
                return i
    return None


def weak_part(labels: list[str], active: np.ndarray, support: np.ndarray, share: float = WEAK) -> int | None:
    """Index of an active repeated part `name[k]` (of a name with 2 or more active parts) whose
    support is below `share` x the best of its name's; None when every one holds data: a row
    with a column standing on the platform between real ones (a comb), or one off the real row."""
    groups: dict[str, list[int]] = {}
    for i, lab in enumerate(labels):
        m = INDEX.match(lab)
        if m and active[i]:
            groups.setdefault(m.group(1), []).append(i)
    for parts in groups.values():
        if len(parts) < 2:
            continue
        best = max(support[i] for i in parts)
        for i in parts:
            if support[i] < share * best:
                return i
    return None


def without_part(moves: IntegerMoves, theta: np.ndarray, part: int, tol: float) -> np.ndarray | None:
    """The neighbour (moves.neighbours) with fewer active parts in which no part stands where
    `part` stood (within tol, m): the row shrunk at that end, the others kept in place. Of
    several, the one that loses fewest parts (a stair's step is a riser and a tread)."""
    cands = moves.neighbours(theta)
    if not cands:
        return None
    t, act = moves.origins(np.vstack([theta[None]] + [c[None] for c in cands]))
    t_old, m_old = t[0], act[0]
    best, kept = None, -1
    for cand, t_new, m_new in zip(cands, t[1:], act[1:]):
        if m_new.sum() >= m_old.sum() or m_new.sum() <= kept:
            continue
        if np.all(np.linalg.norm(t_new[m_new] - t_old[part], axis=1) > tol):
            best, kept = cand, int(m_new.sum())
    return best
