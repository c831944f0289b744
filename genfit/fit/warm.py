"""The polish's programs traced and compiled while the global search runs.

In a fresh process every kernel costs its trace, lowering and (cached) compilation the first
time it runs: 0.1-0.4 s each, ~2.3 s for the programs a column row's polish, last polish and
standard errors need after the search (session 12, the demo). The search spends most of its time
in XLA, which releases the GIL; a thread that calls those programs once on dummy points of the
block sizes they will see (objective.blocks) does their tracing meanwhile, so the polish finds
them ready. Calls are the same public calls the fit makes (same shapes, dtypes and Python
scalars), so they fill the same caches; their values are thrown away.
"""
from __future__ import annotations

import atexit
import importlib
import threading
import weakref

import numpy as np

from genfit.fit.moves import IntegerMoves
from genfit.fit.objective import BLOCKS, Objective, block_size, distances, native_of, over_blocks
from genfit.fit.support import SUPPORT_POINTS
from genfit.problem import FitProblem


def _mid(lo, hi, integ) -> np.ndarray:
    """The middle of the bounds, integers rounded: the dummy candidate the warm-up calls take."""
    theta = (lo + hi) / 2
    theta[integ] = np.round(theta[integ])
    return theta


def _calls(problem: FitProblem, obj: Objective, lo, hi, integ, n_sub: int, s2: float, rho: float):
    from genfit.fit.uncertainty import INLIER, _moments
    from genfit.jaxcfg import jnp
    yield lambda: importlib.import_module("scipy.optimize")  # the polish's and the moves' (~0.9 s)
    theta = _mid(lo, hi, integ)
    free = ~integ & (hi > lo)
    big = np.zeros((BLOCKS[-1], 3))
    for size in sorted({block_size(n_sub), BLOCKS[-1]}):  # the harmonic polishes' subsample, the near sets
        pts = big[:size]
        yield lambda pts=pts: obj.value(theta, pts, s2, rho)
        yield lambda pts=pts: obj.value_and_grad(theta, pts, s2, rho, free=free)
    yield lambda: distances(problem, theta, big)  # the native kernel's, else XLA's sqdistance
    if native_of(problem) is None:
        yield lambda: over_blocks(lambda q: problem.distance(theta, q), big)
    if problem.area is not None:
        yield lambda: problem.area(theta)
    if free.any() and obj._curv is not None:
        basis = np.eye(len(theta))[free]
        yield lambda: obj.curvature(theta, big, s2, basis, rho)
        if native_of(problem) is None:  # else the standard errors take the native kernel's gradients
            th, jb, w = jnp.asarray(theta, float), jnp.asarray(basis), np.ones(len(big))
            sigma = float(np.sqrt(s2))
            yield lambda: _moments(problem.sqdistance)(th, big, w, jb, sigma ** 2, (INLIER * sigma) ** 2)
    if problem.part_frames is not None and any("[" in lab for lab in problem.part_labels):
        sup = big[:block_size(SUPPORT_POINTS)]  # the part support of the prune and of doubt (fit.support)
        yield lambda: over_blocks(lambda q: problem.part_sqdistance(theta, q).T, sup)


class WarmUp:
    """The thread of `warm_up`; `stop` lets its current call finish and ends it (before the fit
    returns: a thread still compiling at interpreter exit crashes the process)."""

    def __init__(self, calls):
        self._calls, self._done = calls, threading.Event()
        self.thread = threading.Thread(target=self._run, name="genfit-warm-up", daemon=True)
        _LIVE.add(self)
        self.thread.start()

    def _run(self):
        try:  # Linux: a thread's own niceness; the search's XLA threads come first
            import os
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
        except (AttributeError, OSError):
            pass
        for call in self._calls:
            if self._done.is_set():
                break
            try:
                call()
            except Exception:  # noqa: BLE001  the fit's own call will raise it where it matters
                pass

    def stop(self) -> None:
        self._done.set()
        self.thread.join()


_LIVE: "weakref.WeakSet[WarmUp]" = weakref.WeakSet()


@atexit.register
def _stop_all() -> None:  # a fit that raised did not stop its thread
    for w in list(_LIVE):
        w.stop()


def warm_up(problem: FitProblem, obj: Objective, lo, hi, integ, n_sub: int, sigma: float,
            rho: float) -> WarmUp:
    """Run each of the polish's programs once in a thread (see module doc)."""
    return WarmUp(_calls(problem, obj, np.array(lo, float), np.array(hi, float), np.asarray(integ, bool),
                         n_sub, float(sigma) ** 2, float(rho)))


def warm_search(problem: FitProblem, nat, lo, hi, integ, popsize: int) -> WarmUp:
    """The global search's own first calls, traced in a thread while the cloud's noise level is
    measured and its grid built (numpy, which mostly releases the GIL): the native part table
    (its numba code's build, or its JAX program's trace at one batch size), without a native table the
    `require` check at the shapes the search asks for (its initial draws and single candidates), the part origins and their batched
    steps (fit.moves). In a fresh process each cost its trace on the first search's path:
    ~0.65 s for the table, ~0.6 s for a column row's check."""
    from genfit.fit.objective import batch_violation
    from genfit.fit.search import INIT_DRAWS
    lo, hi, integ = np.array(lo, float), np.array(hi, float), np.asarray(integ, bool)
    theta = _mid(lo, hi, integ)
    n_pop = max(popsize * len(lo), 20)

    def calls():
        if nat is not None:  # its violation column is the search's feasibility test too
            yield lambda: nat.table(theta[None], 1.0, 0.0, 1)
        elif problem.violation is not None and problem.meta.get("n_requires"):
            viol = batch_violation(problem.violation)
            for m in (INIT_DRAWS * n_pop, 1):
                yield lambda m=m: viol(np.repeat(theta[None], m, axis=0))
        moves = IntegerMoves(problem, lo, hi, integ)
        if moves.ok:
            yield lambda: moves.origins(np.repeat(theta[None], 2, axis=0))  # the table's, else the vmapped frames
    return WarmUp(calls())
