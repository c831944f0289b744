"""The part table written out as scalar numba code (compiler.scalarize) equals the JAX program's:
every standard model with native kinds, at random candidates, at its bounds' corners and where a
row has one column (0 / 0 inside the evaluator); the primitives one by one; the source does not
depend on the cloud's origin or the fixed values (one compile per structure); what it cannot
write out stays on XLA."""
from __future__ import annotations

import numpy as np
import pytest
from test_native import SCENES, _points

from genfit.compiler import native, scalarize
from genfit.compiler.lower import compile_problem
from genfit.fit.objective import native_of
from genfit.jaxcfg import jax, jnp
from genfit.load import load_model
from genfit.problem import ScanInfo


def _jax_table(nat, th, s2, rho, n):
    out = np.asarray(nat._table(np.asarray(th, float), s2, rho, n))
    return out[:, :nat.width], out[:, -1]


def _same(a, b):
    assert np.array_equal(np.isnan(a), np.isnan(b))
    ok = ~np.isnan(a)
    scale = max(1.0, float(np.max(np.abs(b[ok]), initial=0.0)))
    np.testing.assert_allclose(a[ok], b[ok], rtol=1e-12, atol=1e-13 * scale)


@pytest.mark.parametrize("model", sorted(SCENES))
def test_scalar_table_equals_the_jax_table(model):
    truth, sets = SCENES[model]
    pts = _points(model, truth, 500)
    pb = compile_problem(load_model(model), ScanInfo.of(pts), sets=sets, origin=ScanInfo.of(pts).center)
    nat = native_of(pb)
    assert nat.scalar_table() is not None, nat.table_failed
    lo, hi = pb.spec.bounds()
    integ = pb.spec.integrality()
    rng = np.random.default_rng(3)
    th = lo + rng.random((60, len(lo))) * (hi - lo)
    th[:, integ] = np.round(th[:, integ])
    corners = np.where(rng.random((8, len(lo))) < 0.5, lo, hi)  # every parameter at a bound
    th = np.vstack([th, corners, lo[None], hi[None]])
    if integ.any():  # a single instance: spacing 0 / 0 in a row's frame
        one = th[:4].copy()
        one[:, integ] = lo[integ]
        th = np.vstack([th, one])
    tab, extra = nat.table(th, 0.02 ** 2, 3.0, 10000)
    ref_tab, ref_extra = _jax_table(nat, th, 0.02 ** 2, 3.0, 10000.0)
    assert tab.shape == ref_tab.shape
    _same(tab, ref_tab)
    _same(extra, ref_extra)
    if pb.meta["n_requires"]:  # the search's feasibility test reads the table's violation column
        viol = nat.violations(th)
        _same(viol, np.asarray(jax.vmap(pb.violation)(th)))
        assert ((viol <= 0) == (np.asarray(jax.vmap(pb.violation)(th)) <= 0)).all() and (viol > 0).any()


def _compiled(fn, dim, scalars=("s",)):
    src, consts = scalarize.source(fn, dim, scalars)
    return native._load(src).table, consts


def test_primitives_written_out_as_xla_computes_them():
    def fn(x, s):
        R = jnp.array([[jnp.cos(x[0]), -jnp.sin(x[0]), 0.0], [jnp.sin(x[0]), jnp.cos(x[0]), 0.0], [0.0, 0.0, 1.0]])
        M = R @ R.T @ jnp.diag(x[:3])                       # dot_general, transpose, iota/eq
        v = jnp.einsum("ij,j->i", M, x[1:4])
        k = x[4].astype(jnp.int64)                          # float -> int: toward zero
        q = jnp.stack([(k // 3).astype(float), (k % 3).astype(float),  # int division, remainder
                       jax.lax.div(k, jnp.int64(-3)).astype(float), jax.lax.rem(k, jnp.int64(-3)).astype(float)])
        c = jax.lax.cond(x[5] > 0, lambda a: a * 2.0, lambda a: a - 1.0, x[:2])
        sel = jax.lax.select_n(jnp.clip(k, 0, 2), x[0], x[1], x[2])
        r = jnp.stack([jnp.round(x[4]), jax.lax.round(x[4], jax.lax.RoundingMethod.AWAY_FROM_ZERO),
                       jnp.floor(x[4]), jnp.ceil(x[4]), jnp.clip(x[3], -0.5, 0.5), jnp.abs(x[2]) ** 3,
                       x[1] ** -2, jnp.arctan2(x[1], x[2]), jnp.sqrt(jnp.abs(x[3])), jnp.exp(-x[0] ** 2),
                       jnp.log1p(jnp.abs(x[1])), jnp.tanh(x[2]), jnp.max(x[:3]), jnp.min(x[:3]), jnp.prod(x[:3]),
                       jnp.where(jnp.all(x[:2] > 0), 1.0, 0.0), jnp.where(jnp.any(x[:2] > 0), s, -s),
                       jnp.sign(x[3]), sel, jnp.maximum(x[0], jnp.where(x[5] > 2, jnp.nan, x[1]))])
        return jnp.concatenate([M.ravel(), v, q, c, r, jnp.flip(x[:3])])
    dim = 6
    tab, consts = _compiled(fn, dim)
    rng = np.random.default_rng(0)
    th = rng.normal(0, 2, (200, dim))
    th[:20, 4] = np.array([-2.5, -1.5, -0.5, 0.5, 1.5, 2.5, 3.5, -3.5, 0.49999999999999994, -7, 7, 0, -0.0,
                           2.4999999999999996, 1e6 + 0.5, -1e6 - 0.5, 5, -5, 8, -8])
    th[:5, 5] = 3.0  # NaN through max
    ref = np.asarray(jax.jit(jax.vmap(lambda t: fn(t, 0.7)))(th))
    out = np.empty_like(ref)
    tab(th, 0.7, consts, out)
    _same(out, ref)


def test_unsupported_primitives_are_named():
    with pytest.raises(scalarize.Unsupported, match="while"):
        scalarize.source(lambda x, s: jnp.stack([jax.lax.while_loop(lambda v: v < s, lambda v: v * 2, x[0])]), 1, ("s",))
    with pytest.raises(scalarize.Unsupported, match="sort"):
        scalarize.source(lambda x, s: jnp.sort(x), 3, ("s",))
    with pytest.raises(scalarize.Unsupported, match="dtype float32"):
        scalarize.source(lambda x, s: x.astype(jnp.float32).astype(float), 3, ("s",))


def test_source_depends_on_the_structure_alone():
    """The cloud's origin and the fixed values are consts, not source: a new scan or --set value
    reuses the compiled table (a value equal to another constant of the model shares its
    local, and so makes another source)."""
    prog = load_model("stdlib:column_row")
    srcs, consts = [], []
    for origin, base in (((0.0, 0.0, 0.0), 1.5), ((12.5, -3.0, 1.0), 2.5)):
        pb = compile_problem(prog, ScanInfo((-15, -10, 0), (15, 10, 10)), sets={"base": [base], "height": [8.0]},
                             origin=origin)
        nat = native_of(pb)
        s, c = scalarize.source(nat._one, pb.spec.dim, ("s2", "rho", "n"))
        srcs.append(s)
        consts.append(c)
    assert srcs[0] == srcs[1]
    assert not np.array_equal(consts[0], consts[1])


def test_a_table_that_cannot_be_written_out_stays_on_xla(monkeypatch):
    def refuse(*a, **k):
        raise scalarize.Unsupported("primitive while")
    monkeypatch.setattr(scalarize, "source", refuse)
    pts = _points("stdlib:sphere", SCENES["stdlib:sphere"][0], 300)
    pb = compile_problem(load_model("stdlib:sphere"), ScanInfo.of(pts), origin=ScanInfo.of(pts).center)
    nat = native_of(pb)
    nat = native.Native(nat.slots, nat._table, nat._one, nat._dim)  # a fresh one: native_of's is cached
    th = np.array([[0.1, -0.2, 0.3, 0.45]])
    tab, extra = nat.table(th, 1e-4, 0.0, 100)
    assert nat.scalar_table() is None and "primitive while" in nat.table_failed
    ref_tab, ref_extra = _jax_table(nat, th, 1e-4, 0.0, 100.0)
    np.testing.assert_array_equal(tab, ref_tab)
    np.testing.assert_array_equal(extra, ref_extra)


def test_a_remainder_alone_brings_the_division_it_calls():
    from genfit.compiler.scalar_code import helpers_for
    names = [h.split("def ")[1].split("(")[0] for h in helpers_for("v1 = _irem(t0, k2)")]
    assert names == ["_idiv", "_irem"]
    tab, consts = _compiled(lambda x, s: jnp.stack([jax.lax.rem(x[0].astype(jnp.int64), jnp.int64(-3)).astype(float)]),
                            1)
    out = np.empty((3, 1))
    tab(np.array([[7.0], [-7.0], [2.0]]), 0.0, consts, out)
    assert out[:, 0].tolist() == [1.0, -1.0, 2.0]


def test_constant_frames_are_numpys_and_match_the_traced_ones():
    """compiler.frames computes the frame of a constant axis (the evaluator's +z) in numpy, and it
    is the frame JAX traces for the same axis as a variable."""
    import jax
    from genfit.compiler import frames
    rng = np.random.default_rng(3)
    for z in [np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), np.array([0.95, 0.1, 0.2]), rng.normal(size=3)]:
        x = rng.normal(size=3)
        const_z, const_zx = frames.frame_from_z(z), frames.frame_zx(z, x)
        assert isinstance(const_z, np.ndarray) and isinstance(const_zx, np.ndarray)
        np.testing.assert_allclose(const_z, np.asarray(jax.jit(frames.frame_from_z)(z)), atol=1e-15)
        np.testing.assert_allclose(const_zx, np.asarray(jax.jit(frames.frame_zx)(z, x)), atol=1e-15)
        np.testing.assert_allclose(const_z.T @ const_z, np.eye(3), atol=1e-15)
        assert np.linalg.det(const_z) > 0
