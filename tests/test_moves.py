"""Integer neighbour moves and domain strata of the global search (fit.moves, fit.search)."""
import numpy as np

from conftest import scan_of


def _row_problem():
    from genfit.compiler.lower import compile_problem
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    return compile_problem(load_model("stdlib:column_row"), ScanInfo((-2, -2, 0), (10, 2, 4)),
                           sets=dict(base=[0], height=[4]))


def test_moves_grow_a_row_at_either_end():
    from genfit.fit.moves import IntegerMoves
    pb = _row_problem()
    lo, hi = pb.spec.bounds()
    mv = IntegerMoves(pb, lo, hi, pb.spec.integrality())
    # 4 columns at x = 0, 2, 4, 6: growing by one keeps them and adds x = 8 (or x = -2)
    theta = np.array([4, 0.0, 0.0, 6.0, 0.0, 0.3])
    got = mv.neighbours(theta)

    def has(x):
        return any(np.allclose(c, x, atol=1e-6) for c in got)
    assert has([5, 0, 0, 8, 0, 0.3]) and has([5, -2, 0, 6, 0, 0.3])
    assert has([3, 0, 0, 4, 0, 0.3]) and has([3, 2, 0, 6, 0, 0.3])


def test_improve_integers_leaves_the_shifted_row_trap():
    from genfit.fit.moves import IntegerMoves
    from genfit.fit.objective import make_objective
    from genfit.fit.run import _improve_integers
    pb = _row_problem()
    truth = dict(count=[5], first=[0, 0], last=[8, 0], radius=[0.3], base=[0], height=[4])
    pts = scan_of("stdlib:column_row", truth, 20000, 0.005, 0.2, 0)
    lo, hi = pb.spec.bounds()
    obj = make_objective(pb)
    trap = np.array([4, 2.0, 0.0, 8.0, 0.0, 0.3])  # the last four columns: the first one missing
    out = _improve_integers(obj, IntegerMoves(pb, lo, hi, pb.spec.integrality()), trap, pts, 0.01 ** 2, None)
    assert out[0] == 5 and np.allclose(out[1:], [0, 0, 8, 0, 0.3], atol=1e-6)


def test_strata_split_the_widest_count():
    from genfit.fit.search import strata_of
    lo, hi, integ = np.array([2.0, 0.0]), np.array([40.0, 1.0]), np.array([True, False])
    parts = strata_of(lo, hi, integ, 4)
    ranges = [(a[0], b[0]) for a, b in parts]
    assert ranges[0][0] == 2 and ranges[-1][1] == 40
    assert all(r1[0] == r0[1] + 1 for r0, r1 in zip(ranges, ranges[1:]))  # no gap, no overlap
    assert any(a <= 11 <= b for a, b in ranges) and len(parts) == 4
    assert all(np.array_equal(a[1:], lo[1:]) and np.array_equal(b[1:], hi[1:]) for a, b in parts)
    assert len(strata_of(np.array([0.0]), np.array([3.0]), np.array([True]), 4)) == 1  # too narrow to split


def test_an_unsupported_end_column_is_pruned_and_a_supported_one_kept():
    """fit.support.prune: a row's end column without data of its own (the objective can keep one
    standing at a platform's edge for its rim points) is taken off; the other columns stay."""
    from genfit.fit.moves import IntegerMoves
    from genfit.fit.objective import make_objective, sigma_for_noise
    from genfit.fit.pool import INLIER_SIGMAS
    from genfit.fit.support import prune
    pb = _row_problem()
    pts = scan_of("stdlib:column_row", dict(count=[4], first=[0.0, 0.0], last=[6.0, 0.0], radius=[0.3],
                                            base=[0.0], height=[4.0]), 20000, 0.003, 0.0, 0)
    lo, hi = pb.spec.bounds()
    integ = pb.spec.integrality()
    obj, mv = make_objective(pb), IntegerMoves(pb, lo, hi, integ)
    sigma = sigma_for_noise(0.003)
    extra = np.array([5, 0.0, 0.0, 8.0, 0.0, 0.3])  # a fifth column at x = 8, where there is no data
    near = pts[np.asarray(pb.distance(extra, pts)) < 6 * sigma]
    out, pruned = prune(pb, obj, mv, extra, near, sigma, INLIER_SIGMAS * sigma, lo, hi, integ)
    assert pruned == ["column[4]"]
    assert int(round(out[0])) == 4
    np.testing.assert_allclose(out[1:5], [0.0, 0.0, 6.0, 0.0], atol=2e-3)
    truth = np.array([4, 0.0, 0.0, 6.0, 0.0, 0.3])
    kept, none = prune(pb, obj, mv, truth, near, sigma, INLIER_SIGMAS * sigma, lo, hi, integ)
    assert none == [] and np.array_equal(kept, truth)
    from genfit.fit.support import part_support
    sup = part_support(pb, truth, near, INLIER_SIGMAS * sigma)  # each part's inliers, every part counted
    assert len(sup) == len(pb.part_labels) and sup[:4].min() > 1000 and not sup[4:].any()
    # no point near the model (`--set radius=-1` had crashed the auto stop here): none for every part
    assert np.array_equal(part_support(pb, truth, near[:0], 0.01), np.zeros(len(pb.part_labels), int))


def test_the_halving_move_leaves_the_half_step_trap():
    """A flight of 16 half-height steps starting half a going early has a riser on each real riser
    and every other tread on a real tread; halving the count (every odd riser kept in place), then
    a short polish, gives the real 8 steps."""
    import math
    from genfit.compiler.lower import compile_problem
    from genfit.fit.moves import IntegerMoves
    from genfit.fit.objective import make_objective
    from genfit.fit.run import _improve_integers
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    h = math.radians(120)
    truth = dict(origin=[5, 1, 0], heading=[h], steps=[8], rise=[0.15], going=[0.30], width=[1.5])
    pts = scan_of("stdlib:stairway", truth, 12000, 0.005, 0.1, 2)
    pb = compile_problem(load_model("stdlib:stairway"), ScanInfo.of(pts))
    lo, hi = pb.spec.bounds()
    names = [p.name for p in pb.spec.free]
    assert names == ["origin", "heading", "steps", "rise", "going", "width"]
    u = np.array([math.cos(h), math.sin(h)])
    trap = np.array([*(np.array([5, 1]) - 0.15 * u), 0.0, h, 16, 0.075, 0.15, 1.5])
    obj = make_objective(pb)
    moves = IntegerMoves(pb, lo, hi, pb.spec.integrality())
    plain = _improve_integers(obj, moves, trap, pts, 0.005 ** 2, None)
    assert plain[4] > 12  # +-1 moves alone stay in the trap (16 or 17 steps)
    out = _improve_integers(obj, moves, trap, pts, 0.005 ** 2, None, harmonics=True, lo=lo, hi=hi,
                            integ=pb.spec.integrality())
    assert out[4] == 8
    assert abs(out[5] - 0.15) < 2e-3 and abs(out[6] - 0.30) < 2e-3
    assert np.linalg.norm(out[:2] - [5, 1]) < 0.03, out  # the trap started 0.15 m away (width polished only briefly)


def test_part_origins_from_the_native_table_equal_the_model_frames():
    """The moves read the parts' origins and activity from the native part table (fit.origins):
    every standard model with repeated parts gives the same as its own part_frames, at random
    candidates (counts below their maxima: inactive instances included)."""
    from genfit.compiler.lower import compile_problem
    from genfit.fit.moves import IntegerMoves, frames_many
    from genfit.fit.origins import TableOrigins
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    for model, sets in (("stdlib:column_row", dict(base=[1.5], height=[8.0])), ("stdlib:stairway", {}),
                        ("stdlib:temple", {})):
        pb = compile_problem(load_model(model), ScanInfo((-17, -10, 0), (17, 10, 11)), sets=sets)
        lo, hi, integ = *pb.spec.bounds(), pb.spec.integrality()
        mv = IntegerMoves(pb, lo, hi, integ)
        rng = np.random.default_rng(3)
        th = lo + rng.random((30, len(lo))) * (hi - lo)
        th[:, integ] = np.round(th[:, integ])
        t, act = mv.origins(th)
        assert isinstance(mv._table, TableOrigins), model  # not the vmapped frames' fallback
        t0, act0 = frames_many(pb.part_frames, th)
        assert (act == act0).all() and 0 < act.sum() < act.size, model
        assert np.abs(t - t0)[act].max() < 1e-9, model


def test_a_composed_count_moves_with_the_unchanged_rows_held():
    """The temple with 4 columns on a short side where there are 5: the move to 5 that holds the
    long rows (whose number of columns it does not change) keeps the plan exactly; holding the
    short rows' two misplaced columns as well would shift it."""
    from genfit.compiler.lower import compile_problem
    from genfit.fit.moves import IntegerMoves
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    pb = compile_problem(load_model("stdlib:temple"), ScanInfo((-17, -10, 0), (17, 10, 11)),
                         sets=dict(base=[1.5], height=[8.0]))
    names = pb.spec.names()
    lo, hi = pb.spec.bounds()
    mv = IntegerMoves(pb, lo, hi, pb.spec.integrality())
    theta = np.array([0.0, 0.0, 0.0, 25.0, 15.0, 11, 4, 0.4, 2.5, 1.5, 1.5])
    assert names[5:7] == ["long", "short"]
    got = mv.neighbours(theta)
    want = theta.copy()
    want[6] = 5
    assert any(np.allclose(c, want, atol=1e-6) for c in got)
    held_all = [c for c in got if c[6] == 5 and not np.allclose(c, want, atol=1e-6)]
    assert held_all and all(np.abs(c[:5] - theta[:5]).max() > 0.01 for c in held_all)
