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
import re

import numpy as np
from scipy.optimize import least_squares

from genfit.jaxcfg import jax, jnp

_INDEX = re.compile(r"^(.*)\[(\d+)\]$")


def _pairs(labels: list[str], new_index, family: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Indices (a, b): part a of the old candidate is part b of the new one (`name[k]` ->
    `name[new_index(k)]`; new_index returns None for a part with no place in the new one), for
    the parts named `family` only if given."""
    where = {lab: i for i, lab in enumerate(labels)}
    a, b = [], []
    for i, lab in enumerate(labels):
        m = _INDEX.match(lab)
        if m and (family is None or m.group(1) == family):
            k = new_index(int(m.group(2)))
            j = None if k is None else where.get(f"{m.group(1)}[{k}]")
            if j is not None:
                a.append(i)
                b.append(j)
    return np.asarray(a, int), np.asarray(b, int)


@functools.lru_cache(maxsize=32)
def _batched(frames):
    """thetas (S, dim) -> (S, n_parts, 3) part origins: `frames` vmapped, jitted once per problem.
    Its trace reuses the model's (frames calls the traced evaluation); a jitted jacfwd cost a
    trace of its own in every fresh process (0.7 s for a column row, more for a stairway)."""
    return jax.jit(jax.vmap(lambda theta: frames(theta)[0]))


def frames_jacobian(frames, theta: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(n_parts, 3, len(cols)) derivatives of the part origins in the parameters `cols`, by
    central differences of `frames`, all steps in one batched call (one call per step cost
    ~0.15 ms each, 1.2 s of the 2M-point temple's extraction): exact for a row's origins (linear
    in its parameters), to ~1e-12 for a rotated one."""
    h = 1e-6 * np.maximum(1.0, np.abs(theta[cols]))
    steps = np.zeros((len(cols), len(theta)))
    steps[np.arange(len(cols)), cols] = h
    t = np.asarray(_batched(frames)(np.vstack([theta + steps, theta - steps])), float)
    k = len(cols)
    return np.moveaxis((t[:k] - t[k:]) / (2 * h[:, None, None]), 0, -1)


class IntegerMoves:
    def __init__(self, problem, lo: np.ndarray, hi: np.ndarray, integrality: np.ndarray):
        self.frames = problem.part_frames
        self.labels = problem.part_labels
        self.lo, self.hi, self.integ = lo, hi, integrality
        self.cont = np.flatnonzero(~integrality & (hi > lo))
        self.ints = np.flatnonzero(integrality & (hi > lo))
        self.ok = self.frames is not None and len(self.ints) > 0 and len(self.cont) > 0 and \
            any(_INDEX.match(lab) for lab in self.labels)
        self.families = sorted({m.group(1) for m in map(_INDEX.match, self.labels) if m})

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
        if not self.ok:
            return []
        t_old, m_old = (np.asarray(v) for v in self.frames(theta))
        out = []
        for j in self.ints:
            for n, new_index, fam in moves_of(theta[j]):
                if n < self.lo[j] or n > self.hi[j] or n == theta[j]:
                    continue
                cand = theta.copy()
                cand[j] = n
                a, b = _pairs(self.labels, new_index, fam)
                x = self._solve(cand, t_old, m_old, a, b)
                if x is not None:
                    out.append(x)
        return out

    def _solve(self, cand, t_old, m_old, a, b):
        _, m_new = (np.asarray(v) for v in self.frames(cand))
        keep = m_old[a] & m_new[b]
        if keep.sum() < 2:
            return None
        a, b = a[keep], b[keep]
        cont, lo, hi = self.cont, self.lo[self.cont], self.hi[self.cont]
        target = t_old[a]

        def res(u):
            th = cand.copy()
            th[cont] = u
            return (np.asarray(self.frames(jnp.asarray(th))[0])[b] - target).ravel()

        def jac(u):
            th = cand.copy()
            th[cont] = u
            return frames_jacobian(self.frames, th, cont)[b].reshape(-1, len(cont))

        u0 = np.clip(cand[cont], lo, hi)
        # one Gauss-Newton step first: exact for a row's origins (linear in its parameters), and
        # checked by one more evaluation; scipy's dogbox costs ~1.5 ms of its own per solve (0.5 s
        # of the 2M temple's extraction). Nonlinear targets, and solutions at a bound, go on to it.
        r0 = res(u0)
        x = u0 - np.linalg.lstsq(jac(u0), r0, rcond=None)[0]
        if np.all(x >= lo) and np.all(x <= hi):
            if np.linalg.norm(res(x)) <= 1e-9 * max(1.0, float(np.linalg.norm(r0))):
                out = cand.copy()
                out[cont] = x
                return out
            u0 = x
        try:
            # dogbox: 2 evaluations for these (linear) targets; scipy 1.17's trf stopped at 30, 5e-6 short of a bound
            r = least_squares(res, u0, jac=jac, bounds=(lo, hi), max_nfev=30, method="dogbox")
        except ValueError:
            return None
        out = cand.copy()
        out[cont] = r.x
        return out


WEAK = 0.1  # an end part with under this share of its siblings' median support is pruned


def weak_end(labels: list[str], active: np.ndarray, support: np.ndarray) -> int | None:
    """Index of an active end part `name[k]` (the lowest or highest active k of its name, with at
    least 3 active siblings) whose support (inliers on that part) is below WEAK x the median of
    its name's active parts; None when every end is supported."""
    groups: dict[str, list[tuple[int, int]]] = {}
    for i, lab in enumerate(labels):
        m = _INDEX.match(lab)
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
        m = _INDEX.match(lab)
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
    t_old, m_old = (np.asarray(v) for v in moves.frames(theta))
    best, kept = None, -1
    for cand in moves.neighbours(theta):
        t_new, m_new = (np.asarray(v) for v in moves.frames(cand))
        if m_new.sum() >= m_old.sum() or m_new.sum() <= kept:
            continue
        if np.all(np.linalg.norm(t_new[m_new] - t_old[part], axis=1) > tol):
            best, kept = cand, int(m_new.sum())
    return best
