"""The threads that score a native call's shares: the candidates of a generation (or the points
of a distance pass) cut into shares that this thread and the pool's take as each comes free."""
from __future__ import annotations

import functools
import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

THREADS = max(1, min(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1, 8))
_POOL: list = []  # the threads that score the other shares of a generation (the caller scores the first)


def _pool() -> ThreadPoolExecutor:
    if not _POOL:
        _POOL.append(ThreadPoolExecutor(THREADS - 1, thread_name_prefix="genfit-native"))
    return _POOL[0]


PIECES = 4  # shares per thread of a call's candidates (or of a distance pass's points), taken as threads come free


@functools.lru_cache(maxsize=1024)
def split(n: int, pieces: int | None = None) -> tuple[tuple[int, int], ...]:
    """range(n) cut into `pieces` (default THREADS * PIECES, at most n) contiguous shares (a, b).
    A robust sum split over shares of the points is summed share by share, so those stay one
    per thread: in float32 another grouping moves the sum by ~1e-6 of itself. Remembered: a
    search asks again for the same few sizes (its population's) ~1,800 times, 0.1 ms each."""
    k = max(1, min(n, THREADS * PIECES if pieces is None else pieces))
    cuts = np.linspace(0, n, k + 1).astype(int)
    return tuple((int(a), int(b)) for a, b in zip(cuts[:-1], cuts[1:]))


def run_shares(kern, tab, pts, inv, jobs) -> None:
    """kern over jobs (c0, c1, i0, i1, out), taken in turn by this thread and the pool's as each
    comes free: with one fixed share per thread, a generation waited for the slower one (the
    other core busy with the warm-up's compiles or XLA's threads), 2.9 s of the 2M temple's
    9 s of search kernels."""
    if len(jobs) == 1:
        c0, c1, i0, i1, o = jobs[0]
        kern(tab, c0, c1, *pts, i0, i1, inv, o)
        return
    it, lock = iter(jobs), threading.Lock()

    def drain():
        while True:
            with lock:
                job = next(it, None)
            if job is None:
                return
            c0, c1, i0, i1, o = job
            kern(tab, c0, c1, *pts, i0, i1, inv, o)
    rest = [_pool().submit(drain) for _ in range(THREADS - 1)]
    drain()
    for f in rest:
        f.result()
