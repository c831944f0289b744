"""The source of compiler.native's kernels: one numba module per part structure (the parts'
kinds, which are translational loops, which are always active), with compiler.sdf's distances
written as scalar code."""
from __future__ import annotations

from dataclasses import dataclass

from genfit.compiler.kinds import LAYOUT

VERSION = 9  # of the generated code: part of the cache key
KINDS = ("plane", "rectangle", "disc", "box", "cylinder", "cone", "sphere", "torus")


@dataclass(frozen=True)
class Slot:
    """One part's place in a candidate's row of the table."""

    kind: str
    array: bool    # a translational loop (evaluate.PartArray): nearest-instance lookup
    always: bool   # active whatever theta (no mask column is read)
    offset: int

    @property
    def width(self) -> int:
        return 9 + 3 + (6 if self.array else 0) + len(LAYOUT[self.kind]) + 1


CAPPED = ("cylinder", "cone")  # kinds whose caps are a per-candidate choice (their last parameter)


def _dist(kind: str, v: str, p: list[str], caps: str | None = None) -> list[str]:
    """Scalar code setting `{v}` to the squared distance of local point (lx, ly, lz) to a part of
    `kind` whose packed parameters are the variables p (compiler.sdf's kernels); caps: for a
    cylinder or cone, the variable that says whether its caps count (None: they do not)."""
    if kind == "plane":
        return [f"{v} = lz * lz"]
    if kind == "rectangle":
        return [f"ex = max(abs(lx) - {p[0]} * F(0.5), F(0.0))", f"ey = max(abs(ly) - {p[1]} * F(0.5), F(0.0))",
                f"{v} = ex * ex + ey * ey + lz * lz"]
    if kind == "disc":
        return ["rr = np.sqrt(max(lx * lx + ly * ly, EPS))", f"ex = max(rr - {p[0]}, F(0.0))",
                f"{v} = ex * ex + lz * lz"]
    if kind == "box":
        return [f"ex = abs(lx) - {p[0]} * F(0.5)", f"ey = abs(ly) - {p[1]} * F(0.5)",
                f"ez = abs(lz) - {p[2]} * F(0.5)",
                "mx = max(ex, F(0.0))", "my = max(ey, F(0.0))", "mz = max(ez, F(0.0))",
                "mi = min(max(ex, max(ey, ez)), F(0.0))",
                f"{v} = mx * mx + my * my + mz * mz + mi * mi"]
    if kind in CAPPED:
        r0, r1, h = (p[0], p[0], p[1]) if kind == "cylinder" else p[:3]
        code = ["rr = np.sqrt(max(lx * lx + ly * ly, EPS))"]
        if kind == "cylinder":  # the side: the segment r0 = r1 from z = 0 to h
            code += [f"ez = lz - min(max(lz, F(0.0)), {h})", f"ex = rr - {r0}", f"{v} = ex * ex + ez * ez"]
        else:
            code += [f"dr = {r1} - {r0}",
                     f"tt = min(max(((rr - {r0}) * dr + lz * {h}) * IH, F(0.0)), F(1.0))",
                     f"ex = rr - {r0} - tt * dr", f"ez = lz - tt * {h}", f"{v} = ex * ex + ez * ez"]
        if caps:
            code += [f"eb = max(rr - {r0}, F(0.0))", f"et = max(rr - {r1}, F(0.0))",
                     f"ec = min(eb * eb + lz * lz, et * et + (lz - {h}) * (lz - {h}))",
                     f"{v} = min({v}, ec) if {caps} else {v}"]
        return code
    if kind == "sphere":
        return [f"ex = np.sqrt(max(lx * lx + ly * ly + lz * lz, EPS)) - {p[0]}", f"{v} = ex * ex"]
    if kind == "torus":
        return ["rr = np.sqrt(max(lx * lx + ly * ly, EPS)) - " + p[0],
                f"ex = np.sqrt(max(rr * rr + lz * lz, EPS)) - {p[1]}", f"{v} = ex * ex"]
    raise KeyError(kind)


def _local(j: int, base: str) -> list[str]:
    """lx, ly, lz = (q - t) R for part j, with q - t given as the variables {base}x, y, z."""
    return [f"l{a} = {base}x * R{j}_0{k} + {base}y * R{j}_1{k} + {base}z * R{j}_2{k}"
            for k, a in enumerate("xyz")]


_EXP64 = """
@njit(fastmath=True, inline='always', cache=True)
def _exp(x):
    # exp(x) for x <= 0 in float64 as exp(x/64)^64, a degree-10 Taylor polynomial on [-1, 0]:
    # vectorises; relative error below 1e-15 on [-8, 0] and 2e-6 at -64, 0 below -64 (1.6e-28)
    y = max(x, F(-64.0)) * F(0.015625)
    p = F(1.0) + y * (F(1.0) + y * (F(0.5) + y * (F(1.0 / 6) + y * (F(1.0 / 24) + y * (F(1.0 / 120) + y * (
        F(1.0 / 720) + y * (F(1.0 / 5040) + y * (F(1.0 / 40320) + y * (F(1.0 / 362880) + y * F(1.0 / 3628800))))))))))
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    return p if x > F(-64.0) else F(0.0)

"""

_EXP = """
@njit(fastmath=True, inline='always', cache=True)
def _exp(x):
    # exp(x) for x <= 0 in float32 as exp(x/16)^16, a degree-6 Taylor polynomial on [-1, 0]:
    # arithmetic only, so the point loop vectorises (libm's exp does not); absolute error below
    # 1e-6 on [-16, 0], and 0 below -16 (exp(-16) = 1.1e-7)
    y = max(x, F(-16.0)) * F(0.0625)
    p = F(1.0) + y * (F(1.0) + y * (F(0.5) + y * (F(1.0 / 6) + y * (F(1.0 / 24) + y * (F(1.0 / 120) + y * F(1.0 / 720))))))
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    return p if x > F(-16.0) else F(0.0)

"""


def _pre(slots: tuple[Slot, ...]) -> tuple[list[str], list[str], list[str]]:
    """A candidate's lines before the point loop: its row of the table read into variables (R, T,
    an array's D, S, L, the parameters P, whether active A), and the NEAR and CAPS flags."""
    pre = []
    near_flags, cap_flags = [], []
    for j, s in enumerate(slots):
        o = s.offset
        pre += [f"R{j}_{a}{b} = tab[c, {o + 3 * a + b}]" for a in range(3) for b in range(3)]
        pre += [f"T{j}{a} = tab[c, {o + 9 + k}]" for k, a in enumerate("xyz")]
        o += 12
        if s.array:
            pre += [f"D{j}{a} = tab[c, {o + k}]" for k, a in enumerate("xyz")]
            pre += [f"S{j} = tab[c, {o + 3}]", f"L{j} = tab[c, {o + 4}] - F(1.0)",
                    f"DD{j} = F(1.0) / max(D{j}x * D{j}x + D{j}y * D{j}y + D{j}z * D{j}z, EPS)"]
            near_flags.append(f"tab[c, {o + 5}] > F(0.5)")
            o += 6
        ps = [f"P{j}_{k}" for k in range(len(LAYOUT[s.kind]))]
        pre += [f"{v} = tab[c, {o + k}]" for k, v in enumerate(ps)]
        o += len(ps)
        if s.kind == "cone":
            pre.append(f"IH = F(1.0) / max(({ps[1]} - {ps[0]}) * ({ps[1]} - {ps[0]}) + {ps[2]} * {ps[2]}, EPS)")
        if s.kind in CAPPED:
            pre.append(f"C{j} = {ps[-1]} > F(0.5)")
            cap_flags.append(f"C{j}")
        act = "True" if s.always else f"tab[c, {o}] > F(0.5)"
        if s.array:
            act = f"({act}) and L{j} >= S{j}"
        pre.append(f"A{j} = {act}")
    pre.append("NEAR = " + (" and ".join(f"({f})" for f in near_flags) if near_flags else "True"))
    pre.append("CAPS = " + (" or ".join(cap_flags) if cap_flags else "False"))
    return pre, near_flags, cap_flags


def source(slots: tuple[Slot, ...], double: bool, dist: bool = False) -> str:
    """The kernel's module: kernel(tab, c0, c1, px, py, pz, i0, i1, inv, out) sets out[c], for
    the candidates c0 <= c < c1 (rows of tab), to the robust sum over the points i0 <= i < i1;
    dist: instead sets out[i - i0] to point i's squared distance to candidate c0. The robust
    sums' module also has ranged(tab, c0, c1, px, py, pz, r0, r1, inv, out), which adds to out[c]
    the sums over the points of every range r0[r] <= i < r1[r] (a grid's kept cells, fit.grid).

    One fused loop over the points per candidate (every part's distance, their minimum, the robust
    term), branch-free so that it vectorises; the choices that hold for a whole candidate pick one
    of up to four versions of it outside the loop: whether every translational loop's nearest
    instance alone is its distance (else both neighbours are evaluated too), and whether any
    cylinder or cone has caps (else no cap is computed). With the branches inside the loop LLVM
    computed both sides for every point, and a buffer of distances per point cost 2x."""
    ft = "float64" if double else "float32"
    what = "squared distances" if dist else "robust sums"
    head = [f"# generated by genfit.compiler.native v{VERSION}, {what} in {ft}: {[(s.kind, s.array, s.always) for s in slots]}",
            "import math", "import numpy as np", "from numba import njit", f"F = np.{ft}",
            "EPS = F(1e-24)", "FAR = F(1e12)", "", _EXP64 if double else _EXP,
            "@njit(nogil=True, fastmath=True, cache=True, error_model='numpy')",
            "def kernel(tab, c0, c1, px, py, pz, i0, i1, inv, out):",
            # slices: a loop over range(i0, i1) did not vectorise (2.5x slower)
            "    xs = px[i0:i1]", "    ys = py[i0:i1]", "    zs = pz[i0:i1]", "    m = xs.shape[0]",
            "    for c in range(c0, c0 + 1):" if dist else "    for c in range(c0, c1):"]
    pre, near_flags, cap_flags = _pre(slots)

    def part_code(j: int, s: Slot, near: bool, caps: bool) -> list[str]:
        ps = [f"P{j}_{k}" for k in range(len(LAYOUT[s.kind]))]

        def one(shift: str) -> list[str]:
            code = [f"qx = x - T{j}x", f"qy = y - T{j}y", f"qz = z - T{j}z"]
            if s.array:
                code += [f"k = min(max(K{j}{shift}, S{j}), L{j})",
                         f"qx = qx - k * D{j}x", f"qy = qy - k * D{j}y", f"qz = qz - k * D{j}z"]
            code += _local(j, "q") + _dist(s.kind, "dj", ps, f"C{j}" if caps and s.kind in CAPPED else None)
            return code + [f"d2 = min(d2, dj if A{j} else FAR)"]
        code = []
        if s.array:
            # the nearest instance, clamped to the loop's range before its neighbours are taken
            code.append(f"K{j} = min(max(np.floor(((x - T{j}x) * D{j}x + (y - T{j}y) * D{j}y + (z - T{j}z) * D{j}z)"
                        f" * DD{j} + F(0.5)), S{j}), L{j})")
        code += one("")
        if s.array and not near:
            code += one(" - F(1.0)") + one(" + F(1.0)")
        return code

    def loop(near: bool, caps: bool) -> list[str]:
        code = ["acc = F(0.0)", "for ip in range(m):", "    x = xs[ip]", "    y = ys[ip]", "    z = zs[ip]",
                "    d2 = FAR"]
        for j, s in enumerate(slots):
            code += ["    " + ln for ln in part_code(j, s, near, caps)]
        if dist:
            return code + ["    out[ip] = d2"]
        return code + ["    acc += F(1.0) - _exp(-d2 * inv)", "out[c] = acc"]

    versions = [(n, c) for n in ((True, False) if near_flags else (True,))
                for c in ((False, True) if cap_flags else (False,))]
    body = list(pre)
    for i, (n, c) in enumerate(versions):
        cond = " and ".join(([("NEAR" if n else "not NEAR")] if near_flags else []) +
                            ([("CAPS" if c else "not CAPS")] if cap_flags else [])) or "True"
        body.append(("if " if i == 0 else "elif ") + cond + ":")
        body += ["    " + ln for ln in loop(n, c)]
    out = "\n".join(head + ["        " + ln for ln in body]) + "\n"
    return out if dist else out + _RANGED + _culled(slots, pre)


_RANGED = """

@njit(nogil=True, fastmath=True, cache=True, error_model='numpy')
def ranged(tab, c0, c1, px, py, pz, r0, r1, inv, out):
    part = np.zeros(out.shape[0], np.float64)
    for r in range(r0.shape[0]):
        kernel(tab, c0, c1, px, py, pz, r0[r], r1[r], inv, part)
        for c in range(c0, c1):
            out[c] += part[c]
"""


_EXTENT = {  # a part's local box (centre cx, cy, cz; half-widths ex, ey, ez) from its packed parameters
    "rectangle": ["cx = cy = cz = F(0.0)", "ex = abs({0}) * F(0.5)", "ey = abs({1}) * F(0.5)", "ez = F(0.0)"],
    "disc": ["cx = cy = cz = F(0.0)", "ex = ey = abs({0})", "ez = F(0.0)"],
    "box": ["cx = cy = cz = F(0.0)", "ex = abs({0}) * F(0.5)", "ey = abs({1}) * F(0.5)", "ez = abs({2}) * F(0.5)"],
    "cylinder": ["cx = cy = F(0.0)", "cz = {1} * F(0.5)", "ex = ey = abs({0})", "ez = abs({1}) * F(0.5)"],
    "cone": ["cx = cy = F(0.0)", "cz = {2} * F(0.5)", "ex = ey = max(abs({0}), abs({1}))", "ez = abs({2}) * F(0.5)"],
    "sphere": ["cx = cy = cz = F(0.0)", "ex = ey = ez = abs({0})"],
    "torus": ["cx = cy = cz = F(0.0)", "ex = ey = abs({0}) + abs({1})", "ez = abs({1})"],
}
MAX_INSTANCES = 4096  # a translational loop of more instances is not boxed one by one: its candidate is scanned whole


def _boxes(j: int, s: Slot) -> list[str]:
    """Lines marking the cells that part j's box (its surface's local box in world axes, grown by
    `cut`) covers, one box per instance of a translational loop; ALL = True where it has none (a
    plane) or its box is not finite."""
    if s.kind == "plane":
        return [f"if A{j}:", "    ALL = True"]
    ps = [f"P{j}_{k}" for k in range(len(LAYOUT[s.kind]))]
    code = [ln.format(*ps) for ln in _EXTENT[s.kind]]
    for a, w in enumerate("xyz"):  # world = T + R local: R{j}_{a}{k} maps local axis k to world axis a
        code += [f"w{w} = T{j}{w} + R{j}_{a}0 * cx + R{j}_{a}1 * cy + R{j}_{a}2 * cz",
                 f"h{w} = abs(R{j}_{a}0) * ex + abs(R{j}_{a}1) * ey + abs(R{j}_{a}2) * ez + cut"]
    code += ["u = _pick(ax0, wx, wy, wz)", "hu = _pick(ax0, hx, hy, hz)",
             "v = _pick(ax1, wx, wy, wz)", "hv = _pick(ax1, hx, hy, hz)"]
    if not s.array:
        code += ["if not ALL:", "    nhit, budget = _mark(stamp, hit, nhit, budget, c, u - hu, u + hu, v - hv, v + hv,"
                 " g0, g1, icell, nx, ny)", "    ALL = nhit < 0"]
    else:
        code += [f"du = _pick(ax0, D{j}x, D{j}y, D{j}z)", f"dv = _pick(ax1, D{j}x, D{j}y, D{j}z)",
                 f"nk = _instances(S{j}, L{j})", "ALL = ALL or nk < 0",
                 "for t in range(nk if not ALL else 0):", f"    k = min(S{j} + t, L{j})",
                 "    nhit, budget = _mark(stamp, hit, nhit, budget, c, u + k * du - hu, u + k * du + hu,"
                 " v + k * dv - hv, v + k * dv + hv, g0, g1, icell, nx, ny)",
                 "    if nhit < 0:", "        ALL = True", "        break"]
    return [f"if A{j}:"] + ["    " + ln for ln in code]


def _culled(slots: tuple[Slot, ...], pre: list[str]) -> str:
    """The module's `culled`: the robust sums of candidates c0 <= c < c1 over points sorted into a
    plane grid of cells (compiler.cells), visiting only the cells that some active part's box
    covers; a point outside them lies farther than `cut` from every part, where its term is
    exactly 1 (the caller's cut: 4 sigma in float32, 8 sigma in float64, where `_exp` is 0).
    The boxes stamp at most as many cells as the grid has (else the candidate is scanned whole);
    the stamped cells (scanned from the lowest to the highest) are runs of contiguous points,
    each summed by `kernel` (a copy of its point loops inlined here was no faster and doubled
    the module's compile time)."""
    body = pre + ["ALL = False", "nhit = 0", "budget = nc"]
    for j, s in enumerate(slots):
        body += _boxes(j, s)
    # one call site of `kernel`: numba compiles the callee into each one (two had cost ~8 s more)
    body += ["first = 0 if ALL else nc", "last = 0 if ALL else -1",
             "for r in range(0 if ALL else nhit):", "    first = min(first, hit[r])", "    last = max(last, hit[r])",
             "tot = 0.0", "seen = 0", "q = first",
             "while q <= last:",
             "    if ALL:", "        i0 = 0", "        i1 = n", "        q = last + 1",
             "    else:",  # the next run of consecutive stamped cells: contiguous points
             "        if stamp[q] != c:", "            q += 1", "            continue",
             "        a = q",
             "        while q <= last and stamp[q] == c:", "            q += 1",
             "        i0 = starts[a]", "        i1 = starts[q]",
             "    if i1 > i0:",
             "        kernel(tab, c, c + 1, px, py, pz, i0, i1, inv, part)",
             "        tot += part[c]", "        seen += i1 - i0",
             "out[c] = tot + (n - seen)"]
    return _CULLED_HEAD.replace("MAX_INSTANCES", str(MAX_INSTANCES)) + "\n".join("        " + ln for ln in body) + "\n"


_CULLED_HEAD = """

@njit(inline='always', cache=True)
def _pick(a, x, y, z):
    return x if a == 0 else (y if a == 1 else z)


@njit(cache=True)
def _instances(s, l):
    # how many boxes a translational loop's instances s, s + 1, ..., l take (the last at l), or -1
    # where that is not finite or more than MAX_INSTANCES (outside fastmath: NaN compares false)
    if not (l - s <= MAX_INSTANCES):
        return -1
    return int(np.ceil(l - s)) + 1 if l >= s else 0


@njit(cache=True)
def _mark(stamp, hit, nhit, budget, c, a0, b0, a1, b1, g0, g1, icell, nx, ny):
    # stamp the cells of [a0, b0] x [a1, b1] with c, listing the newly stamped ones in hit[nhit:];
    # returns (the new count, the budget left), or (-1, 0) where the box is not finite or the
    # boxes' cells exceed the budget (the candidate is then scanned whole)
    x0 = (a0 - g0) * icell
    x1 = (b0 - g0) * icell
    y0 = (a1 - g1) * icell
    y1 = (b1 - g1) * icell
    if not (x0 <= x1 and y0 <= y1 and x1 - x0 < 1e9 and y1 - y0 < 1e9):
        return -1, 0
    if x1 < 0.0 or y1 < 0.0 or x0 >= nx or y0 >= ny:
        return nhit, budget
    i0 = int(max(x0, 0.0))
    i1 = int(min(x1, nx - 1.0))
    j0 = int(max(y0, 0.0))
    j1 = int(min(y1, ny - 1.0))
    budget -= (i1 - i0 + 1) * (j1 - j0 + 1)
    if budget < 0:
        return -1, 0
    for jj in range(j0, j1 + 1):
        for ii in range(i0, i1 + 1):
            q = jj * nx + ii
            if stamp[q] != c:
                stamp[q] = c
                hit[nhit] = q
                nhit += 1
    return nhit, budget


@njit(nogil=True, fastmath=True, cache=True, error_model='numpy')
def culled(tab, c0, c1, px, py, pz, starts, ax0, ax1, g0, g1, icell, nx, ny, cut, inv, out):
    n = px.shape[0]
    nc = nx * ny
    stamp = np.full(nc, -1, np.int64)
    hit = np.empty(nc, np.int64)
    part = np.zeros(out.shape[0], np.float64)
    for c in range(c0, c1):
"""
