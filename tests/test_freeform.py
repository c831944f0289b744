"""Freeform features (paper 2): B-spline patches, the pose type, stdlib:ridge, model-to-data
matching from random poses, regions of interest, sensitivity plots, STEP B-spline faces."""
import json

import numpy as np
import pytest
from scipy.interpolate import BSpline
from scipy.spatial.transform import Rotation

from genfit.compiler import bspline as B
from genfit.jaxcfg import jnp
from examples import load_example
from tests.conftest import run_cli



ridge_example = load_example("ridge")


def _net(rng, nu, nv, wave=0.15):
    X, Y = np.meshgrid(np.linspace(0, 1, nu), np.linspace(0, 1, nv), indexing="ij")
    return np.stack([X, Y, np.zeros_like(X)], -1) + rng.normal(0, wave, (nu, nv, 3))


@pytest.mark.parametrize("nu,nv,du,dv", [(4, 4, 3, 3), (7, 9, 3, 3), (5, 3, 2, 1), (6, 8, 2, 3)])
def test_surface_matches_scipy_bspline(nu, nv, du, dv):
    rng = np.random.default_rng(nu * 10 + nv)
    net = _net(rng, nu, nv)
    u, v = rng.random(300), rng.random(300)
    u[:2], v[:2] = (0, 1), (1, 0)
    tu, tv = B.knots(nu, du), B.knots(nv, dv)
    Bu, Bv = BSpline.design_matrix(u, tu, du).toarray(), BSpline.design_matrix(v, tv, dv).toarray()
    ref = np.einsum("mi,ijk,mj->mk", Bu, net, Bv)
    dBu = np.stack([BSpline(tu, np.eye(nu)[i], du).derivative()(u) for i in range(nu)], 1)
    ref_u = np.einsum("mi,ijk,mj->mk", dBu, net, Bv)
    S, Su, _ = (np.asarray(a) for a in B.surface(jnp.asarray(net), jnp.asarray(u), jnp.asarray(v), du, dv))
    np.testing.assert_allclose(S, ref, atol=1e-12)
    np.testing.assert_allclose(Su, ref_u, atol=1e-9)
    np.testing.assert_allclose(B.basis_deriv_np(u, tu, du), dBu, atol=1e-9)


def test_point_to_patch_distance_matches_a_dense_tessellation():
    """The oracle test of the spine, for patches: closest points on a 700 x 700 tessellation."""
    rng = np.random.default_rng(3)
    net = _net(rng, 6, 7, wave=0.06)  # a freeform sheet, not folded onto itself
    kind = B.kind_name(3, 3, 6, 7)
    uu, vv = np.meshgrid(np.linspace(0, 1, 700), np.linspace(0, 1, 700), indexing="ij")
    dense = np.asarray(B.surface(jnp.asarray(net), jnp.asarray(uu.ravel()), jnp.asarray(vv.ravel()), 3, 3)[0])
    from scipy.spatial import cKDTree
    pts = rng.uniform(-0.2, 1.2, (3000, 3)) * [1, 1, 0.5]
    ref, _ = cKDTree(dense).query(pts)
    got = np.sqrt(np.asarray(B.kernel(kind)(jnp.asarray(net.ravel()), jnp.asarray(pts))))
    near = ref < 0.1  # within a tenth of the patch's size: where fits look
    over = got - ref
    # the dense grid overestimates by at most half its spacing (~1.5e-3 on this unit patch);
    # on this wavy net a few feet settle in a local minimum no farther than the start's cell
    assert np.percentile(over[near], 95) < 1e-3 and np.percentile(over[near], 99) < 1e-2
    assert np.max(over[near]) < 0.03 and np.min(over) > -2e-3
    # points on the surface are at distance 0, points along the normal at their offset
    u, v = rng.random(200), rng.random(200) * 0.8 + 0.1
    S, Su, Sv = (np.asarray(a) for a in B.surface(jnp.asarray(net), jnp.asarray(u), jnp.asarray(v), 3, 3))
    n = np.cross(Su, Sv)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    off = rng.normal(0, 0.002, 200)
    d = np.sqrt(np.asarray(B.kernel(kind)(jnp.asarray(net.ravel()), jnp.asarray(S + off[:, None] * n))))
    np.testing.assert_allclose(d, np.abs(off), atol=1e-7)


def test_rotation_vector_matches_scipy():
    from genfit.compiler.frames import rot_vec
    rng = np.random.default_rng(0)
    for r in list(rng.uniform(-np.pi, np.pi, (20, 3))) + [np.zeros(3), np.array([1e-9, 0, 0])]:
        np.testing.assert_allclose(np.asarray(rot_vec(jnp.asarray(r))), Rotation.from_rotvec(r).as_matrix(),
                                   atol=1e-12)


def _check_error(tmp_path, body, want):
    f = tmp_path / "m.gm"
    f.write_text("model M {\n    param l : length in 1 mm .. 2 mm\n" + body + "\n}\n")
    r = run_cli("check", f)
    assert r.returncode == 1, r.stdout + r.stderr
    assert want in r.stderr, r.stderr
    assert "m.gm:3:" in r.stderr  # file:line of the offending expression


@pytest.mark.parametrize("body,want", [
    ("    part s = bspline(net: [[vec3(0, 0, 0), vec3(l, 0, 0)], [vec3(0, l, 0)]])",
     "the rows of a list must have one length: 2, then 1"),
    ("    part s = bspline(net: [[vec3(i * l, j * l, 0) for j in 0 .. 3] for i in 0 .. 3], udegree: 3)",
     "'udegree' must be an integer constant from 1 to 2"),
    ("    part s = bspline(net: [vec3(l, 0, 0), vec3(0, l, 0)])", "a B-spline net must be a list of rows"),
    ("    part s = bspline(net: [[1, 2], [3, 4]])", "a B-spline net must be a list of rows of vec3 points"),
    ("    part s = bspline(net: [[vec3(0, 0, 0)], [vec3(l, 0, 0)]])", "at least 2 points in each direction"),
    ("    part s = bspline(net: [[vec3(i * l, j * l, 0) for j in 0 .. l] for i in 0 .. 3])",
     "bounds of a list comprehension must be integer constants"),
])
def test_bad_nets_are_reported_at_their_source(tmp_path, body, want):
    _check_error(tmp_path, body, want)


def test_pose_parameter_needs_a_position_range(tmp_path):
    f = tmp_path / "p.gm"
    f.write_text("model P {\n    param place : pose in 0 m .. 1 m\n    part s = place * sphere(radius: 1 m)\n}\n")
    r = run_cli("check", f)
    assert r.returncode == 1 and "p.gm:2:" in r.stderr and "takes the range of its position" in r.stderr, r.stderr


def test_degenerate_net_is_a_model_error(tmp_path):
    f = tmp_path / "flat.gm"
    f.write_text("model Flat {\n    param l : length in 1 mm .. 2 mm\n"
                 "    part s = bspline(net: [[vec3(i * l, 0, 0) for j in 0 .. 3] for i in 0 .. 4], udegree: 2,"
                 " vdegree: 2)\n}\n")
    r = run_cli("sample", f, "--set", "l=1mm", "-n", "10", "-o", tmp_path / "x.ply")
    assert r.returncode == 1 and "degenerate" in r.stderr and "spans no area" in r.stderr, r.stderr


@pytest.fixture(scope="module")
def ridge_case(tmp_path_factory):
    d = tmp_path_factory.mktemp("ridge")
    ridge_example.main(["-o", str(d / "part.ply"), "--roi", str(d / "roi.txt"), "--truth", str(d / "truth.json"),
                        "--seed", "11"])
    return d, json.loads((d / "truth.json").read_text())


def _pose_errors(params, truth):
    """(position mm, rotation deg) of c1 and the frame, allowing the ridge's half-turn symmetry."""
    pl = np.asarray(params["place"])
    Rt, Rf = Rotation.from_rotvec(truth["rotvec"]), Rotation.from_rotvec(pl[3:])
    alt = (Rt * Rotation.from_euler("z", 180, degrees=True), np.asarray(truth["c1"]) + Rt.apply([truth["length"], 0, 0]))
    return min((np.linalg.norm(pl[:3] - c) * 1000, np.degrees((Rf.inv() * R).magnitude()))
               for R, c in ((Rt, np.asarray(truth["c1"])), alt))


def test_ridge_recovered_from_a_random_pose(ridge_case, tmp_path):
    d, truth = ridge_case
    assert 1000 < truth["roi_points"] < 1400  # paper 2's region: 1154 points
    out = tmp_path / "fit"
    r = run_cli("fit", "stdlib:ridge", d / "part.ply", "--roi-points", d / "roi.txt", "--noise", "0.02mm",
                "-o", out, "--formats", "step")
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "result.json").read_text())
    p = res["instances"][0]["params"]
    pos, rot = _pose_errors(p, truth)
    assert pos < 0.1 and rot < 0.2, (pos, rot)
    assert abs(p["w"] - truth["w"]) < 5e-5 and abs(p["h"] - truth["h"]) < 5e-5, (p["w"], p["h"])
    m2d = res["objective"]["model_to_data"]
    assert m2d["e_surface"] < 3 * truth["noise"], m2d  # at the noise level, not the point spacing
    assert 0.1e-3 < m2d["e_points"] < 0.5e-3  # paper 2's e (0.31 mm at its density)
    assert res["settings"]["roi_points"]["kind"] == "indices"
    assert res["cloud"]["points"] == truth["roi_points"]
    # the STEP file holds the fitted patch as a B-spline face with its label
    import build123d as bd
    from OCP.BRepAdaptor import BRepAdaptor_Surface
    from genfit.export.step import read_step
    parts = {n["name"]: n for n in read_step(out / "model.step")}
    leaf = parts["Ridge_0/surface"]
    assert leaf["attributes"]["class"] == "RidgeSurface"
    faces = bd.Compound(leaf["shape"]).faces()
    assert len(faces) == 1 and faces[0].geom_type == bd.GeomType.BSPLINE
    bs = BRepAdaptor_Surface(faces[0].wrapped).BSpline()
    assert (bs.UDegree(), bs.VDegree(), bs.NbUPoles(), bs.NbVPoles()) == (3, 3, 7, 9)
    cp = np.asarray(res["instances"][0]["parts"][0]["primitive"]["control_points"])
    pole = bs.Pole(2, 5)
    # the file is in metres; OCCT reads it back in its default millimetres
    np.testing.assert_allclose(np.array([pole.X(), pole.Y(), pole.Z()]) / 1000, cp[1, 4], atol=1e-9)

    # sensitivity: the curve of F against w has its minimum at the fitted w
    png = tmp_path / "w.png"
    r = run_cli("landscape", "stdlib:ridge", d / "part.ply", "--result", out / "result.json", "--param", "w",
                "--steps", "21", "-o", png)
    assert r.returncode == 0, r.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads(png.with_suffix(".json").read_text())
    vals, f = np.asarray(data["axes"][0]["values"]), np.asarray(data["objective"])
    assert abs(vals[np.argmin(f)] - p["w"] * 1000) <= (vals[1] - vals[0]) + 1e-9
    assert f[0] > f.min() and f[-1] > f.min()


def test_model_to_data_metric_with_selected_points(ridge_case, tmp_path):
    """--metric model-to-data on a selection given as points (not indices)."""
    d, truth = ridge_case
    from plyfile import PlyData, PlyElement
    v = PlyData.read(str(d / "part.ply"))["vertex"]
    idx = np.loadtxt(d / "roi.txt", int)
    sel = np.zeros(len(idx), dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
    for k in "xyz":
        sel[k] = np.asarray(v[k])[idx]
    PlyData([PlyElement.describe(sel, "vertex")]).write(str(tmp_path / "sel.ply"))
    out = tmp_path / "m2d"
    r = run_cli("fit", "stdlib:ridge", d / "part.ply", "--roi-points", tmp_path / "sel.ply", "--noise", "0.02mm",
                "--metric", "model-to-data", "-o", out, "--no-step")
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "result.json").read_text())
    assert res["objective"]["type"] == "model-to-data" and res["settings"]["roi_points"]["kind"] == "points"
    p = res["instances"][0]["params"]
    pos, rot = _pose_errors(p, truth)
    assert pos < 0.1 and rot < 0.2, (pos, rot)
    assert abs(p["w"] - truth["w"]) < 5e-5 and abs(p["h"] - truth["h"]) < 5e-5, (p["w"], p["h"])
    assert res["objective"]["value"] == pytest.approx(res["objective"]["model_to_data"]["e_surface"])
    assert res["objective"]["model_to_data"]["evaluation_ms"] < 20


@pytest.mark.parametrize("name,text,wants", [
    ("empty.txt", "# nothing selected\n", ["empty.txt", "the selection is empty"]),
    ("far.txt", "3\n999999999\n", ["beyond the cloud's"]),
    ("junk.txt", "12\nseven\n", ["junk.txt", "line 2"]),
    ("few.txt", "1\n2\n3\n", ["the region of interest holds 3 points"]),
])
def test_bad_selections_are_reported(ridge_case, tmp_path, name, text, wants):
    d, _ = ridge_case
    (tmp_path / name).write_text(text)
    r = run_cli("fit", "stdlib:ridge", d / "part.ply", "--roi-points", tmp_path / name, "-o", tmp_path / "o")
    assert r.returncode == 1 and all(w in r.stderr for w in wants), r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "o" / "result.json").exists()


def test_model_to_data_needs_a_sampled_shape(ridge_case, tmp_path):
    d, _ = ridge_case
    r = run_cli("fit", "stdlib:cylinder", d / "part.ply", "--metric", "model-to-data", "-o", tmp_path / "o")
    assert r.returncode == 1 and "cannot be sampled yet" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("n", [1, 5, 1280, 70000])
def test_nearest_rows_match_argmin(n):
    """The packed minimum (index in the low mantissa bits) picks the true nearest data row, also
    with masked (far) columns; beyond 2^16 points the one-hot product does."""
    from genfit.fit.freeform import _nearest_rows
    from genfit.jaxcfg import jnp
    rng = np.random.default_rng(n)
    m = 40 if n < 70000 else 3
    d2 = rng.random((m, n)).astype(np.float32) * rng.choice([1e-10, 1e-4, 1.0], size=(m, 1)).astype(np.float32)
    if n > 1:
        d2[:, -1] = 1e38  # a padded column
    rows = rng.normal(size=(n, 7))
    got = np.asarray(_nearest_rows(jnp.asarray(d2), jnp.asarray(rows)))
    want = rows[np.argmin(d2, axis=1)]
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
