"""Shared helpers: synthetic scans of standard models and a fresh-interpreter CLI runner."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def scan_of(model: str, truth: dict, n: int, noise: float, outliers: float, seed: int):
    from genfit.compiler.lower import compile_problem
    from genfit.compiler.sample import synthetic_scan
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    prog = load_model(model)
    pb = compile_problem(prog, ScanInfo((-1, -1, -1), (1, 1, 1)), sets=truth)  # scan.* of the sampler
    return synthetic_scan(pb.parts(np.zeros(0)), n, noise, outliers, np.random.default_rng(seed))


def fit_points(model: str, pts, sets=None, bounds=None, noise=None, seed=0, objective="robust", extra=None):
    from genfit.cloud import Cloud
    from genfit.compiler.lower import compile_problem
    from genfit.fit.run import FitConfig, fit
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    prog = load_model(model)
    pb = compile_problem(prog, ScanInfo.of(pts), sets=sets or {}, bounds=bounds or {})
    res = fit(pb, Cloud(np.asarray(pts, float), "test", "", len(pts), 0),
              FitConfig(noise=noise, seed=seed, objective=objective, extra=extra or {}))
    return res, pb


def run_cli(*args, cwd=None):
    env = dict(os.environ)
    return subprocess.run([sys.executable, "-m", "genfit", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=600)


@pytest.fixture
def shared_data():
    if not SHARED.exists():
        pytest.skip("../shared/data not present")
    return SHARED
