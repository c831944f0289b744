"""Native kernels: the objective's sums over points (the global search's generations in float32,
the polish's values and central-difference gradients in float64) and the points' distances, as
numba functions generated per part structure (compiler.kernelgen) and cached on disk.

A DE generation scores ~100 candidates on the search's subsample. On XLA CPU that is a loop of
vmapped chunks (fit.objective.chunked_map) whose every operation materialises an array; here one
loop per candidate runs over the points with every part's distance, the minimum and the robust
sum fused in registers. The parts' frames and parameters come from the compiler's own evaluation
(compiler.part_table: a small table, one row per candidate, the JAX row written out as numba
code by compiler.scalarize), so the model language is not re-implemented: only the primitives'
distances are (compiler.sdf's, as scalar code).

The source goes to $GENFIT_CACHE_DIR/native (default ~/.cache/genfit/native) under a hash of
itself (the structure and the generator's version), and numba caches its machine code beside
it: a structure compiles once (1-5 s) and loads in ~0.1 s after numba's import in a new process.
GENFIT_NO_CACHE=1 (`--no-cache`) compiles in a temporary folder; GENFIT_NATIVE=0 keeps every
evaluation on XLA. Models with parts kernelgen does not know (B-spline patches, meshes) stay on
XLA.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

from genfit.cache import cache_dir
from genfit.compiler import scalarize
from genfit.compiler.cells import MIN_POINTS, Cells
from genfit.compiler.kernelgen import Slot, source
from genfit.compiler.shares import THREADS, run_shares, split

CUT_SIGMAS = {False: 4.001, True: 8.001}  # the culled sums' distance: beyond it (float32: 4 sigma,
                                          # float64: 8) a point's term is exactly 1
BATCH = 128  # rows of the part table per call of its jitted program (one shape: one trace per problem)


def enabled() -> bool:
    return os.environ.get("GENFIT_NATIVE", "1") not in ("0", "false", "no")


def scalar_enabled() -> bool:
    """GENFIT_NATIVE_TABLE=0 keeps the part table on XLA (for comparisons)."""
    return os.environ.get("GENFIT_NATIVE_TABLE", "1") not in ("0", "false", "no")


class Native:
    """The robust objective's sums (values, value_and_grad) and the points' distances
    (sqdistances) for one problem.

    table: thetas (S, dim), s2, rho, n -> (S, L + 2): the part table, each row's `require`
    violation, the objective's terms of theta alone (fit.objective.robust_terms)."""

    def __init__(self, slots: tuple[Slot, ...], table, one=None, dim: int = 0):
        self.slots, self._table = slots, table
        self._one, self._dim = one, dim  # a candidate's row of the table (traceable), for compiler.scalarize
        self._scalar = None              # (numba table, its consts), or False: the JAX table's
        self._scalar_lock = threading.Lock()
        self.table_failed: str | None = None  # why the numba table could not be built
        self._kernels: dict[tuple, object] = {}
        self.failed: str | None = None  # why a kernel could not be built (the fit stays on XLA)
        self._lock = threading.Lock()
        self._pts: dict[bool, tuple] = {}
        self._cell_sets: dict[bool, tuple] = {False: (None, None), True: (None, None)}

    @property
    def source(self) -> str:
        """The search's kernel source (float32 sums)."""
        return source(self.slots, False)

    def kernel(self, double: bool = False, dist: bool = False):
        """The compiled kernel (float64 or float32; robust sums or, dist, squared distances), or
        None where numba failed on its source."""
        key = (double, dist)
        with self._lock:
            if key not in self._kernels and self.failed is None:
                try:
                    self._kernels[key] = _load(source(self.slots, double, dist))
                except Exception as e:  # noqa: BLE001  a kernel that cannot build must not stop a fit
                    self.failed = f"{type(e).__name__}: {e}"
            mod = self._kernels.get(key)
            return None if mod is None else mod.kernel

    def _ranged(self, double: bool):
        """The robust sums over ranges of points (kernelgen's `ranged`), or None."""
        return None if self.kernel(double) is None else self._kernels[(double, False)].ranged

    def _culled(self, double: bool):
        """The robust sums over the cells the parts' boxes cover (kernelgen's `culled`), or None."""
        return None if self.kernel(double) is None else self._kernels[(double, False)].culled

    def scalar_table(self):
        """(numba table, consts): the table written out as scalar code (compiler.scalarize) and
        compiled (cached on disk like the kernels), or None where it cannot be (then the JAX
        table serves: always the same one for a problem, so a seed gives one result)."""
        with self._scalar_lock:
            if self._scalar is None:
                self._scalar = False
                if self._one is not None and scalar_enabled():
                    try:
                        src, consts = scalarize.source(self._one, self._dim, ("s2", "rho", "n"))
                        fn = _load(src).table
                        fn(np.zeros((1, self._dim)), 1.0, 0.0, 1.0, consts, np.zeros((1, self.width + 2)))
                        self._scalar = (fn, consts)
                    except Exception as e:  # noqa: BLE001  Unsupported, or numba failed: the JAX table
                        self.table_failed = f"{type(e).__name__}: {e}"
            return self._scalar or None

    @property
    def width(self) -> int:
        """Columns of the part table."""
        return self.slots[-1].offset + self.slots[-1].width

    def table(self, thetas, s2, rho, n) -> tuple[np.ndarray, np.ndarray]:
        """(part table (S, L), terms of theta alone (S,)) for the rows of thetas: the numba
        table's (scalar_table) where there is one, ~20x faster than the JAX program's (a
        column row's 96 candidates: 4 against 65-100 us, and ~1 ms while the search's threads
        run beside it); else the JAX program's, in batches of one size, BATCH (the last padded
        with its first row): the polish, the moves and
        the search ask for 1, 2, 5, 13, 96 ... candidates, and each new batch size cost a trace,
        a lowering and a compile (0.2-0.35 s each, ~1.5 s of a fresh process's fit when sizes
        were rounded to powers of two). A batch costs ~0.14 ms here (64 rows 0.135 ms, 128 rows
        0.14-0.24 ms): one call for a search's generation of up to 128 candidates (a row's 90,
        a flight's 120), where batches of 64 took two, and the table and the terms come back as
        one array (a conversion from JAX each, ~30 us)."""
        out = self._rows(thetas, s2, rho, n)
        return out[:, :self.width], out[:, -1]

    def violations(self, thetas) -> np.ndarray:
        """(S,) the `require` violations of the rows of thetas (0 where every constraint holds),
        the table's column beside the terms: the search's feasibility test without a JAX
        program of its own (its vmapped trace took ~0.4 s of every fresh process)."""
        return self._rows(np.atleast_2d(np.asarray(thetas, float)), 1.0, 0.0, 1.0)[:, self.width]

    def _rows(self, thetas, s2, rho, n) -> np.ndarray:
        """(S, L + 2): each candidate's row of the table, its violation, its terms."""
        sc = self.scalar_table()
        if sc is not None:
            th = np.ascontiguousarray(thetas, np.float64)
            out = np.empty((len(th), self.width + 2))
            sc[0](th, float(s2), float(rho), float(n), sc[1], out)
            return out
        S = len(thetas)
        m = BATCH * max(1, -(-S // BATCH))
        if m > S:
            thetas = np.concatenate([thetas, np.repeat(thetas[:1], m - S, axis=0)])
        out = [np.asarray(self._table(thetas[i:i + BATCH], float(s2), float(rho), float(n)))
               for i in range(0, m, BATCH)]
        out = out[0] if len(out) == 1 else np.concatenate(out)
        return out[:S]

    def preload(self) -> threading.Thread:
        """Load (or compile) the fit's kernels in a thread, while the cloud's noise is measured:
        numba's import and the cached machine code take ~0.8 s of a fresh process. The calls
        that need a kernel wait for it. Not a daemon: interpreter exit waits for a compile."""
        def load():
            self.scalar_table()
            for double, dist in ((False, False), (True, False), (True, True)):
                kern = self.kernel(double, dist)
                if kern is not None:  # numba loads the machine code at a signature's first call
                    self._first_calls(double, dist)
        t = threading.Thread(target=load, name="genfit-native-load")
        t.start()
        return t

    def _first_calls(self, double: bool, dist: bool) -> None:
        """Call the kernel (and `ranged`) once on no candidates and no points with the argument
        types the fit passes: numba loads a cached signature's machine code on its first call,
        ~0.65 s each of a fresh process's first search when that came there."""
        ft = np.float64 if double else np.float32
        width = self.width
        tab, pts, out = np.zeros((1, width), ft), np.zeros(1, ft), np.zeros(1)
        if dist:
            self.kernel(True, True)(tab, 0, 1, pts, pts, pts, 0, 0, 1.0, out)
            return
        self.kernel(double)(tab, 0, 0, pts, pts, pts, 0, 0, ft(1.0), out)
        none = np.zeros(0, np.int64)
        self._ranged(double)(tab, 0, 0, pts, pts, pts, none, none, ft(1.0), out)
        Cells.of(np.zeros((1, 3)), ft).bind(self._culled(double), 1.0)(tab, 0, 0, pts, pts, pts, 0, 0, ft(1.0), out)

    def sqdistances(self, theta, points, table=None) -> np.ndarray | None:
        """(n,) squared distances of the points to the model at theta (float64), or None where
        the kernel is not available. table: theta's `table` where the caller has it."""
        kern = self.kernel(True, True)
        if kern is None:
            return None
        n = len(points)
        out = np.empty(n)
        if n == 0:
            return out
        tab, _ = self.table(np.asarray(theta, float)[None], 1.0, 0.0, n) if table is None else table
        tab = np.ascontiguousarray(np.asarray(tab, np.float64))
        shares = split(n) if THREADS > 1 and n >= 8192 * THREADS else [(0, n)]
        run_shares(kern, tab, self._soa(points, True), 1.0, [(0, 1, a, b, out[a:b]) for a, b in shares])
        return out

    def _soa(self, points, double: bool):
        """The points as x, y, z columns, converted once per point set (the search's subsample
        is scored ~300 times)."""
        ref, soa = self._pts.get(double, (None, None))
        if ref is not points:
            p = np.asarray(points, np.float64 if double else np.float32)
            soa = tuple(np.ascontiguousarray(p[:, k]) for k in range(3))
            self._pts[double] = (points, soa)
        return soa

    def _cells(self, points, double: bool) -> Cells:
        """The points sorted into cells (in the kernel's float type), once per point set."""
        ref, cells = self._cell_sets[double]
        if ref is not points:
            cells = Cells.of(points, np.float64 if double else np.float32)
            self._cell_sets[double] = (points, cells)
        return cells

    def values(self, thetas, points, s2, rho=0.0, double: bool = False) -> np.ndarray | None:
        """The objective of each row of thetas, or None where the kernel is not available.
        double: in float64 (the polish), else float32 (the search). The search's subsample (the
        float32 calls' points, and float64 calls on the same points) is scored culled: each
        candidate only on the cells near its parts (compiler.cells)."""
        thetas = np.asarray(thetas, float)
        kern = self.kernel(double)
        if kern is None:
            return None
        if len(thetas) == 0:
            return np.zeros(0)
        ft = np.float64 if double else np.float32
        tab, extra = self.table(thetas, s2, rho, len(points))
        tab = np.ascontiguousarray(np.asarray(tab, ft))
        inv, S, n = ft(1.0 / float(s2)), len(thetas), len(points)
        if n >= MIN_POINTS and (S >= 2 * THREADS or n < 8192 * THREADS) and \
                (not double or self._cell_sets[False][0] is points):
            # the search's generations, and in float64 the moves and harmonic polishes on the same
            # subsample: each candidate visits the cells near its parts (compiler.cells); beyond the
            # cut the kernel's _exp is 0, so a point left out counts exactly 1
            cells = self._cells(points, double)
            kern = cells.bind(self._culled(double), CUT_SIGMAS[double] * float(np.sqrt(s2)))
            out = np.zeros(S)
            shares = split(S) if THREADS > 1 else [(0, S)]
            run_shares(kern, tab, cells.soa, inv, [(a, b, 0, n, out) for a, b in shares])
            return out + np.asarray(extra, float)
        if THREADS > 1 and S >= 2 * THREADS:  # contiguous shares of the candidates, the first scored here
            out = np.zeros((1, S))
            jobs = [(a, b, 0, n, out[0]) for a, b in split(S)]
        elif THREADS > 1 and n >= 8192 * THREADS:  # a few candidates on many points: one share of the points
            out = np.zeros((THREADS, S))                # per thread (each summed apart: see split)
            jobs = [(0, S, a, b, out[t]) for t, (a, b) in enumerate(split(n, THREADS))]
        else:
            out = np.zeros((1, S))
            jobs = [(0, S, 0, n, out[0])]
        run_shares(kern, tab, self._soa(points, double), inv, jobs)
        return out.sum(axis=0) + np.asarray(extra, float)

    def ranged_values(self, thetas, soa, r0, r1, s2, rho, n: int, double: bool = True,
                      table=None) -> np.ndarray | None:
        """The robust sums of each row of thetas over the points r0[r] <= i < r1[r] of `soa` (x,
        y, z: contiguous arrays of the kernel's float type, fit.grid's cell-sorted points), plus
        the terms of theta alone for a cloud of n points; None where the kernel is not
        available. Far fewer points than a full scan and none gathered: the caller counts the
        points outside the ranges. table: the thetas' `table(thetas, s2, rho, n)` where the
        caller has it."""
        thetas = np.asarray(thetas, float)
        kern = self._ranged(double)
        if kern is None:
            return None
        ft = np.float64 if double else np.float32
        tab, extra = self.table(thetas, s2, rho, n) if table is None else table
        tab = np.ascontiguousarray(np.asarray(tab, ft))
        inv, S = ft(1.0 / float(s2)), len(thetas)
        r0, r1 = np.asarray(r0, np.int64), np.asarray(r1, np.int64)
        if THREADS > 1 and S >= 2 * THREADS:  # shares of the candidates
            out = np.zeros((1, S))
            jobs = [(a, b, r0, r1, out[0]) for a, b in split(S)]
        else:  # shares of the ranges, of about as many points each
            out = np.zeros((THREADS, S))
            acc = np.cumsum(r1 - r0)
            cuts = np.searchsorted(acc, np.linspace(0, acc[-1] if len(acc) else 0, THREADS + 1)[1:-1])
            cuts = np.r_[0, cuts, len(r0)]
            jobs = [(0, S, r0[a:b], r1[a:b], out[t]) for t, (a, b) in enumerate(zip(cuts[:-1], cuts[1:]))]
        run_shares(kern, tab, soa, inv, jobs)
        return out.sum(axis=0) + np.asarray(extra, float)

    def sq_gradients(self, theta, points, basis, h: float = 1e-6):
        """(u (n,), G (k, n)): the points' squared distances to the model at theta and their
        derivatives along the k rows of `basis`, by central differences of step h (m, rad; u is
        smooth where the points are): one table for the 2 k + 1 candidates and 2 k + 1 passes
        of the distance kernel. They agree with JAX's eager forward mode to 1e-9 for every
        standard model (tests/test_native.py): the Gauss-Newton curvature (fit.objective) and
        the standard errors (fit.uncertainty) sum them. None where the kernel is not available."""
        theta, basis = np.asarray(theta, float), np.atleast_2d(np.asarray(basis, float))
        k, n = len(basis), len(points)
        if self.kernel(True, True) is None:
            return None
        if n == 0:
            return np.zeros(0), np.zeros((k, 0))
        rows = np.vstack([theta[None], theta + h * basis, theta - h * basis])
        tab, extra = self.table(rows, 1.0, 0.0, n)
        D = np.empty((2 * k + 1, n))
        for c in range(2 * k + 1):
            D[c] = self.sqdistances(rows[c], points, (tab[c:c + 1], extra[c:c + 1]))
        return D[0], (D[1:k + 1] - D[k + 1:]) / (2 * h)

    def value_and_grad(self, theta, points, s2, rho=0.0, h: float = 1e-6, free=None):
        """(F, dF/dtheta) in float64, the gradient by central differences of step h (m, rad): one
        call for the 2 k + 1 candidates, k the components in `free` (a (dim,) mask; None: all),
        the others' derivatives 0 (the polish's integers and pinned ranges: 13 -> 11 candidates
        for a column row). (The objective is smooth on the scale of sigma, >= 1 mm here: the
        differences' error is ~1e-9 of the gradient at the noise level.) None where the kernel
        is not available."""
        theta = np.asarray(theta, float)
        idx = np.arange(len(theta)) if free is None else np.flatnonzero(free)
        e = np.eye(len(theta))[idx] * h
        v = self.values(np.vstack([theta[None], theta + e, theta - e]), points, s2, rho, double=True)
        if v is None:
            return None
        k, g = len(idx), np.zeros(len(theta))
        g[idx] = (v[1:k + 1] - v[k + 1:]) / (2 * h)
        return float(v[0]), g


_LOADED: dict[str, object] = {}


def _load(src: str):
    """The module of a generated source, its kernels compiled: imported from the cache folder
    (numba's own cache of its machine code lies in __pycache__ beside it)."""
    key = hashlib.sha256(src.encode()).hexdigest()[:20]
    if key in _LOADED:
        return _LOADED[key]
    d = cache_dir("native")
    if d is None:
        d = Path(tempfile.mkdtemp(prefix="genfit-native-"))
        src = src.replace("cache=True", "cache=False")
    path = d / f"k_{key}.py"
    if not path.exists() or path.read_text() != src:
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(src)
        os.replace(tmp, path)  # atomic: another process may be importing it
    spec = importlib.util.spec_from_file_location(f"genfit_native_{key}", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # numba's cache resolves the function's module by name
    spec.loader.exec_module(mod)
    _LOADED[key] = mod
    return mod
