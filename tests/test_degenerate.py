"""fit.degenerate: a candidate whose inliers are a piece of a larger plane, and one that is not."""
from __future__ import annotations

import numpy as np

from genfit.fit.degenerate import has_curved_parts, plane_piece


def _table_and_mug(rng, n_table=40000, n_mug=4000, noise=0.0007):
    """A 0.5 m table (z = 0) and the visible half of a 4 cm mug standing on it."""
    table = np.c_[rng.uniform(-0.25, 0.25, (n_table, 2)), rng.normal(0, noise, n_table)]
    t = rng.uniform(-np.pi / 2, np.pi / 2, n_mug)
    r = 0.04 + rng.normal(0, noise, n_mug)
    mug = np.c_[0.1 + r * np.cos(t), r * np.sin(t), rng.uniform(0, 0.1, n_mug)]
    return np.vstack([table, mug]), n_table


def test_a_strip_of_the_table_is_a_piece_of_the_table():
    rng = np.random.default_rng(0)
    pts, n_table = _table_and_mug(rng)
    strip = (np.abs(pts[:, 1] + 0.1) < 0.01) & (pts[:, 2] < 0.002)  # what a roller lying on it collects
    piece = plane_piece(pts, strip, threshold=0.0005)
    assert piece is not None
    assert abs(abs(piece.normal[2]) - 1) < 1e-3 and piece.share > 0.95
    # the whole table is taken out, and the mug is left
    assert piece.band[:n_table].mean() > 0.99
    assert piece.band[n_table:].mean() < 0.05
    assert 0.0015 < piece.tolerance < 0.003


def test_the_mug_is_not_a_plane():
    rng = np.random.default_rng(1)
    pts, n_table = _table_and_mug(rng)
    mug = np.zeros(len(pts), bool)
    mug[n_table:] = True
    assert plane_piece(pts, mug, threshold=0.002) is None


def test_a_plane_by_itself_is_not_taken_out_for_lack_of_a_larger_plane():
    rng = np.random.default_rng(2)
    pts, n_table = _table_and_mug(rng)
    inl = np.zeros(len(pts), bool)
    inl[:n_table] = True  # the candidate already holds the whole table: nothing larger to be a piece of
    assert plane_piece(pts, inl, threshold=0.002) is None


def test_only_models_with_curved_parts_are_checked():
    assert has_curved_parts([{"primitive": {"type": "box"}}, {"primitive": {"type": "cylinder"}}])
    assert not has_curved_parts([{"primitive": {"type": "plane"}}, {"primitive": {"type": "box"}}])


def test_a_slab_through_a_room_is_no_plane():
    """A LiDAR sweep of a room: a candidate whose inliers are a 1.4 m band of the walls around a
    sphere target fits a 'plane' of metres of scatter; taking that out would remove the room and
    the sphere with it. A band wider than a surface can be is refused, at the true noise level."""
    from examples import load_example
    lidar = load_example("lidar")
    rng = np.random.default_rng(4)
    truth = lidar.scene(rng)
    pts, owner, _ = lidar.sweep(truth, rng, 16, noise=0.01)
    z0 = truth["objects"][0]["center"][2]
    band = np.abs(pts[:, 2] - z0) < 0.7
    assert plane_piece(pts, band, threshold=0.036) is None
    floor = pts[:, 2] < 0.03  # the floor itself is a plane, and a strip of it a piece of that plane
    strip = floor & (np.abs(pts[:, 0] - np.median(pts[floor, 0])) < 0.2)
    piece = plane_piece(pts, strip, threshold=0.036)
    assert piece is not None and abs(piece.normal[2]) > 0.999 and piece.tolerance <= 2 * 0.036
