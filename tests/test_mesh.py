"""The photogrammetry-to-mesh pipeline (paper 3): denoise, mesh, regularize, compare; SfM readers."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import run_cli

SIDE, NOISE = 0.5, 0.005   # a 0.5 m cube, 1% noise


def _cube_mesh():
    import trimesh
    return trimesh.creation.box(extents=(SIDE, SIDE, SIDE))


def _noisy_cube(n=120_000, noise=NOISE, outliers=0.05, seed=0):
    import trimesh
    rng = np.random.default_rng(seed)
    cube = _cube_mesh()
    pts, fid = trimesh.sample.sample_surface(cube, int(n * (1 - outliers)), seed=seed)
    pts = pts + rng.normal(0, noise, (len(pts), 1)) * cube.face_normals[fid]
    out = rng.uniform(-0.3, 0.3, (n - len(pts), 3))
    return np.vstack([pts, out]), cube


def _dist_to_cube(p):
    """Distance of points to the surface of the axis-aligned cube centred at the origin."""
    h = SIDE / 2
    q = np.abs(p) - h
    outside = np.linalg.norm(np.maximum(q, 0), axis=1)
    inside = np.minimum(q.max(1), 0)
    return np.abs(outside + inside)


@pytest.fixture(scope="module")
def pipeline():
    from genfit.mesh.denoise import denoise
    from genfit.mesh.regularize import regularize
    from genfit.mesh.triangulate import mesh_cloud
    pts, cube = _noisy_cube(60_000)
    clean, rep = denoise(pts)
    m = mesh_cloud(clean)
    reg = regularize(m.vertices, m.faces)
    return pts, clean, rep, m, reg


def test_noise_level_adapts_to_the_cloud():
    from genfit.mesh.denoise import noise_level
    for noise in (0.002, 0.008):
        pts, _ = _noisy_cube(60_000, noise=noise, outliers=0.0, seed=1)
        est = noise_level(pts)
        assert 0.6 * noise < est < 1.3 * noise, (noise, est)


def test_denoise_removes_outliers_and_most_of_the_noise(pipeline):
    pts, clean, rep, _, _ = pipeline
    d_raw = _dist_to_cube(pts[:20000])
    d = _dist_to_cube(clean)
    assert np.median(d) < 0.35 * np.median(d_raw)
    assert np.percentile(d, 99) < 3 * NOISE  # the 5% uniform outliers are gone
    assert rep.noise_after < rep.noise_before / 3
    assert 0.6 * NOISE < rep.noise_before < 1.3 * NOISE


def test_mesh_is_manifold_and_covers_the_cube(pipeline):
    _, clean, _, m, _ = pipeline
    edges = np.sort(m.edges, axis=1)
    _, cnt = np.unique(edges, axis=0, return_counts=True)
    assert (cnt > 2).sum() == 0  # manifold edges
    assert len(m.faces) > 1.7 * len(m.vertices)  # a closed surface has ~2 faces per vertex
    assert abs(m.area - 6 * SIDE ** 2) < 0.1 * 6 * SIDE ** 2


def test_regularize_finds_six_planes_and_twelve_straight_edges(pipeline):
    _, _, _, _, reg = pipeline
    assert len(reg.planes) == 6
    normals = np.array([p.normal for p in reg.planes])
    axes = np.abs(normals).argmax(1)
    assert sorted(axes.tolist()) == [0, 0, 1, 1, 2, 2]
    assert np.all(np.abs(normals).max(1) > np.cos(np.radians(0.5)))
    assert all(abs(abs(p.offset) - SIDE / 2) < NOISE / 10 for p in reg.planes)
    # the vertices lie within noise/10 of the true faces (95% of them; the rest sit in holes
    # and at corners, away from every plane)
    d = _dist_to_cube(reg.vertices)
    assert np.mean(d < NOISE / 10) > 0.95 and np.median(d) < NOISE / 50
    # the twelve edges of the cube: one line per pair of adjacent faces, along an axis
    assert len(reg.lines) == 12
    for ln in reg.lines:
        assert np.abs(ln.direction).max() > np.cos(np.radians(1))
        off_axes = [i for i in range(3) if i != np.abs(ln.direction).argmax()]
        assert np.allclose(np.abs(ln.point[off_axes]), SIDE / 2, atol=NOISE / 5) or ln.snapped == 0


def test_no_triangle_has_all_three_vertices_on_one_line(pipeline):
    _, _, _, _, reg = pipeline
    v = reg.vertices
    assert reg.moved["line_vertices"] > 100
    for ln in reg.lines:
        r = v - ln.point
        on = np.linalg.norm(r - np.outer(r @ ln.direction, ln.direction), axis=1) < 1e-9
        assert not on[reg.faces].all(1).any()


def test_the_surface_holds_the_cube_edges_and_refit_to_the_cloud(pipeline):
    """The cut puts new vertices exactly on the lines, so the surface holds each of the cube's
    edges (away from its corners and holes) to within noise/10; with the scan's points the planes
    are refitted, each within noise/20 of its true face."""
    import trimesh
    from genfit.mesh.compare import surface_distance
    from genfit.mesh.regularize import regularize
    pts, _, _, m, reg = pipeline
    for ln in reg.lines:
        assert ln.vertices > 10
    h = SIDE / 2
    t = np.linspace(-0.8 * h, 0.8 * h, 200)
    edges = [np.c_[t, np.full_like(t, sy * h), np.full_like(t, sz * h)] for sy in (-1, 1) for sz in (-1, 1)]
    edges += [np.roll(e, k, axis=1) for e in edges for k in (1, 2)]
    d = surface_distance(trimesh.Trimesh(reg.vertices, reg.faces, process=False), np.vstack(edges))
    assert np.median(d) < NOISE / 10 and np.mean(d < NOISE / 5) > 0.9
    reg2 = regularize(m.vertices, m.faces, cloud=pts)
    assert len(reg2.planes) == 6
    assert all(e["taken"] and e["points"] > 5000 for e in reg2.thresholds["refit"])
    assert all(abs(abs(p.offset) - h) < NOISE / 20 for p in reg2.planes)


def _l_mesh(noise: float, chamfer: float, seed: int = 1):
    """An L profile (wall y = 0 down to z = chamfer, a 45-degree strip, floor z = 0 from
    y = chamfer), extruded along x (0.4 m) and triangulated on a 5 mm grid, with vertex noise."""
    rng = np.random.default_rng(seed)
    knots = np.array([[0.0, 0.3], [0.0, chamfer], [chamfer, 0.0], [0.3, 0.0]])  # (y, z)
    arc = np.r_[0, np.cumsum(np.linalg.norm(np.diff(knots, axis=0), axis=1))]
    s_ = np.linspace(0, arc[-1], 121)
    prof = np.c_[np.interp(s_, arc, knots[:, 0]), np.interp(s_, arc, knots[:, 1])]
    x = np.linspace(0, 0.4, 81)
    V = np.array([[xi, py, pz] for xi in x for py, pz in prof]) + rng.normal(0, noise, (len(x) * len(s_), 3))
    n = len(s_)
    F = [[i * n + j, (i + 1) * n + j, i * n + j + 1] for i in range(len(x) - 1) for j in range(n - 1)]
    F += [[i * n + j + 1, (i + 1) * n + j, (i + 1) * n + j + 1] for i in range(len(x) - 1) for j in range(n - 1)]
    return V, np.array(F)


def test_a_chamfer_strip_is_not_a_plane():
    """An edge rounded by denoising leaves a narrow band of facets that agree with each other: it
    is dropped as a plane, and the two faces meet in a line on it."""
    from genfit.mesh.regularize import regularize
    reg = regularize(*_l_mesh(2e-4, 0.018))
    assert len(reg.planes) == 2 and reg.thresholds["chamfers_dropped"] >= 1
    assert len(reg.lines) == 1 and reg.lines[0].vertices > 40
    assert abs(abs(reg.lines[0].direction[0]) - 1) < 1e-3


def test_coplanarity_thresholds_follow_the_noise():
    """delta1 and delta2 are measured from the mesh: 5x the vertex noise gives a delta2 about 5x
    as large and a wider delta1, and both meshes still give their two faces and one line."""
    from genfit.mesh.regularize import regularize
    thr = []
    for noise in (2e-4, 1e-3):
        reg = regularize(*_l_mesh(noise, 0.0))
        assert len(reg.planes) == 2 and len(reg.lines) == 1
        assert all(abs(abs(p.offset)) < noise / 5 for p in reg.planes)
        thr.append(reg.thresholds)
    assert 3 < thr[1]["delta2_m"] / thr[0]["delta2_m"] < 8
    assert thr[1]["delta1_deg"] > 1.5 * thr[0]["delta1_deg"]


def test_compare_on_the_cube(pipeline):
    import trimesh
    from genfit.mesh.compare import compare
    _, _, _, m, reg = pipeline
    cube = _cube_mesh()
    before = compare(m, cube, samples=50_000)
    after = compare(trimesh.Trimesh(reg.vertices, reg.faces, process=False), cube, samples=50_000)
    assert before["reference"] == {"planes": 6, "sharp_edges": 12}
    assert after["planes"]["flatness_m"] < 0.5 * before["planes"]["flatness_m"]
    assert after["planes"]["accuracy_m"] < NOISE / 5
    assert after["edges"]["accuracy_m"] < before["edges"]["accuracy_m"]


def _assert_cube_faces(planes):
    """The six largest planes are the cube's faces; beyond them at most small flaps of meshed
    clutter (a 68-facet patch 18 mm off a face, which a tolerance of 3 noise levels keeps apart)."""
    planes = sorted(planes, key=lambda p: -p["facets"])
    faces = planes[:6]
    assert sorted(int(np.argmax(np.abs(p["normal"]))) for p in faces) == [0, 0, 1, 1, 2, 2]
    assert all(abs(abs(p["offset"]) - SIDE / 2) < 0.003 for p in faces)
    assert all(p["facets"] < 0.05 * faces[-1]["facets"] for p in planes[6:])


def test_cli_pipeline_and_errors(tmp_path):
    from genfit.writers import write_cloud
    pts, cube = _noisy_cube(15_000)
    write_cloud(tmp_path / "c.ply", pts)
    cube.export(tmp_path / "truth.stl")
    r = run_cli("denoise", tmp_path / "c.ply", "-o", tmp_path / "d.ply", "--report", tmp_path / "d.json")
    assert r.returncode == 0, r.stderr
    assert "mm before" in r.stderr and "mm after" in r.stderr
    rep = json.loads((tmp_path / "d.json").read_text())
    assert rep["noise_after"] < rep["noise_before"]
    r = run_cli("mesh", tmp_path / "d.ply", "-o", tmp_path / "m.obj")
    assert r.returncode == 0, r.stderr
    r = run_cli("regularize", tmp_path / "m.obj", "-o", tmp_path / "r.ply", "--report", tmp_path / "r.json")
    assert r.returncode == 0, r.stderr
    _assert_cube_faces(json.loads((tmp_path / "r.json").read_text())["planes"])
    r = run_cli("regularize", tmp_path / "m.obj", "-o", tmp_path / "r2.ply", "--cloud", tmp_path / "c.ply",
                "--report", tmp_path / "r2.json")
    assert r.returncode == 0, r.stderr
    rep2 = json.loads((tmp_path / "r2.json").read_text())
    _assert_cube_faces(rep2["planes"])
    assert len(rep2["thresholds"]["refit"]) == len(rep2["planes"])
    r = run_cli("regularize", tmp_path / "m.obj", "-o", tmp_path / "x.ply", "--delta1", "120")
    assert r.returncode == 2 and "--delta1" in r.stderr and not (tmp_path / "x.ply").exists()
    r = run_cli("regularize", tmp_path / "m.obj", "-o", tmp_path / "x.ply", "--delta2", "-0.01")
    assert r.returncode == 2 and "--delta2" in r.stderr and not (tmp_path / "x.ply").exists()
    r = run_cli("regularize", tmp_path / "m.obj", "-o", tmp_path / "x.ply", "--cloud", tmp_path / "missing.ply")
    assert r.returncode == 1 and "missing.ply" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x.ply").exists()
    r = run_cli("compare", tmp_path / "r.ply", "--reference", tmp_path / "truth.stl", "-o", tmp_path / "cmp")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert res["planes"]["accuracy_m"] < NOISE / 3
    from plyfile import PlyData
    dev = PlyData.read(str(tmp_path / "cmp" / "deviation.ply"))["vertex"]["deviation"]
    assert len(dev) > 100 and np.median(np.abs(dev)) < NOISE / 3
    # bad input: a cloud given as a mesh, an empty mesh, collinear points
    r = run_cli("regularize", tmp_path / "c.ply", "-o", tmp_path / "x.ply")
    assert r.returncode == 1 and "holds no triangles" in r.stderr and "c.ply" in r.stderr
    (tmp_path / "empty.obj").write_text("")
    r = run_cli("regularize", tmp_path / "empty.obj", "-o", tmp_path / "x.ply")
    assert r.returncode == 1 and "empty" in r.stderr and "Traceback" not in r.stderr
    write_cloud(tmp_path / "line.xyz", np.c_[np.linspace(0, 1, 50), np.zeros(50), np.zeros(50)])
    r = run_cli("mesh", tmp_path / "line.xyz", "-o", tmp_path / "x.ply")
    assert r.returncode == 1 and "line.xyz" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x.ply").exists()


def test_colmap_and_bundler_readers(tmp_path):
    from genfit.cloud import read_cloud
    from genfit.diagnostics import InputError
    (tmp_path / "points3D.txt").write_text(
        "# 3D point list with one line of data per point:\n"
        "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
        "7 1.0 2.0 3.0 255 0 0 0.5 1 2 3 4\n12 -1.5 0.25 4.0 0 255 0 0.3 2 5\n")
    c = read_cloud(str(tmp_path / "points3D.txt"))
    assert np.allclose(c.points, [[1, 2, 3], [-1.5, 0.25, 4.0]])
    import struct
    data = struct.pack("<Q", 2)
    for pid, xyz in ((3, (0.5, 0.5, 0.5)), (9, (1.0, -2.0, 3.5))):
        data += struct.pack("<Qddd", pid, *xyz) + bytes([1, 2, 3]) + struct.pack("<d", 0.1)
        data += struct.pack("<Q", 1) + struct.pack("<II", 1, 0)
    (tmp_path / "points3D.bin").write_bytes(data)
    assert np.allclose(read_cloud(str(tmp_path / "points3D.bin")).points, [[0.5, 0.5, 0.5], [1, -2, 3.5]])
    (tmp_path / "trunc").mkdir()
    (tmp_path / "trunc" / "points3D.bin").write_bytes(data[:40])
    with pytest.raises(InputError, match="truncated COLMAP points3D.bin"):
        read_cloud(str(tmp_path / "trunc" / "points3D.bin"))
    cam = "500 0 0\n1 0 0\n0 1 0\n0 0 1\n0 0 0\n"
    (tmp_path / "bundle.out").write_text("# Bundle file v0.3\n1 2\n" + cam +
                                         "1 2 3\n255 255 255\n1 0 0 1.0 2.0\n4 5 6\n0 0 0\n1 0 0 3.0 4.0\n")
    assert np.allclose(read_cloud(str(tmp_path / "bundle.out")).points, [[1, 2, 3], [4, 5, 6]])
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "points3D.txt").write_text("1 2 x 4\n")
    with pytest.raises(InputError, match="line 1: expected 'POINT3D_ID X Y Z"):
        read_cloud(str(tmp_path / "bad" / "points3D.txt"))


def test_regularize_with_a_fitted_model(tmp_path):
    """--model result.json: vertices near the fitted box go onto its faces, and onto its edges."""
    from genfit.writers import write_cloud
    from genfit.mesh.io import write_mesh
    rng = np.random.default_rng(5)
    cube = _cube_mesh()
    import trimesh
    pts, fid = trimesh.sample.sample_surface(cube, 20000, seed=5)
    pts = pts + rng.normal(0, 0.002, (len(pts), 1)) * cube.face_normals[fid]
    write_cloud(tmp_path / "c.ply", pts)
    r = run_cli("fit", "stdlib:box", tmp_path / "c.ply", "--set", "center=0,0,0", "--set", "size=0.5,0.5,0.5",
                "--set", "yaw=0", "--set", "pitch=0", "--set", "roll=0", "--noise", "0.002", "-o", tmp_path / "fit",
                "--no-step")
    assert r.returncode == 0, r.stderr
    noisy = trimesh.creation.box(extents=(SIDE, SIDE, SIDE)).subdivide().subdivide().subdivide()
    v = noisy.vertices + rng.normal(0, 0.001, noisy.vertices.shape)
    write_mesh(tmp_path / "m.ply", v, noisy.faces)
    r = run_cli("regularize", tmp_path / "m.ply", "-o", tmp_path / "r.ply", "--model", tmp_path / "fit" / "result.json",
                "--report", tmp_path / "r.json")
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "r.json").read_text())["model"]
    assert rep["projected_on_model"] > 0.9 * len(v) and rep["snapped_to_model_edges"] > 0
    from genfit.mesh.io import read_mesh
    out = read_mesh(str(tmp_path / "r.ply"))
    assert np.percentile(_dist_to_cube(out.vertices), 95) < 1e-6


def test_consistent_winding_undoes_random_flips():
    """mesh.triangulate.consistent_winding: a closed sphere, an open box (one face cut off) and
    both as one mesh, half their triangles flipped at random, come back with every shared edge
    run both ways, each triangle the same three vertices."""
    import trimesh
    from genfit.mesh.triangulate import consistent_winding
    sphere = trimesh.creation.icosphere(4)
    box = trimesh.creation.box(extents=(2, 1, 0.5))
    open_box = trimesh.Trimesh(box.vertices, box.faces[box.face_normals[:, 2] < 0.5], process=False)
    both = trimesh.util.concatenate([sphere, open_box.apply_translation((5, 0, 0))])
    rng = np.random.default_rng(0)
    for mesh in (sphere, open_box, both):
        f = np.asarray(mesh.faces).copy()
        flip = rng.random(len(f)) < 0.5
        f[flip] = f[flip][:, ::-1]
        assert not trimesh.Trimesh(mesh.vertices, f, process=False).is_winding_consistent
        g = consistent_winding(f)
        assert trimesh.Trimesh(mesh.vertices, g, process=False).is_winding_consistent
        assert np.array_equal(np.sort(g, axis=1), np.sort(np.asarray(mesh.faces), axis=1))
