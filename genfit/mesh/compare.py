"""Paper 3's evaluation of a mesh against a reference: on planes and on edges, accuracy (mean
absolute distance) and flatness (standard deviation).

The reference is a mesh of the true (or laser-scanned) geometry. Its planes are its coplanar
facets; its edges are the sharp ones (dihedral angle over `SHARP_DEG`).
- Planes: points sampled uniformly on the mesh under test, farther than `band` from every
  reference edge, each against the plane of its nearest reference facet: mean |d|, std d.
- Edges: points sampled along the reference edges, each against the mesh under test (exact
  distance to its nearest triangle, see `surface_distance`): mean, std. A rounded or jagged edge
  leaves the true line outside the surface.
`band` defaults to 2% of the reference's diagonal.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

SHARP_DEG = 20.0


def reference_features(ref) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(facet plane ids, plane normals/offsets (P, 4), sharp edge segments (E, 2, 3))."""
    key = np.round(np.c_[ref.face_normals, np.einsum("ij,ij->i", ref.face_normals, ref.triangles[:, 0])], 6)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    sharp = ref.face_adjacency_angles > np.radians(SHARP_DEG)
    segs = ref.vertices[ref.face_adjacency_edges[sharp]]
    return inv.reshape(-1), uniq, segs


def _seg_dist(p: np.ndarray, segs: np.ndarray, chunk: int = 20000) -> np.ndarray:
    a, b = segs[:, 0], segs[:, 1]
    ab = b - a
    out = np.empty(len(p))
    for s in range(0, len(p), chunk):
        q = p[s:s + chunk, None, :]
        t = np.clip(np.sum((q - a) * ab, -1) / np.sum(ab * ab, -1), 0, 1)
        out[s:s + chunk] = np.linalg.norm(q - (a + t[..., None] * ab), axis=-1).min(1)
    return out


def _nearest_facet(ref, pts: np.ndarray, chunk: int = 4000) -> np.ndarray:
    """Index of the reference facet nearest to each point (exact, brute force: a reference of
    the true geometry has few facets)."""
    from trimesh.triangles import closest_point
    tri = ref.triangles
    best = np.full(len(pts), np.inf)
    which = np.zeros(len(pts), int)
    for f in range(len(tri)):
        for s in range(0, len(pts), 200_000):
            q = pts[s:s + 200_000]
            c = closest_point(np.repeat(tri[f:f + 1], len(q), axis=0), q)
            d = np.linalg.norm(c - q, axis=1)
            better = d < best[s:s + len(q)]
            best[s:s + len(q)][better] = d[better]
            which[s:s + len(q)][better] = f
    return which


def surface_distance(mesh, pts: np.ndarray, samples: int = 500_000, seed: int = 0) -> np.ndarray:
    """Exact distance from each point to the mesh's surface. Candidate triangles: those of the 8
    surface samples nearest to the point and those around its 4 nearest vertices (thin triangles
    get few samples, but they have vertices); the distance is the minimum of the exact
    point-triangle distances over the candidates."""
    import trimesh
    from trimesh.triangles import closest_point
    tri = np.asarray(mesh.triangles)
    dense, face = trimesh.sample.sample_surface(mesh, samples, seed=seed)
    _, js = cKDTree(dense).query(pts, 8, workers=-1)
    _, jv = cKDTree(mesh.vertices).query(pts, 4, workers=-1)
    vf = np.asarray(mesh.vertex_faces)  # padded with -1
    cand = np.concatenate([face[js], vf[jv].reshape(len(pts), -1)], axis=1)
    best = np.full(len(pts), np.inf)
    for c in range(cand.shape[1]):
        f = cand[:, c]
        ok = f >= 0
        if ok.any():
            q = closest_point(tri[f[ok]], pts[ok])
            best[ok] = np.minimum(best[ok], np.linalg.norm(q - pts[ok], axis=1))
    return best


def compare(mesh, ref, samples: int = 200_000, band: float | None = None, seed: int = 0) -> dict:
    import trimesh
    rng = np.random.default_rng(seed)
    fid, planes, segs = reference_features(ref)
    band = 0.02 * float(np.linalg.norm(ref.bounds[1] - ref.bounds[0])) if band is None else band
    pts, _ = trimesh.sample.sample_surface(mesh, samples, seed=int(rng.integers(2**31)))
    off_edge = _seg_dist(pts, segs) > band if len(segs) else np.ones(len(pts), bool)
    p = pts[off_edge]
    facet = _nearest_facet(ref, p)
    pl = planes[fid[facet]]
    d = np.einsum("ij,ij->i", p, pl[:, :3]) - pl[:, 3]
    per_plane = []
    for k in range(len(planes)):
        m = fid[facet] == k
        if m.sum() >= 10:
            per_plane.append({"normal": [float(v) for v in planes[k, :3]], "offset": float(planes[k, 3]),
                              "samples": int(m.sum()), "accuracy_m": float(np.mean(np.abs(d[m]))),
                              "flatness_m": float(np.std(d[m]))})
    # edges: points along the reference's sharp edges, against the mesh's surface
    step = band / 10
    along = []
    for a, b in segs:
        k = max(int(np.linalg.norm(b - a) / step), 2)
        t = np.linspace(0, 1, k)[1:-1, None]  # the ends are corners, shared with other edges
        along.append(a + t * (b - a))
    edges = {}
    if along:
        e = np.vstack(along)
        de = surface_distance(mesh, e, max(samples * 2, 500_000), seed=int(rng.integers(2**31)))
        edges = {"samples": int(len(e)), "accuracy_m": float(np.mean(de)), "flatness_m": float(np.std(de)),
                 "median_m": float(np.median(de))}
    return {"planes": {"samples": int(len(p)), "accuracy_m": float(np.mean(np.abs(d))), "flatness_m": float(np.std(d)),
                       "per_plane": per_plane},
            "edges": edges, "band_m": band, "reference": {"planes": int(len(planes)), "sharp_edges": int(len(segs))}}


def vertex_deviation(mesh, ref) -> np.ndarray:
    """Signed distance of each vertex of `mesh` to the plane of its nearest reference facet."""
    fid, planes, _ = reference_features(ref)
    facet = _nearest_facet(ref, np.asarray(mesh.vertices))
    pl = planes[fid[facet]]
    return np.einsum("ij,ij->i", mesh.vertices, pl[:, :3]) - pl[:, 3]
