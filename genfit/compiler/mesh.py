"""Rigid mesh templates (paper 1's isometric case): a triangle mesh read from a file, fitted by its
pose alone.

`mesh(file: "part.stl", unit: 1 mm)` is a part whose shape is fixed: the file's triangles, scaled
by `unit` (STL, OBJ, PLY and OFF carry no unit). Its kind is `mesh[<sha256 prefix>@<unit>]`; the
triangles live in a registry keyed by kind, so kernels stay functions of (p, q) like every other
kind's (p is empty). Coordinates are stored relative to the vertices' centroid (small numbers
whatever the file's origin); the part's frame carries that centroid.

Distance: the exact distance to the nearest of K candidate triangles per point. The candidates
are the first K distinct owners of the point's 32 nearest samples of a dense, fixed sampling of
the surface (a k-d tree, built once per mesh). Within a fit they come from the previous round's pose (warm, as
for B-spline feet); the stand-alone kernel finds them per call through a host callback. The
triangle distance itself is differentiable in the points, so gradients reach the pose.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np


def _jax():
    """jax and jax.numpy, imported on first use: the exporters read meshes (canonical primitives)
    without the evaluator, and a CAD export's process need not pay jax's import (~0.8 s)."""
    from genfit.jaxcfg import jax, jnp
    return jax, jnp


MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off")
K = 8                   # candidate triangles per point
QUERY = 32              # nearest samples looked at to find them
INDEX_SAMPLES = 40000   # the candidate index's samples (at least 12 per triangle)


@dataclass
class MeshData:
    path: str
    sha256: str
    unit: float
    center: np.ndarray     # (3,) the vertices' centroid, file coordinates x unit
    vertices: np.ndarray   # (nv, 3) relative to center
    faces: np.ndarray      # (nf, 3)
    tri: np.ndarray        # (nf, 3, 3) corners relative to center
    normals: np.ndarray    # (nf, 3)
    areas: np.ndarray      # (nf,)
    tree: object           # cKDTree of the dense samples
    owner: np.ndarray      # (m,) triangle of each sample

    @property
    def area(self) -> float:
        return float(self.areas.sum())

    @property
    def diag(self) -> float:
        return float(np.linalg.norm(self.vertices.max(0) - self.vertices.min(0)))


_REGISTRY: dict[str, MeshData] = {}


def is_mesh(kind: str) -> bool:
    return kind.startswith("mesh[")


def _read_bytes(path: str) -> bytes:
    from genfit.diagnostics import InputError
    p = Path(path)
    if not p.is_file():
        raise InputError("no such mesh file", file=path)
    data = p.read_bytes()
    if not data:
        raise InputError("the mesh file is empty", file=path)
    return data


def read_triangles(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (nv, 3), faces (nf, 3)) of a mesh file, or InputError naming it."""
    import trimesh

    from genfit.diagnostics import InputError
    p = Path(path)
    try:
        m = trimesh.load(str(p), force="mesh", process=False)
    except Exception as e:  # trimesh raises many kinds on malformed files
        raise InputError(f"cannot read the mesh: {type(e).__name__}: {e}".rstrip(": "), file=path) from None
    faces = np.asarray(getattr(m, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    verts = np.asarray(getattr(m, "vertices", np.zeros((0, 3))), dtype=float).reshape(-1, 3)
    if len(faces) == 0:
        raise InputError("the file holds no triangles (a point cloud, not a mesh)", file=path,
                         hint="a rigid template needs a triangle mesh: STL, OBJ, PLY with faces or OFF")
    if not np.isfinite(verts).all():
        raise InputError("the mesh has vertices that are not finite numbers (NaN or inf)", file=path)
    if faces.min() < 0 or faces.max() >= len(verts):
        raise InputError("the mesh's faces refer to vertices it does not have", file=path)
    return verts, faces


def load(path: str, unit: float) -> str:
    """Read (parsed once per file content and unit) and register a mesh; returns its kind."""
    from scipy.spatial import cKDTree

    from genfit.diagnostics import InputError
    digest = hashlib.sha256(_read_bytes(path)).hexdigest()
    kind = f"mesh[{digest[:16]}@{unit:.9g}]"
    if kind in _REGISTRY:
        return kind
    verts, faces = read_triangles(path)
    v = verts * unit
    center = v.mean(0)
    v = v - center
    tri = v[faces]
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    areas = 0.5 * np.linalg.norm(cr, axis=1)
    if areas.sum() <= 0:
        raise InputError("the mesh has no area: all its triangles are degenerate", file=path)
    normals = cr / np.maximum(2 * areas, 1e-300)[:, None]
    # the candidate index: each triangle's centroid plus area-weighted samples at a fixed seed
    rng = np.random.default_rng(0)
    m = max(INDEX_SAMPLES, 12 * len(faces))
    own = rng.choice(len(faces), m, p=areas / areas.sum())
    pts = _on_triangles(tri[own], rng)
    owner = np.concatenate([np.arange(len(faces)), own])
    pts = np.concatenate([tri.mean(1), pts])
    _REGISTRY[kind] = MeshData(str(Path(path).resolve()), digest, float(unit), center, v, faces, tri, normals,
                               areas, cKDTree(pts), owner.astype(np.int32))
    return kind


def get(kind: str) -> MeshData:
    try:
        return _REGISTRY[kind]
    except KeyError:
        raise KeyError(f"{kind}: mesh not loaded (genfit.compiler.mesh.load)") from None


def _on_triangles(tri: np.ndarray, rng) -> np.ndarray:
    """One uniform point on each triangle (m, 3, 3)."""
    a, b = rng.random(len(tri)), rng.random(len(tri))
    flip = a + b > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    return tri[:, 0] + a[:, None] * (tri[:, 1] - tri[:, 0]) + b[:, None] * (tri[:, 2] - tri[:, 0])


def candidates_np(kind: str, q: np.ndarray) -> np.ndarray:
    """(n, K) candidate triangles of points q (local frame)."""
    md = get(kind)
    q = np.asarray(q, float).reshape(-1, 3)
    if len(q) == 0:
        return np.zeros((0, K), np.int32)
    k = min(QUERY, len(md.owner))
    _, idx = md.tree.query(q, k=k, workers=-1)  # both cores: 10k points 49 -> 28-38 ms, the same answer
    own = md.owner[np.asarray(idx).reshape(len(q), k)]
    # the first K distinct triangles among the nearest samples (a fine triangle's many samples
    # would otherwise crowd out the large triangle the point lies on): a sample repeats an owner
    # unless it is its owner's nearest, the first of its run once the row is sorted stably
    # (2x the pairwise test's speed, the same marks)
    srt = np.argsort(own, axis=1, kind="stable")
    s = np.take_along_axis(own, srt, 1)
    repeat = np.zeros(own.shape, bool)
    repeat[:, 1:] = s[:, 1:] == s[:, :-1]
    dup = np.empty(own.shape, bool)
    np.put_along_axis(dup, srt, repeat, 1)
    order = np.argsort(dup, axis=1, kind="stable")[:, :K]
    out = np.take_along_axis(own, order, 1)
    short = np.take_along_axis(dup, order, 1)
    return np.where(short, out[:, :1], out)


def _tri_sq(q, A, B, C):
    """Squared distance from q (..., 3) to triangles (..., 3) each: the plane inside the triangle,
    else the nearest of its three edges."""
    _, jnp = _jax()

    def seg(p, a, b):
        ab = b - a
        t = jnp.clip(jnp.sum((p - a) * ab, -1) / jnp.maximum(jnp.sum(ab * ab, -1), 1e-300), 0.0, 1.0)
        d = p - (a + t[..., None] * ab)
        return jnp.sum(d * d, -1)
    e0, e1 = B - A, C - A
    n = jnp.cross(e0, e1)
    nn = jnp.maximum(jnp.sum(n * n, -1), 1e-300)
    w = q - A
    # barycentric coordinates of q's projection
    s = jnp.sum(jnp.cross(w, e1) * n, -1) / nn
    t = jnp.sum(jnp.cross(e0, w) * n, -1) / nn
    inside = (s >= 0) & (t >= 0) & (s + t <= 1)
    plane = jnp.sum(w * n, -1) ** 2 / nn
    edges = jnp.minimum(jnp.minimum(seg(q, A, B), seg(q, B, C)), seg(q, C, A))
    return jnp.where(inside, plane, edges)


def _candidate_sq(tri, q, cand):
    """(n, K) squared distances from q (n, 3) to its candidate triangles cand (n, K) of tri."""
    _, jnp = _jax()
    T = jnp.asarray(tri)[cand]  # (n, K, 3, 3)
    return _tri_sq(q[:, None, :], T[:, :, 0], T[:, :, 1], T[:, :, 2])


@lru_cache(maxsize=64)
def kernel_warm(kind: str):
    """(p, q, cand (n, K)) -> squared distances to the nearest candidate triangle."""
    tri = get(kind).tri  # numpy: a constant of each program that uses it

    def f(p, q, cand):
        _, jnp = _jax()
        return jnp.min(_candidate_sq(tri, q, cand), axis=1)
    return f


@lru_cache(maxsize=64)
def feet(kind: str):
    """(p, q) -> (n, K) candidate triangles (a host callback; not differentiated)."""
    def f(p, q):
        jax, jnp = _jax()
        q = jax.lax.stop_gradient(q)
        shape = jax.ShapeDtypeStruct((q.shape[0], K), jnp.int32)
        return jax.pure_callback(lambda x: candidates_np(kind, x).astype(np.int32), shape, q,
                                 vmap_method="sequential")
    return f


@lru_cache(maxsize=64)
def kernel(kind: str):
    """(p, q) -> squared distances, candidates found per call."""
    warm, find = kernel_warm(kind), feet(kind)

    def f(p, q):
        return warm(p, q, find(p, q))
    return f


def area_fn(kind: str):
    _, jnp = _jax()
    a = get(kind).area
    return lambda p: jnp.asarray(a)


def area_np(kind: str) -> float:
    return get(kind).area


@lru_cache(maxsize=256)
def _template_table(kind: str, n: int):
    md = get(kind)
    rng = np.random.default_rng(12345)
    own = rng.choice(len(md.faces), n, p=md.areas / md.area)
    return _on_triangles(md.tri[own], rng), np.full(n, md.area / n)


def template_samples(kind: str, n: int):
    """n fixed area-weighted samples (local frame) and their weights (area / n each)."""
    _, jnp = _jax()
    pts, w = _template_table(kind, n)
    return jnp.asarray(pts), jnp.asarray(w)


def sample(kind: str, m: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """m random surface points with their triangles' normals (local frame), for synthetic scans."""
    md = get(kind)
    own = rng.choice(len(md.faces), m, p=md.areas / md.area)
    return _on_triangles(md.tri[own], rng), md.normals[own]


def inside(kind: str, q: np.ndarray) -> np.ndarray:
    """Points behind their nearest triangle (against its normal): inside a consistently wound,
    outward-facing mesh."""
    _, jnp = _jax()
    md = get(kind)
    cand = candidates_np(kind, q)
    d2 = np.asarray(_candidate_sq(md.tri, jnp.asarray(q), cand))
    best = cand[np.arange(len(q)), np.argmin(d2, axis=1)]
    return np.sum((q - md.tri[best].mean(1)) * md.normals[best], axis=1) < 0
