"""--up: a scan in a camera frame (vertical not +z) is levelled, fitted, and mapped back."""
import json

import numpy as np

from conftest import run_cli, scan_of


def _tilted_row(tmp_path):
    from genfit.frame import rotation_to_z
    from genfit.writers import write_cloud
    rng = np.random.default_rng(2)
    row = scan_of("stdlib:column_row", dict(count=[3], first=[-2.0, 0.0], last=[2.0, 0.0], radius=[0.2], base=[0.0],
                                            height=[3.0]), 15000, 0.003, 0.0, 1)
    ground = np.c_[rng.uniform(-3, 3, (15000, 2)), rng.normal(0, 0.003, 15000)]
    pts = np.vstack([row, ground])
    up = np.array([0.3, -0.5, 0.81])
    up /= np.linalg.norm(up)
    R = rotation_to_z(up)           # input frame -> levelled; the scan is the levelled truth rotated back
    cam = pts @ R                   # x_cam = R^T x
    write_cloud(tmp_path / "cam.ply", cam + [10.0, -4.0, 2.0])
    truth = np.array([[-2.0, 0.0, 0.0], [0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]) @ R + [10.0, -4.0, 2.0]
    return up, truth


def test_up_auto_levels_a_camera_frame_scan(tmp_path):
    from genfit.frame import rotation_to_z
    up, truth = _tilted_row(tmp_path)
    assert np.allclose(rotation_to_z(up) @ up, [0, 0, 1])
    for flag in ("auto", ",".join(f"{v:.6f}" for v in up)):
        r = run_cli("fit", "stdlib:column_row", tmp_path / "cam.ply", "--up", flag, "-o", tmp_path / "out", "--no-step",
                    "--bound", "radius=0.1..0.5")
        assert r.returncode == 0, r.stderr
        res = json.loads((tmp_path / "out" / "result.json").read_text())
        assert np.degrees(np.arccos(min(1.0, abs(np.dot(res["settings"]["up"]["up"], up))))) < 0.5
        inst = res["instances"][0]
        assert inst["params"]["count"] == 3 and abs(inst["params"]["radius"] - 0.2) < 0.003
        prims = [p["primitive"] for p in inst["parts"]]
        for p in prims:  # in the input frame: axes along the camera frame's up
            assert np.degrees(np.arccos(min(1.0, abs(np.dot(p["axis"], up))))) < 0.5
        bases = np.array(sorted((p["base"] for p in prims), key=lambda b: b[0]))
        want = truth[np.argsort(truth[:, 0])]
        # bases lie on the columns' axes (their height along the axis is the levelled scan's zmin)
        for b, w in zip(bases, want):
            d = b - w
            assert np.linalg.norm(d - (d @ up) * up) < 0.005


def test_up_errors(tmp_path):
    from genfit.writers import write_cloud
    write_cloud(tmp_path / "c.ply", np.random.default_rng(0).uniform(-1, 1, (500, 3)))
    for bad in ("0,0,0", "1,2", "up"):
        r = run_cli("fit", "stdlib:sphere", tmp_path / "c.ply", "--up", bad, "-o", tmp_path / "o")
        assert r.returncode == 2 and "--up" in r.stderr and "Traceback" not in r.stderr
