"""Oracle: the JAX distance agrees with trimesh's closest point on the tessellated CAD shape."""
import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")

from genfit.compiler.cad import part_shape  # noqa: E402
from genfit.compiler.canonical import to_json  # noqa: E402
from genfit.compiler.evaluate import make_primitive  # noqa: E402
from genfit.compiler.sdf import KERNELS  # noqa: E402


def _random_kwargs(kind, rng):
    d = lambda: rng.normal(size=3)  # noqa: E731
    c = rng.uniform(-1, 1, 3)
    r = rng.uniform(0.2, 0.6)
    return {
        "rectangle": dict(center=c, size=rng.uniform(0.3, 1.5, 2), normal=d(), xdir=d()),
        "disc": dict(center=c, radius=r, normal=d()),
        "box": dict(center=c, size=rng.uniform(0.3, 1.5, 3), normal=d(), xdir=d()),
        "cylinder": dict(base=c, axis=d(), radius=r, height=rng.uniform(0.5, 2), caps=float(rng.random() < .5)),
        "cone": dict(base=c, axis=d(), radius=r, top=rng.uniform(0, r), height=rng.uniform(0.5, 2),
                     caps=float(rng.random() < .5)),
        "sphere": dict(center=c, radius=r),
        "torus": dict(center=c, axis=d(), major=rng.uniform(0.5, 1.0), minor=rng.uniform(0.1, 0.3)),
    }[kind]


@pytest.mark.parametrize("kind", ["rectangle", "disc", "box", "cylinder", "cone", "sphere", "torus"])
@pytest.mark.parametrize("seed", [0, 1])
def test_distance_matches_tessellated_cad(kind, seed):
    rng = np.random.default_rng(seed)
    q = make_primitive(kind, _random_kwargs(kind, rng))[0]
    R, t, p = np.asarray(q.R), np.asarray(q.t), np.asarray(q.p)
    shape = part_shape(to_json(kind, R, t, p))
    # 0.5 mm chords: finer ones made trimesh's closest point take 20-30 s per shape (50k vertices)
    verts, tris = shape.tessellate(5e-4, 0.1)
    mesh = trimesh.Trimesh(np.array([tuple(v) for v in verts]), np.array(tris), process=False)
    pts = t + rng.normal(scale=1.0, size=(400, 3))
    _, ref, _ = trimesh.proximity.closest_point(mesh, pts)
    got = np.sqrt(np.asarray(KERNELS[kind](q.p, (pts - q.t) @ q.R)))
    # tessellation chords lie inside curved surfaces by at most the chord tolerance (0.5 mm; seen: 0.41)
    assert np.max(np.abs(got - ref)) < 1.5e-3, (kind, np.max(np.abs(got - ref)))


def test_plane_distance_is_exact():
    q = make_primitive("plane", dict(point=np.array([0, 0, 1.0]), normal=np.array([0, 1.0, 1.0])))[0]
    pts = np.array([[0, 0, 1.0], [0, 1, 2.0], [3, 1, 0]])
    got = np.sqrt(np.asarray(KERNELS["plane"](q.p, (pts - q.t) @ q.R)))
    np.testing.assert_allclose(got, [0, np.sqrt(2), 0], atol=1e-12)


def test_row_lookup_matches_exact_minimum():
    """The nearest-instance lookup of a translational loop equals the minimum over all parts."""
    from genfit.compiler.lower import compile_problem
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    pb = compile_problem(load_model("stdlib:column_row"), ScanInfo((-15, -10, 0), (15, 10, 8)),
                         sets=dict(base=[0], height=[8]))
    rng = np.random.default_rng(0)
    pts = rng.uniform([-15, -10, -1], [15, 10, 9], (5000, 3))
    for th in ([11, -12.5, -7.5, 12.5, -7.5, 0.4], [7, 3, 2, -9, 5, 0.3], [2, 0, 0, 5, 5, 1.0]):
        fast = np.asarray(pb.sqdistance(np.array(th, float), pts))
        exact = np.asarray(pb.part_sqdistance(np.array(th, float), pts)).min(0)
        np.testing.assert_allclose(fast, exact, rtol=1e-9, atol=1e-12)


TILTED_ROW = """model TiltedRow {
    param count : int in 2 .. 12
    param lean  : real in 0 .. 1
    param radius : length in 0.1 .. 2
    for i in 0 .. count {
        part c[i] = cylinder(base: vec3(2 * i, 0, 0), axis: vec3(lean, 0, 1), radius: radius, height: 3)
    }
    for i in 0 .. count {
        part s[i] = sphere(center: vec3(2 * i, 5, 0), radius: radius)
    }
}
"""


@pytest.mark.parametrize("lean, radius", [(0.0, 0.9), (0.0, 1.5), (0.5, 0.6), (0.0, 0.3)])
def test_row_lookup_of_overlapping_and_leaning_rows(tmp_path, lean, radius):
    """Rows of cylinders and spheres 2 m apart, apart, overlapping (radius 1.5 m) or leaning
    along the row: the lookup of the nearest three instances equals the minimum over every part
    while an instance's extent along the row stays below one spacing (compiler.lower._array_sq)."""
    from genfit.compiler.lower import compile_problem
    from genfit.load import load_model
    from genfit.problem import ScanInfo
    f = tmp_path / "tilted.gm"
    f.write_text(TILTED_ROW)
    pb = compile_problem(load_model(str(f)), ScanInfo((-3, -3, -3), (25, 8, 6)))
    pts = np.random.default_rng(1).uniform([-3, -3, -3], [25, 8, 6], (20000, 3))
    th = np.array([9, lean, radius])
    fast = np.asarray(pb.sqdistance(th, pts))
    exact = np.asarray(pb.part_sqdistance(th, pts)).min(0)
    np.testing.assert_allclose(fast, exact, rtol=1e-9, atol=1e-12)
