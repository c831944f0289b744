"""Checked model IR + scan + command-line settings -> FitProblem (ParamSpec and JAX closures)."""
from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np

from genfit.compiler.canonical import to_json
from genfit.compiler import frames
from genfit.compiler import bspline
from genfit.compiler.kinds import is_bspline
from genfit.compiler.evaluate import Evaluator, PartArray, PartInst, Transform
from genfit.compiler.spec import _int_ranges, build_spec
from genfit.jaxcfg import jax, jnp
from genfit.compiler.sample import sample_parts
from genfit.compiler.template import model_samples
from genfit.compiler import mesh
from genfit.compiler.sdf import area as area_of, feet as sdf_feet, has_feet, kernel, warm_kernel
from genfit.diagnostics import ModelError
from genfit.genmodel import ir
from genfit.problem import FitProblem, ScanInfo

FAR = 1e12  # squared distance of an inactive part (masked out by an integer parameter)


def compile_problem(program: ir.Program, scan: ScanInfo | None = None, sets=None, bounds=None,
                    source_ref: str = "", origin=(0.0, 0.0, 0.0)) -> FitProblem:
    """Build the FitProblem of `program` on `scan` with --set values and --bound ranges.

    Parameters, `scan` and `parts(theta)` are in the cloud's own frame; the distance closures take
    points relative to `origin` (a re-centred cloud), so georeferenced magnitudes never meet the
    kernels."""
    origin = jnp.asarray(np.asarray(origin, float))
    spec = build_spec(program, scan, dict(sets or {}), dict(bounds or {}))
    ev = Evaluator(program, scan, _int_ranges(spec))
    ev_fast = Evaluator(program, scan, _int_ranges(spec), arrays=True)
    free = spec.free

    def values(theta) -> dict:
        theta = jnp.asarray(theta, float)
        out, k = {}, 0
        for p in spec.params:
            if p.free:
                v = theta[k:k + p.size]
                k += p.size
                if p.integer:
                    v = jnp.round(v)
            else:
                v = jnp.asarray(p.fixed if p.fixed is not None else p.default, float)
            out[p.name] = v[0] if p.size == 1 else v
            if p.type == "pose":
                out[p.name] = Transform(frames.rot_vec(v[3:]), v[:3])
        return out

    resolve = _traced_once(lambda theta: ev.model_parts(values(theta)))

    def part_sq(theta, points):
        """(n_parts, n): the parts of one kind and parameter shape evaluated as one vmapped
        kernel, so a row of 40 possible columns traces one cylinder, not 40 (1.3 s -> 0.2 s of
        a fresh process's first fit)."""
        parts = resolve(theta)
        groups: dict[tuple, list[int]] = {}
        for i, q in enumerate(parts):
            groups.setdefault((q.kind, jnp.shape(q.p)), []).append(i)
        out, order = [], []
        for (kind, _), idx in groups.items():
            R = jnp.stack([parts[i].R for i in idx])
            t = jnp.stack([parts[i].t - origin for i in idx])
            p = jnp.stack([parts[i].p for i in idx])
            mask = jnp.stack([jnp.asarray(parts[i].mask) for i in idx])
            d2 = jax.vmap(lambda R, t, p, kind=kind: kernel(kind)(p, to_local(points, t, R)))(R, t, p)
            out.append(jnp.where(mask[:, None], d2, FAR))
            order += idx
        return jnp.concatenate(out)[np.argsort(order)]

    def sqdistance(theta, points):
        rows = []
        dt = points.dtype
        org = jnp.asarray(origin, dt)
        for q in ev_fast.model_parts(values(theta)):
            q = _in_dtype(q, dt)
            if isinstance(q, PartArray):
                rows.append(_array_sq(q, points, org))
                continue
            d2 = kernel(q.kind)(q.p, to_local(points, q.t - org, q.R))
            rows.append(d2 if q.mask is True else jnp.where(q.mask, d2, FAR))
        return min_rows(rows)

    def feet(theta, points):
        """The closest-point searches' results for the points, one array per part that has one
        (sdf.has_feet): (n, 2) foot parameters on a B-spline patch, (n, K) candidate triangles
        of a mesh."""
        return [sdf_feet(q.kind)(q.p, to_local(points, q.t - origin, q.R)) for q in resolve(theta)
                if has_feet(q.kind)]

    def sqdistance_warm(theta, points, uv):
        """sqdistance with the parts' closest-point searches started at uv (see feet)."""
        rows, k = [], 0
        for q in resolve(theta):
            loc = to_local(points, q.t - origin, q.R)
            if has_feet(q.kind):
                d2 = warm_kernel(q.kind)(q.p, loc, uv[k])
                k += 1
            else:
                d2 = kernel(q.kind)(q.p, loc)
            rows.append(d2 if q.mask is True else jnp.where(q.mask, d2, FAR))
        return min_rows(rows)

    def violation(theta):
        """Sum of the amounts by which `require` constraints are violated (0 when all hold)."""
        vals = values(theta)
        total = jnp.asarray(0.0)
        for r in program.main.requires:
            with ev.lock:
                a, b = ev.expr(r.left, vals), ev.expr(r.right, vals)
            gap = (b - a) if r.op in (">=", ">") else (a - b)
            total = total + jnp.maximum(gap, 0.0)
        return total

    def distance(theta, points):
        return jnp.sqrt(sqdistance(theta, points))

    def area(theta):
        """Total surface area of the active parts (m^2; planes count 0). A loop lowered to a part
        array counts one instance's area times its count: a handful of operations instead of one
        set per possible instance (on XLA CPU each small operation costs ~0.1 us)."""
        total = jnp.asarray(0.0)
        for q in ev_fast.model_parts(values(theta)):
            a = area_of(q.kind)(q.p)
            if isinstance(q, PartArray):
                a = a * jnp.maximum(q.stop - q.start, 0)
            total = total + (a if q.mask is True else jnp.where(q.mask, a, 0.0))
        return total

    def part_frames(theta):
        """(n_parts, 3) origins of the parts' frames (in the cloud's frame) and (n_parts,) activity."""
        ps = resolve(theta)
        return (jnp.stack([jnp.asarray(q.t, float) for q in ps]),
                jnp.stack([jnp.asarray(q.mask, bool) for q in ps]))

    def template(theta, n: int):
        """n surface samples at fixed surface parameters, relative to origin, and their area
        weights (see compiler.template); n is static."""
        return model_samples(resolve(theta), n, origin)

    plane_size = scan.diag if scan is not None else 2.0

    def parts(theta) -> list[dict]:
        out = []
        for q in resolve(np.asarray(theta, float)):
            if q.mask is not True and not bool(q.mask):
                continue
            R, t, p = np.asarray(q.R), np.asarray(q.t), np.asarray(q.p)
            out.append({"label": q.label, "class": q.cls, "kind": q.kind, "R": R, "t": t, "p": p,
                        "primitive": to_json(q.kind, R, t, p)})
        return out

    def sample(theta, n: int, rng):
        return sample_parts(parts(theta), n, rng, plane_size)

    @functools.cache
    def native_kernel(terms):
        """The problem's native kernels (compiler.native), or None; terms(violation, area, s2,
        rho, n): the objective's terms of theta alone (fit.objective.robust_terms)."""
        from genfit.compiler import part_table
        return part_table.build(lambda theta: ev_fast.model_parts(values(theta)), violation,
                                lambda v, theta, s2, rho, n: terms(v, area(theta), s2, rho, n), origin, spec.dim)

    @functools.cache
    def components():
        """The composed model's components (compiler.components), compiled when first asked for."""
        from genfit.compiler.components import components as of
        return of(program, spec, scan, compile_problem, source_ref, np.asarray(origin))

    mid = np.zeros(spec.dim)
    if spec.dim:
        lo, hi = spec.bounds()
        mid = (lo + hi) / 2
    at_mid = resolve(mid)
    labels = [q.label for q in at_mid]
    _check_finite_structure(labels, program)
    _check_patches(at_mid, program)
    _check_mesh_scale(at_mid, scan, program)
    return FitProblem(
        model=program.main.name, source_ref=source_ref, spec=spec, scan=scan, origin=tuple(float(v) for v in origin),
        sqdistance=jax.jit(sqdistance), distance=jax.jit(distance), parts=parts, sample=sample,
        part_sqdistance=jax.jit(part_sq), part_labels=labels, violation=jax.jit(violation),
        part_frames=jax.jit(part_frames), area=jax.jit(area), template=template,
        feet=jax.jit(feet), sqdistance_warm=sqdistance_warm, native=native_kernel,
        meta={"freeform": any(has_feet(q.kind) for q in at_mid), "doc": program.main.doc, "class": program.main.cls, "n_free": len(free), "n_requires": len(program.main.requires),
              "plane_size": plane_size, "components": components,
              "meta": {m.key: _meta_value(ev, m) for m in program.main.meta}},
    )


def _traced_once(model_parts):
    """theta -> [PartInst], as one jitted program: the evaluator walks the model's expressions once
    per process, and every kernel that needs the parts (template, feet, warm distances, part
    distances; their gradients and batches) reuses that trace instead of walking them again, and
    an eager call is one program instead of dozens of tiny ones. (A freeform fit traced the ridge's
    63 control points 18 times, ~2 s of a 12 s fit.) The parts' static fields (kind, label, class,
    an always-active mask) are recorded at that trace."""
    static: list[tuple] = []

    def arrays(theta):
        parts = model_parts(theta)
        static[:] = [(q.kind, q.label, q.cls, q.mask is True) for q in parts]
        return [(jnp.asarray(q.R, float), jnp.asarray(q.t, float), jnp.asarray(q.p, float),
                 jnp.asarray(True if q.mask is True else q.mask)) for q in parts]
    jitted = jax.jit(arrays)

    def resolve(theta) -> list[PartInst]:
        out = jitted(jnp.asarray(theta, float))
        return [PartInst(kind, R, t, p, True if always else mask, label, cls)
                for (kind, label, cls, always), (R, t, p, mask) in zip(static, out)]
    return resolve


def _in_dtype(q, dt):
    """The part's arrays in the points' precision (float32 for the global search's candidates)."""
    if dt == jnp.float64:
        return q
    f = {k: jnp.asarray(getattr(q, k), dt) for k in ("R", "t", "p", "t0", "dt", "start", "stop") if hasattr(q, k)}
    return replace(q, **f)


def to_local(points, t, R):
    """(points - t) @ R written out per component: element-wise, so XLA fuses it with the kernel.
    As an (n, 3) x (3, 3) dot on CPU it cost ~20 ms per million points, 7x the cylinder kernel."""
    d = points - t
    return jnp.stack([d[:, 0] * R[0, k] + d[:, 1] * R[1, k] + d[:, 2] * R[2, k] for k in range(3)], axis=1)


def _array_sq(q: PartArray, points, origin):
    """Nearest-instance lookup: project each point on the row, evaluate that instance and its
    two neighbours. Exact while an instance's extent along the row stays below one spacing.
    (The nearest instance alone is exact for surfaces of revolution whose axis is perpendicular
    to the row and whose radius is at most half the spacing; a per-candidate `lax.cond` choosing
    it was tried: DE generations 1.3x faster, but the conditional programs traced and compiled
    slower and the fits gained nothing.)"""
    dt2 = jnp.maximum(jnp.dot(q.dt, q.dt), 1e-24)
    last = q.stop - 1
    t0 = q.t0 - origin
    d = points - t0
    k = jnp.clip(jnp.round((d[:, 0] * q.dt[0] + d[:, 1] * q.dt[1] + d[:, 2] * q.dt[2]) / dt2), q.start, last)
    best = None
    for w in (-1.0, 0.0, 1.0):
        j = jnp.clip(k + w, q.start, last)
        loc = to_local(points, t0 + j[:, None] * q.dt, q.R)
        d2 = kernel(q.kind)(q.p, loc)
        best = d2 if best is None else jnp.minimum(best, d2)
    valid = q.stop > q.start
    if q.mask is not True:
        valid = jnp.logical_and(valid, q.mask)
    return jnp.where(valid, best, FAR)


def _meta_value(ev: Evaluator, m: ir.Meta):
    v = ev.expr(m.value, {})
    if isinstance(v, str):
        return v
    try:
        f = float(v)
        return f if math.isfinite(f) else None
    except Exception:
        return None


def _check_patches(parts: list[PartInst], program: ir.Program) -> None:
    """A B-spline net without area (all control points on one line or point) or with NaN, at the
    middle of the bounds, is a modelling error, not something a fit could repair."""
    for q in parts:
        if not is_bspline(q.kind):
            continue
        p = np.asarray(q.p, float)
        if not np.isfinite(p).all():
            raise ModelError(f"B-spline patch '{q.label}' has non-finite control points at the middle of the "
                             "bounds", program.main.span)
        net = p.reshape(-1, 3)
        size = float(np.ptp(net, axis=0).max()) if len(net) else 0.0
        if not size > 0 or bspline.area_np(q.kind, p) <= 1e-9 * size * size:
            raise ModelError(f"B-spline patch '{q.label}' is degenerate at the middle of the bounds: its control "
                             "net spans no area (its points lie on one line or one point)", program.main.span,
                             hint="check the net's expressions; every row needs points apart from the others")


def _check_mesh_scale(parts: list[PartInst], scan: ScanInfo | None, program: ir.Program) -> None:
    """A rigid mesh far larger or smaller than the scan is a unit mistake (an STL in mm read as
    m, or the reverse): say so instead of searching for it."""
    if scan is None or not scan.diag > 0:
        return
    for q in parts:
        if mesh.is_mesh(q.kind):
            md = mesh.get(q.kind)
            ratio = md.diag / scan.diag
            if ratio > 20 or ratio < 1e-3:
                raise ModelError(
                    f"the mesh {md.path} is {md.diag:.4g} m across at unit {md.unit:g} m, the scan "
                    f"{scan.diag:.4g} m: {ratio:.3g} times its size", None, file=program.file,
                    hint="set the mesh's unit (mesh(file: ..., unit: 1 mm), or --mesh-unit for a mesh file "
                         "given as the model)")


def _check_finite_structure(labels: list[str], program: ir.Program) -> None:
    if not labels:
        raise ModelError(f"model '{program.main.name}' has no parts within its parameter bounds",
                         program.main.span)


def min_rows(rows: list):
    """The elementwise minimum of the parts' squared-distance rows, as a pairwise jnp.minimum
    fold. Not jnp.min over the stacked rows: that reduction's forward-mode tangent passes on the
    tangent of the rows *equal* to its result, and under jit XLA recomputes the fused rows with
    other rounding, so for ~30% of the points near a stairway no row matched and the tangent was
    0 (the Gauss-Newton curvature and the standard errors sum these tangents: its origin, heading
    and going errors came out 10-30x too large; tests/test_native.py compares jit and eager)."""
    best = rows[0]
    for r in rows[1:]:
        best = jnp.minimum(best, r)
    return best
