"""genfit.noise.estimate_noise on the sensors of the field: within a factor 1.5 of the noise along
the normals on spinning-LiDAR sweeps (16/32/64 beams), RGB-D depth with quantisation steps,
clouds sampled much finer than their noise, curved scenes with clutter; a floor on noise-free
samples."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import scan_of
from examples import load_example
from genfit.noise import FLOOR, estimate_noise


@pytest.mark.parametrize("beams", [16, 32, 64])
def test_spinning_lidar_rings(beams):
    """Points 1 cm apart along a ring and ~10 cm across: a 16-point neighbourhood is a ribbon of
    one ring, whose thickness is no noise at all (the old estimate read 0.1 mm on 1-2 cm)."""
    lidar = load_example("lidar")
    for seed in range(3):
        rng = np.random.default_rng(100 * beams + seed)
        truth = lidar.scene(rng, beams)
        pts, _, normal_noise = lidar.sweep(truth, rng, beams, noise=rng.uniform(0.005, 0.03))
        want = float(np.median(normal_noise))
        got = estimate_noise(pts, np.random.default_rng(seed))
        assert want / 1.5 < got < 1.5 * want, (beams, seed, want, got)


def _rgbd_plane(rng, noise=0.0015, step_per_m2=0.002):
    """A tilted plane seen by a depth camera 1-2.5 m away: 320 x 240 pixels, Gaussian depth
    noise, depth quantised in steps growing with the square of the range (Kinect-like)."""
    u, v = np.meshgrid(np.linspace(-0.6, 0.6, 320), np.linspace(-0.45, 0.45, 240))
    ray = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3)
    n, d = np.array([0.0, -0.5, -1.0]) / np.sqrt(1.25), -1.6 / np.sqrt(1.25)  # plane n.x + d = 0
    z = -d / (ray @ n)
    z = z + rng.normal(0, noise, len(z))
    q = step_per_m2 * z ** 2
    zq = np.round(z / q) * q
    pts = ray * zq[:, None]
    along_z = np.sqrt(noise ** 2 + q ** 2 / 12)  # Gaussian + uniform quantisation error of the depth
    return pts, float(np.median(along_z * np.abs(ray @ n)))  # a depth error e moves a point by e * ray


@pytest.mark.parametrize("noise,step", [(0.0015, 0.002), (0.0003, 0.004), (0.0, 0.006)])
def test_rgbd_depth_steps(noise, step):
    """Stripes of constant depth: where the steps outweigh the Gaussian noise a small
    neighbourhood lies on one stripe and looks noise-free."""
    for seed in range(2):
        pts, want = _rgbd_plane(np.random.default_rng(seed), noise, step)
        got = estimate_noise(pts, np.random.default_rng(seed))
        assert want / 1.5 < got < 1.5 * want, (seed, want, got)


def test_sampled_finer_than_the_noise():
    """400k points 1 mm apart with 1 cm noise: every 64-point neighbourhood is a blob."""
    rng = np.random.default_rng(0)
    n, s = 400_000, 0.01
    pts = np.c_[rng.uniform(0, 0.63, (n, 2)), rng.normal(0, s, n)]
    got = estimate_noise(pts, rng)
    assert s / 1.5 < got < 1.5 * s, got


@pytest.mark.parametrize("noise", [0.002, 0.01, 0.03])
def test_curved_surfaces_with_clutter(noise):
    """A sphere and a box, 10% uniform outliers: wider neighbourhoods hold more clutter and more
    curvature; neither may read as noise."""
    pts = np.vstack([scan_of("stdlib:sphere", dict(center=[0.0, 0.0, 0.0], radius=[1.0]), 60000, noise, 0.1, 1),
                     scan_of("stdlib:box", dict(center=[3.0, 0.0, 0.0], size=[1.5, 1.0, 0.8], yaw=[0.3], pitch=[0.0],
                                                roll=[0.0]), 60000, noise, 0.1, 2)])
    got = estimate_noise(pts, np.random.default_rng(0))
    assert noise / 1.5 < got < 1.5 * noise, got


def test_noise_free_sample_gets_the_floor():
    """A CAD sample (no noise) has no thickness: the estimate is the floor, far below the point
    spacing, not the spacing or the curvature (the old estimate gave tens of mm on CAD parts)."""
    pts = np.vstack([scan_of("stdlib:sphere", dict(center=[0.0, 0.0, 0.0], radius=[0.05]), 20000, 0.0, 0.0, 1),
                     scan_of("stdlib:box", dict(center=[0.2, 0.0, 0.0], size=[0.1, 0.08, 0.05], yaw=[0.3], pitch=[0.0],
                                                roll=[0.0]), 20000, 0.0, 0.0, 2)])
    got = estimate_noise(pts, np.random.default_rng(0))
    diag = float(np.linalg.norm(np.ptp(pts, axis=0)))
    assert got == pytest.approx(FLOOR * diag, rel=0.5)
