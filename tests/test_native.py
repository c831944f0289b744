"""The global search's native kernels (compiler.native) score candidates as the XLA objective does:
every standard model whose parts are native kinds, at random candidates (integers, inactive
parts, overlapping instances of a row included), on the scan's points; models with other parts
and GENFIT_NATIVE=0 stay on XLA; kernels are cached by structure on disk."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import scan_of

from genfit.compiler import native, part_table
from genfit.compiler.lower import compile_problem
from genfit.fit.objective import make_objective, native_of, sqdistances
from genfit.jaxcfg import jax, jnp
from genfit.load import load_model
from genfit.problem import ScanInfo

ROW = dict(count=[7], first=[-3.0, -1.0], last=[3.0, 1.0], radius=[0.2], base=[0.0], height=[2.0])
SCENES = {  # a scan of the model and the command line's --set values
    "stdlib:column_row": (ROW, dict(base=[0.0], height=[2.0])),
    "stdlib:stairway": (dict(origin=[0.0, 0.0, 0.0], heading=[0.5], steps=[5], rise=[0.17], going=[0.3],
                             width=[1.2]), {}),
    "stdlib:temple": (dict(center=[0.0, 0.0], heading=[0.2], length=[8.0], width=[5.0], long=[6], short=[4],
                           radius=[0.3], base=[0.5], height=[3.0], margin=[1.0, 1.0], plinth=[0.5]), {}),
    "stdlib:box": (dict(center=[0.0, 0.0, 0.0], size=[1.5, 1.0, 0.8], yaw=[0.3], pitch=[0.1], roll=[0.0]), {}),
    "stdlib:plane": (None, {}),
    "stdlib:cylinder": (None, {}),
    "stdlib:cone": (None, {}),
    "stdlib:sphere": (dict(center=[0.1, -0.2, 0.3], radius=[0.45]), {}),
    "stdlib:torus": (None, {}),
}


def _points(model, truth, n=3000):
    if truth is None:  # the model's own mid-bounds instance in a 2 m box
        pb = compile_problem(load_model(model), ScanInfo((-1, -1, -1), (1, 1, 1)))
        lo, hi = pb.spec.bounds()
        from genfit.compiler.sample import synthetic_scan
        return synthetic_scan(pb.parts((lo + hi) / 2), n, 0.01, 0.3, np.random.default_rng(2))
    return scan_of(model, truth, n, 0.01, 0.3, 2)


@pytest.mark.parametrize("model", sorted(SCENES))
def test_native_values_equal_the_xla_objective(model):
    truth, sets = SCENES[model]
    pts = _points(model, truth)
    pb = compile_problem(load_model(model), ScanInfo.of(pts), sets=sets, origin=ScanInfo.of(pts).center)
    nat = native_of(pb)
    assert nat is not None and nat.kernel() is not None, nat and nat.failed
    obj = make_objective(pb)
    rel = pts - np.asarray(pb.origin)
    P = jnp.asarray(rel)
    lo, hi = pb.spec.bounds()
    rng = np.random.default_rng(0)
    th = lo + rng.random((40, len(lo))) * (hi - lo)   # integers rounded by the model, as in the search
    if truth is not None:  # and candidates near the truth, where the points are
        th[:8] = np.clip(_theta_of(pb, {**truth, **sets}) + rng.normal(0, 0.02, (8, len(lo))), lo, hi)
    def xla(f):  # f with the objective on XLA alone
        obj.native = None
        try:
            return f()
        finally:
            obj.native = pb.native
    for sigma in (0.5, 0.02):
        got = obj.values(th, rel, sigma ** 2, 3.0, single=True)
        want = xla(lambda: np.array([obj.value(t, rel, sigma ** 2, 3.0) for t in th]))
        np.testing.assert_allclose(got, want, rtol=2e-5, atol=2e-3)
        assert np.ptp(want) > 1.0  # the candidates differ: the comparison can fail
        f64 = np.array([obj.value(t, rel, sigma ** 2, 3.0) for t in th[:8]])  # the native float64 kernel
        np.testing.assert_allclose(f64, want[:8], rtol=1e-12)
        v, g = obj.value_and_grad(th[0], rel, sigma ** 2, 3.0)               # central differences
        v0, g0 = xla(lambda: obj.value_and_grad(th[0], rel, sigma ** 2, 3.0))
        assert abs(v - v0) <= 1e-12 * abs(v0)
        np.testing.assert_allclose(g, g0, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(g0).max()))
        free = ~pb.spec.integrality() & (hi > lo)  # the polish's: the free components' differences alone
        vf, gf = obj.value_and_grad(th[0], rel, sigma ** 2, 3.0, free=free)
        assert vf == v and np.array_equal(gf[free], g[free]) and not gf[~free].any()
        # the squared distances' gradients by central differences of the native kernel, against
        # JAX's forward mode run eagerly, and that against the jitted forward mode that the
        # curvature and the standard errors sum (a stairway's were 0 for a third of the points
        # near it: see compiler.lower.min_rows)
        jvp = jax.jit(lambda q, b: jax.jvp(lambda r: pb.sqdistance(r, P), (q,), (b,))[1])
        basis = np.eye(len(lo))[free]
        for t in th[:2]:
            u0 = np.asarray(pb.sqdistance(jnp.asarray(t), P))
            G0 = np.stack([np.asarray(jax.jvp(lambda q: pb.sqdistance(q, P), (jnp.asarray(t),), (jnp.asarray(b),))[1])
                           for b in basis])
            G1 = np.stack([np.asarray(jvp(jnp.asarray(t), jnp.asarray(b))) for b in basis])
            np.testing.assert_allclose(G1, G0, rtol=1e-6, atol=1e-9 * max(1.0, np.abs(G0).max()))
            u, G = native_of(pb).sq_gradients(t, rel, basis)
            np.testing.assert_allclose(u, u0, rtol=1e-10, atol=1e-18)
            np.testing.assert_allclose(G, G0, rtol=1e-5, atol=1e-7 * max(1.0, np.abs(G0).max()))
    for t in th[:4]:  # the native distances (pool.dist_fn, the grid, the near sets)
        d2 = sqdistances(pb, t, rel)
        np.testing.assert_allclose(d2, np.asarray(pb.sqdistance(t, rel)), rtol=1e-10, atol=1e-18)


def _theta_of(pb, values: dict) -> np.ndarray:
    out = []
    for p in pb.spec.free:
        out += list(np.ravel(values[p.name]))
    return np.asarray(out, float)


def test_overlapping_and_inactive_row_instances_are_exact():
    """A row whose columns overlap (radius above half the spacing: the nearest instance alone is
    not the distance) and rows of 2 and 40 columns, against the exact minimum over all parts."""
    pts = scan_of("stdlib:column_row", ROW, 4000, 0.01, 0.3, 3)
    pb = compile_problem(load_model("stdlib:column_row"), ScanInfo.of(pts), sets=dict(base=[0.0], height=[2.0]))
    obj = make_objective(pb)
    th = np.array([[7, -3.0, -1.0, 3.0, 1.0, 0.9],      # spacing 1.05 m, radius 0.9 m: overlapping
                   [7, -3.0, -1.0, 3.0, 1.0, 0.2],      # the truth
                   [2, -3.0, -1.0, 3.0, 1.0, 0.2],      # the two end columns only
                   [40, -3.0, -1.0, 3.0, 1.0, 0.05]])   # 40 thin columns
    for sigma in (0.3, 0.02):
        got = obj.values(th, pts, sigma ** 2, 0.0, single=True)
        d2 = np.stack([np.asarray(pb.part_sqdistance(t, pts)).min(axis=0) for t in th])  # the exact minimum
        v = np.array([float(pb.violation(t)) for t in th])   # `require` spacing >= 5 radius
        want = (1 - np.exp(-d2 / sigma ** 2)).sum(axis=1) + np.where(v > 0, len(pts) * (1 + v), 0.0)
        np.testing.assert_allclose(got, want, rtol=2e-5, atol=2e-3)
    nat = native_of(pb)
    tab, _ = nat.table(th, 0.01, 0.0, float(len(pts)))
    near = np.asarray(tab)[:, 12 + 5]  # the nearest-only flag of the row's slot
    assert list(near) == [0.0, 1.0, 1.0, 1.0]


def test_models_with_other_parts_stay_on_xla(monkeypatch):
    pb = compile_problem(load_model("stdlib:ridge"), ScanInfo((-5, -5, 0), (5, 5, 3)))
    assert native_of(pb) is None
    monkeypatch.setenv("GENFIT_NATIVE", "0")
    assert part_table.build(lambda t: [], None, None, (0, 0, 0), 1) is None


def test_kernels_are_cached_by_structure(tmp_path, monkeypatch):
    monkeypatch.setenv("GENFIT_CACHE_DIR", str(tmp_path))
    pts = scan_of("stdlib:column_row", ROW, 2000, 0.01, 0.3, 4)
    pb = compile_problem(load_model("stdlib:column_row"), ScanInfo.of(pts), sets=dict(base=[0.0], height=[2.0]))
    nat = native_of(pb)
    monkeypatch.setattr(native, "_LOADED", {})
    assert nat.kernel() is not None
    files = sorted(p.name for p in (tmp_path / "native").glob("k_*.py"))
    assert len(files) == 1 and nat.source == (tmp_path / "native" / files[0]).read_text()
    # the same structure on another scan: the same source, so the same file and machine code
    pts2 = pts * 1.5 + 3.0
    pb2 = compile_problem(load_model("stdlib:column_row"), ScanInfo.of(pts2), sets=dict(base=[0.0], height=[2.0]))
    assert native_of(pb2).source == nat.source
    monkeypatch.setenv("GENFIT_NO_CACHE", "1")
    monkeypatch.setattr(native, "_LOADED", {})
    assert native._load(nat.source) is not None
    assert sorted(p.name for p in (tmp_path / "native").glob("k_*.py")) == files


@pytest.mark.parametrize("model", ["stdlib:column_row", "stdlib:stairway", "stdlib:temple", "stdlib:box", "stdlib:plane"])
def test_culled_sums_equal_the_whole_scan(model, monkeypatch):
    """The search's sums (float32, and float64 on the same subsample) visit only the cells near a
    candidate's parts (compiler.cells): they equal the kernel's sum over every point, for random candidates (fat, overlapping and
    inactive parts), candidates near the truth, and one with a non-finite parameter."""
    truth, sets = SCENES[model]
    pts = _points(model, truth, n=8000)
    pb = compile_problem(load_model(model), ScanInfo.of(pts), sets=sets, origin=ScanInfo.of(pts).center)
    nat = native_of(pb)
    rel = pts - np.asarray(pb.origin)
    lo, hi = pb.spec.bounds()
    rng = np.random.default_rng(1)
    th = lo + rng.random((41, len(lo))) * (hi - lo)
    if truth is not None:
        th[:8] = np.clip(_theta_of(pb, {**truth, **sets}) + rng.normal(0, 0.02, (8, len(lo))), lo, hi)
    th[-1, -1] = np.nan
    cells = native.Cells.of(rel, np.float32)
    assert cells.nx * cells.ny >= 100  # a grid of many cells: the culling is exercised
    for sigma in (0.3, 0.02):
        got = nat.values(th, rel, sigma ** 2)
        got64 = nat.values(th, rel, sigma ** 2, double=True)  # culled too: the search's subsample
        monkeypatch.setattr(native, "MIN_POINTS", 10 ** 9)
        want = nat.values(th, rel, sigma ** 2)
        want64 = nat.values(th, rel, sigma ** 2, double=True)
        monkeypatch.undo()
        assert np.isnan(got[-1]) == np.isnan(want[-1]) and np.isnan(got64[-1]) == np.isnan(want64[-1])
        np.testing.assert_allclose(got[:-1], want[:-1], rtol=1e-5, atol=1e-3)
        np.testing.assert_allclose(got64[:-1], want64[:-1], rtol=1e-12)
        assert np.ptp(want[:-1]) > 1.0
