"""Rigid mesh templates (issue 4, item 6): a mesh file's pose fitted to a scan."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from examples import load_example
from tests.conftest import run_cli



@pytest.fixture(scope="module")
def case(tmp_path_factory):
    d = tmp_path_factory.mktemp("mesh_pose")
    load_example("mesh_pose").main(["--mesh", str(d / "bracket.stl"), "-o", str(d / "scan.ply"), "--truth", str(d / "truth.json"),
                      "--seed", "2"])
    return d, json.loads((d / "truth.json").read_text())


def _pose_error(primitive: dict, truth: dict) -> tuple[float, float]:
    """(position error mm of the file's origin, rotation error deg)."""
    R = np.asarray(primitive["rotation"])
    rot = np.degrees((Rotation.from_matrix(R).inv() * Rotation.from_rotvec(truth["rotvec"])).magnitude())
    return float(np.linalg.norm(np.asarray(primitive["translation"]) - truth["t"]) * 1000), float(rot)


def test_mesh_pose_recovered_from_nothing(case, tmp_path):
    d, truth = case
    out = tmp_path / "out"
    r = run_cli("fit", d / "bracket.stl", d / "scan.ply", "--noise", "0.2mm", "-o", out, "--formats", "step,deviation")
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "result.json").read_text())
    part = res["instances"][0]["parts"][0]
    prim = part["primitive"]
    assert prim["type"] == "mesh" and prim["triangles"] == 152 and prim["unit"] == pytest.approx(1e-3)
    pos, rot = _pose_error(prim, truth)
    assert pos < 0.2 and rot < 0.2, (pos, rot)  # 0.2 mm noise on a 60 mm part
    # the pose parameter is the same pose, at the file's origin
    place = np.asarray(res["instances"][0]["params"]["place"])
    np.testing.assert_allclose(place[:3], prim["translation"], atol=1e-9)
    se = res["instances"][0]["stderr"]["place"]
    assert all(0 < s < 1e-3 for s in se), se
    inl = res["instances"][0]["inliers"]
    assert 0.85 * 19000 < inl <= 20000  # 5% of the 20000 points are outliers
    # STEP: the template as a shell of 152 planar faces where it was fitted
    import build123d as bd
    from genfit.export.step import read_step
    leaf = {n["name"]: n for n in read_step(out / "model.step")}["RigidPart_0/body"]
    faces = bd.Compound(leaf["shape"]).faces()
    assert len(faces) == 152
    bb = bd.Compound(leaf["shape"]).bounding_box()
    import trimesh
    m = trimesh.load(str(d / "bracket.stl"))
    world = m.vertices * 1e-3 @ np.asarray(prim["rotation"]).T + prim["translation"]
    np.testing.assert_allclose(np.array([bb.min.X, bb.min.Y, bb.min.Z]) / 1000, world.min(0), atol=1e-6)
    # the deviation is signed by the triangles' outward normals: the noise, both signs
    dev = json.loads((out / "deviation.json").read_text())
    assert dev["rms_near_m"] < 0.4e-3 and 0.3 < dev["parts"][0]["inside_share"] < 0.7, dev


def test_mesh_in_a_model_file_is_found_relative_to_it_and_sampled_on_its_surface(case, tmp_path):
    d, _ = case
    gm = d / "part.gm"
    gm.write_text('model Part {\n    param place : pose in scan.box\n'
                  '    part body = place * mesh(file: "bracket.stl", unit: 1 mm)\n}\n')
    scan = tmp_path / "s.xyz"
    r = run_cli("sample", gm, "--set", "place=0.1,0.2,0.3,0,0,1.5707963", "-n", "2000", "-o", scan, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    pts = np.loadtxt(scan)
    # every sample on the bracket turned 90 deg about z and moved to (0.1, 0.2, 0.3)
    from genfit.compiler import mesh
    kind = mesh.load(str(d / "bracket.stl"), 1e-3)
    md = mesh.get(kind)
    local = Rotation.from_rotvec([0, 0, np.pi / 2]).inv().apply(pts - [0.1, 0.2, 0.3]) - md.center
    from genfit.jaxcfg import jnp
    d = np.sqrt(np.asarray(mesh.kernel(kind)(jnp.zeros(0), jnp.asarray(local))))
    # exact, but for the odd point near a vertex where many thin triangles meet (the boss's cap
    # centre), whose nearest triangle is not among the candidates: then a few hundredths of a mm
    assert np.mean(d < 1e-8) > 0.995 and d.max() < 1e-4, (np.mean(d < 1e-8), d.max())


def test_point_to_mesh_distance_is_exact_on_faces_edges_and_corners():
    import trimesh

    from genfit.compiler import mesh
    from genfit.jaxcfg import jnp
    path = Path(__file__).parent / "_cube.stl"
    trimesh.creation.box((2, 2, 2)).export(str(path))
    try:
        kind = mesh.load(str(path), 1.0)
        c = mesh.get(kind).center
        rng = np.random.default_rng(0)
        q = np.concatenate([
            np.c_[rng.uniform(-0.9, 0.9, (50, 2)), 1 + rng.uniform(0.01, 0.5, 50)],      # above the top face
            np.c_[rng.uniform(-0.9, 0.9, 50), 1 + np.full((50, 2), 0.3)],                  # beside an edge
            1 + rng.uniform(0.01, 0.5, (50, 3)),                                            # beyond a corner
            rng.uniform(-0.5, 0.5, (50, 3))])                                               # inside
        want = np.concatenate([q[:50, 2] - 1, np.full(50, np.hypot(0.3, 0.3)), np.linalg.norm(q[100:150] - 1, axis=1),
                               1 - np.abs(q[150:]).max(1)])
        got = np.sqrt(np.asarray(mesh.kernel(kind)(jnp.zeros(0), jnp.asarray(q - c))))
        np.testing.assert_allclose(got, want, atol=1e-12)
        assert mesh.inside(kind, q[150:] - c).all() and not mesh.inside(kind, q[:150] - c).any()
    finally:
        path.unlink()


def test_candidate_triangles_are_the_first_distinct_owners_of_the_nearest_samples(case):
    """compiler.mesh.candidates_np: per point, the first K distinct triangles among its QUERY
    nearest index samples, nearest first, a short row padded with its first; against the
    definition written out point by point."""
    from genfit.compiler import mesh
    kind = mesh.load(str(case[0] / "bracket.stl"), 1e-3)
    md = mesh.get(kind)
    rng = np.random.default_rng(1)
    q = md.tree.data[rng.choice(len(md.owner), 300)] + rng.normal(0, 3e-3, (300, 3))
    got = mesh.candidates_np(kind, q)
    _, idx = md.tree.query(q, k=mesh.QUERY)
    for row, near in zip(got, md.owner[idx]):
        want = list(dict.fromkeys(near.tolist()))[:mesh.K]
        want += [want[0]] * (mesh.K - len(want))
        assert row.tolist() == want
    # rows with several distinct triangles, and padded ones: both branches are held
    assert (got[:, 1] != got[:, 0]).mean() > 0.3 and (got[:, -1] == got[:, 0]).any()


@pytest.mark.parametrize("what, args, code, wants", [
    ("missing", ["nothere.stl"], 1, ["nothere.stl", "no such mesh file"]),
    ("points only", ["cloud.ply"], 1, ["cloud.ply", "no triangles"]),
    ("wrong unit", ["bracket.stl", "--mesh-unit", "1m"], 1, ["times its size", "unit"]),
    ("bad unit", ["bracket.stl", "--mesh-unit", "fast"], 2, ["--mesh-unit", "not a length"]),
])
def test_bad_mesh_templates_are_reported(case, tmp_path, what, args, code, wants):
    d, _ = case
    (tmp_path / "bracket.stl").write_bytes((d / "bracket.stl").read_bytes())
    from genfit.writers import write_cloud
    write_cloud(tmp_path / "cloud.ply", np.random.default_rng(0).random((50, 3)))
    out = tmp_path / "out"
    r = run_cli("fit", *args[:1], d / "scan.ply", *args[1:], "-o", out, cwd=tmp_path)
    assert r.returncode == code, (r.returncode, r.stderr)
    for w in wants:
        assert w in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not out.exists()
