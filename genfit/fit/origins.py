"""The part origins and activity of many candidates at once, for the integer moves (fit.moves).

A move re-solves its candidate so that the parts already found stay in place, which takes the
origins of every part (`column[k]` one by one) at the candidate, at its steps and at the
solution. The model's own `part_frames`, vmapped, gives them in one call per batch; but in
every fresh process its trace cost ~0.8 s and its compile ~0.3 s (a column row), on the first
search's path. The native part table (compiler.native), which the search has traced and
compiled already, holds the same origins: each part's frame and, for a translational loop
lowered to an array, its first instance, its step and its range. `TableOrigins` reads them
from there, once it has checked that they agree with the model's own parts (`problem.parts`) at
test candidates; where they do not (a structure the table lays out otherwise), the moves keep
the vmapped frames.
"""
from __future__ import annotations

import re

import numpy as np

INDEX = re.compile(r"^(.*)\[(\d+)\]$")  # a repeated part's label: `name[k]`


class TableOrigins:
    """thetas (S, dim) -> ((S, n_parts, 3) origins in the cloud's frame, (S, n_parts) activity)
    of the parts `part_labels` names, from the native table's columns."""

    def __init__(self, nat, origin, t_cols, d_cols, k, mask_col, range_cols):
        self.nat, self.origin = nat, np.asarray(origin, float)
        self.t_cols, self.d_cols, self.k = t_cols, d_cols, k
        self.mask_col, self.range_cols = mask_col, range_cols

    def __call__(self, thetas):
        tab, _ = self.nat.table(np.atleast_2d(np.asarray(thetas, float)), 1.0, 0.0, 1)
        tab = np.asarray(tab, float)
        arr = self.d_cols[:, 0] >= 0
        t = tab[:, self.t_cols] + self.origin
        d = np.where(arr[None, :, None], tab[:, np.maximum(self.d_cols, 0)], 0.0)
        t = t + self.k[None, :, None] * d
        act = tab[:, self.mask_col] > 0.5
        start, stop = tab[:, np.maximum(self.range_cols[:, 0], 0)], tab[:, np.maximum(self.range_cols[:, 1], 0)]
        inside = (self.k[None] >= start) & (self.k[None] < stop)
        return t, act & np.where(arr[None], inside, True)

    @classmethod
    def build(cls, problem, nat, lo, hi, integ) -> TableOrigins | None:
        """The table's origins for `problem`, or None where they do not reproduce its parts
        (origins of the active parts, and every part's activity) at test candidates."""
        slots, labels = nat.slots, problem.part_labels
        if len(set(labels)) != len(labels):
            return None  # parts are matched to the table by label
        lo, hi, integ = np.asarray(lo, float), np.asarray(hi, float), np.asarray(integ, bool)
        rng = np.random.default_rng(0)
        tests = []
        for top in (True, False, True):  # the counts at their maxima (every instance), then at random
            th = lo + rng.random(len(lo)) * (hi - lo)
            th[integ] = np.round(hi[integ] if top else th[integ])
            tests.append(th)
        tests = np.array(tests)
        try:
            want = [_frames_of(problem, th) for th in tests]
            tab = np.asarray(nat.table(tests, 1.0, 0.0, 1)[0], float)
        except Exception:  # noqa: BLE001  the moves keep the vmapped frames
            return None
        origin = np.asarray(problem.origin, float)
        scale = 1e-9 * max(1.0, float(np.abs(tab).max(initial=0.0)))
        t_cols, d_cols, k, mask_col, range_cols = [], [], [], [], []
        for i, lab in enumerate(labels):
            m = INDEX.match(lab)
            found = []
            for s in slots:
                if s.array != (m is not None):
                    continue
                kk = int(m.group(2)) if m else 0
                o = s.offset
                tc = [o + 9, o + 10, o + 11]
                dc = [o + 12, o + 13, o + 14] if s.array else [-1, -1, -1]
                rc = [o + 15, o + 16] if s.array else [-1, -1]
                mc = o + s.width - 1  # a slot's last column: whether the part is active
                ok = True
                for th_i, (t_want, a_want) in enumerate(want):
                    row = tab[th_i]
                    t = row[tc] + origin + (kk * row[dc] if s.array else 0.0)
                    act = row[mc] > 0.5 and (not s.array or row[rc[0]] <= kk < row[rc[1]])
                    if act != bool(a_want[i]) or (act and np.abs(t - t_want[i]).max() > scale):
                        ok = False
                        break
                if ok:
                    found.append((tc, dc, kk, mc, rc))
            if len(found) != 1:  # no slot, or several, gives this part: not the table's structure
                return None
            tc, dc, kk, mc, rc = found[0]
            t_cols.append(tc)
            d_cols.append(dc)
            k.append(kk)
            mask_col.append(mc)
            range_cols.append(rc)
        if not any(bool(np.asarray(a).any()) for _, a in want):
            return None  # nothing active at the tests: nothing checked
        return cls(nat, origin, np.array(t_cols), np.array(d_cols), np.array(k, float), np.array(mask_col),
                   np.array(range_cols))


def _frames_of(problem, theta) -> tuple[np.ndarray, np.ndarray]:
    """(n_parts, 3) origins (NaN where inactive) and (n_parts,) activity at theta, from the
    model's parts (`problem.parts`: the evaluation compile_problem traced already; part_frames'
    own trace cost ~0.5 s of a fresh process's first search)."""
    at = {p["label"]: p["t"] for p in problem.parts(theta)}
    t = np.array([at.get(lab, np.full(3, np.nan)) for lab in problem.part_labels], float)
    return t, np.array([lab in at for lab in problem.part_labels])


def active_of(problem, theta) -> np.ndarray:
    """(n_parts,) whether each part of problem.part_labels is active at theta."""
    if len(set(problem.part_labels)) != len(problem.part_labels):
        return np.asarray(problem.part_frames(theta)[1])
    return _frames_of(problem, theta)[1]
