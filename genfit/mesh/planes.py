"""Planes from a triangle mesh's facets (paper 3, section 6): filtered facet normals, adaptive
coplanarity thresholds, RANSAC-drawn reference facets grown into planes. Used by regularize."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from genfit.diagnostics import InputError

MIN_SHARE = 0.003   # a plane must hold at least 0.3% of the mesh's area ...
MIN_FACETS = 12     # ... and this many facets
SEEDS = 40          # reference facets tried per plane (RANSAC draws)
GROW_ROUNDS = 8     # refit-and-collect rounds of a plane
MAX_FAILURES = 50   # draws that grow into less than a plane, before the search gives up
GROW_ANGLE = 2.5    # a fitted plane collects facets within 2.5 delta1 of its normal (and delta2 of it):
#                     small facets' normals are noisy where their offsets are not


@dataclass
class Plane:
    normal: np.ndarray
    offset: float          # normal . x = offset
    facets: np.ndarray     # facet indices
    area: float

    def to_dict(self) -> dict:
        return {"normal": [float(v) for v in self.normal], "offset": float(self.offset),
                "facets": int(len(self.facets)), "area_m2": float(self.area)}


def _mad_threshold(x: np.ndarray) -> float:
    med = float(np.median(x))
    return med + 3 * 1.4826 * float(np.median(np.abs(x - med)))


def _fit_plane(pts: np.ndarray, w: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    w = np.ones(len(pts)) if w is None else w
    c = (pts * w[:, None]).sum(0) / w.sum()
    x = (pts - c) * np.sqrt(w)[:, None]
    _, _, vt = np.linalg.svd(x, full_matrices=False)
    n = vt[2]
    return n, float(n @ c)


def smooth_normals(normals, areas, adjacency, rounds: int = 4, width_deg: float = 30.0) -> np.ndarray:
    """Bilateral filtering of facet normals (Zheng et al. 2011): each normal becomes the
    area-weighted mean of its own and its neighbours', a neighbour weighing less the more its
    normal differs (Gaussian in the angle, `width_deg`), so the noise of small facets averages
    out inside a face while the normals on either side of an edge stay apart. Signs are aligned
    first: the winding of a scanned mesh need not be consistent."""
    n = normals.copy()
    a, b = adjacency[:, 0], adjacency[:, 1]
    for _ in range(rounds):
        dot = np.einsum("ij,ij->i", n[a], n[b])
        sgn = np.where(dot < 0, -1.0, 1.0)
        w = np.exp(-np.arccos(np.clip(np.abs(dot), 0, 1)) ** 2 / (2 * np.radians(width_deg) ** 2))
        acc = n * areas[:, None]
        np.add.at(acc, a, (w * sgn * areas[b])[:, None] * n[b])
        np.add.at(acc, b, (w * sgn * areas[a])[:, None] * n[a])
        n = acc / np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-30)
    return n


def _trimmed_plane(pts: np.ndarray, rounds: int = 3) -> tuple[np.ndarray, float]:
    """Least squares without the vertices farther than 2.5 robust sigmas: the rounded band
    along a face's edges leans towards the neighbouring face and would tilt the plane."""
    n, off = _fit_plane(pts)
    for _ in range(rounds):
        r = pts @ n - off
        keep = np.abs(r) <= 2.5 * 1.4826 * np.median(np.abs(r)) + 1e-12
        if keep.sum() < 3:
            break
        n, off = _fit_plane(pts[keep])
    return n, off


def facet_thresholds(normals, vertices, adjacency) -> tuple[float, float]:
    """delta1 (rad): median + 3 MAD of the angles between adjacent (filtered) facet normals, most
    of which lie inside one face. delta2 (m): 3x the vertices' roughness, the thickness of their
    neighbourhoods (denoise.noise_level). Offsets between adjacent facets would understate it:
    two neighbours share two vertices, and so their noise."""
    from genfit.mesh.denoise import noise_level
    a, b = adjacency[:, 0], adjacency[:, 1]
    cosang = np.abs(np.einsum("ij,ij->i", normals[a], normals[b]))  # winding may be inconsistent
    ang = np.arccos(np.clip(cosang, 0, 1))
    return _mad_threshold(ang), 3 * noise_level(vertices)


def _component(seed: int, cand: np.ndarray, adjacency: np.ndarray, n_f: int) -> np.ndarray:
    """The candidate facets reachable from seed through adjacent candidate facets (the graph is
    built on the candidates only: most draws collect a small patch)."""
    nodes = np.nonzero(cand)[0]
    local = np.full(n_f, -1)
    local[nodes] = np.arange(len(nodes))
    a, b = local[adjacency[:, 0]], local[adjacency[:, 1]]
    keep = (a >= 0) & (b >= 0)
    g = coo_matrix((np.ones(keep.sum()), (a[keep], b[keep])), shape=(len(nodes), len(nodes)))
    _, lab = connected_components(g, directed=False)
    return nodes[lab == lab[local[seed]]]


def find_planes(vertices, faces, rng=None, delta1_deg: float | None = None,
                delta2: float | None = None) -> tuple[list[Plane], dict]:
    """Planes of the mesh's facets. delta1_deg, delta2: the coplanarity thresholds, measured from
    the mesh (`facet_thresholds`) unless given: a warped face (cardboard, a depth camera's
    distortion) is one plane only at a tolerance wider than its facets' own noise."""
    import trimesh
    rng = rng or np.random.default_rng(0)
    m = trimesh.Trimesh(vertices, faces, process=False)
    cents, areas = m.triangles_center, m.area_faces
    adj = m.face_adjacency
    if len(adj) == 0:
        raise InputError("the mesh has no two facets sharing an edge: nothing to regularise")
    normals = smooth_normals(m.face_normals, areas, adj)
    d1, d2 = facet_thresholds(normals, vertices, adj)
    d1 = np.radians(delta1_deg) if delta1_deg is not None else d1
    d2 = delta2 if delta2 is not None else d2
    free = np.ones(len(faces), bool)
    total = areas.sum()
    planes: list[Plane] = []

    def collect(n, off, seed, angle=d1):
        cand = free & (np.abs(normals @ n) > np.cos(angle)) & (np.abs(cents @ n - off) < d2)
        if not cand[seed]:
            cand[seed] = True
        return _component(seed, cand, adj, len(faces))

    failures = 0
    while free.sum() >= MIN_FACETS:
        idx = np.nonzero(free)[0]
        seeds = rng.choice(idx, min(SEEDS, len(idx)), replace=False, p=areas[idx] / areas[idx].sum())
        support, reach = {}, {}
        for s in seeds:  # each reference facet's coplanar support, by its own plane
            reach[int(s)] = collect(normals[s], float(normals[s] @ cents[s]), s)
            support[int(s)] = areas[reach[int(s)]].sum()
        best = max(support, key=lambda f: support[f])
        # the best supported reference and the two best of the others it reaches (three facets of
        # one face: the best of all three could lie on three faces)
        mates = [f for f in sorted(support, key=lambda f: -support[f]) if f != best and f in set(reach[best].tolist())]
        top = [best] + mates[:2]
        # paper 3: the plane through the 9 vertices of the 3 best supported reference facets ...
        n, off = _fit_plane(vertices[faces[np.asarray(top)]].reshape(-1, 3))
        seed = top[0]
        comp = collect(n, off, seed)
        for _ in range(GROW_ROUNDS):  # ... grown: least squares on all the vertices its facets hold
            n, off = _fit_plane(vertices[faces[comp]].reshape(-1, 3), np.repeat(areas[comp], 3))
            new = collect(n, off, seed, GROW_ANGLE * d1)
            if len(new) == len(comp) and np.array_equal(new, comp):
                break
            comp = new
        if areas[comp].sum() < MIN_SHARE * total or len(comp) < MIN_FACETS:
            if max(support.values()) < MIN_SHARE * total * 0.2:
                break  # not even the best reference gathers a fifth of a plane's minimum: done
            free[top] = False
            free[comp] = False  # they gathered too little to be a plane: draw elsewhere
            failures += 1
            if failures >= MAX_FAILURES:
                break
            continue
        n, off = _trimmed_plane(vertices[np.unique(faces[comp])])
        planes.append(Plane(n, off, comp, float(areas[comp].sum())))
        free[comp] = False
    planes = _merge(planes, vertices, faces, adj, d1, d2)
    return planes, {"delta1_deg": float(np.degrees(d1)), "delta2_m": float(d2)}


def _merge(planes, vertices, faces, adj, d1, d2):
    """One face split in two (a hole cut its facets apart, or its facets were too rough to grow
    over at once): planes within delta1 of each other whose centroids lie within delta2 of the
    other's plane are merged and refitted; touching ones (a facet of one beside a facet of the
    other) within 2 delta2, since a small fragment's plane is that much less certain."""
    merged = True
    while merged and len(planes) > 1:
        merged = False
        owner = np.full(len(faces), -1)
        for k, p in enumerate(planes):
            owner[p.facets] = k
        oa, ob = owner[adj[:, 0]], owner[adj[:, 1]]
        touch = {(min(x, y), max(x, y)) for x, y in zip(oa[(oa >= 0) & (ob >= 0) & (oa != ob)],
                                                        ob[(oa >= 0) & (ob >= 0) & (oa != ob)])}
        cen = [vertices[np.unique(faces[p.facets])].mean(0) for p in planes]
        for i in range(len(planes)):
            for j in range(i + 1, len(planes)):
                p, q = planes[i], planes[j]
                if abs(float(p.normal @ q.normal)) <= np.cos(d1):
                    continue
                h = max(abs(cen[j] @ p.normal - p.offset), abs(cen[i] @ q.normal - q.offset))
                if h < d2 or (h < 2 * d2 and (i, j) in touch):
                    f = np.concatenate([p.facets, q.facets])
                    n, off = _trimmed_plane(vertices[np.unique(faces[f])])
                    planes[i] = Plane(n, off, f, p.area + q.area)
                    del planes[j]
                    merged = True
                    break
            if merged:
                break
    return planes


def refit_to_cloud(planes: list[Plane], surface: np.ndarray, label: np.ndarray, cloud: np.ndarray,
                   max_move: float, max_turn_deg: float, rounds: int = 4,
                   min_points: int = 200) -> tuple[list[dict], dict]:
    """Each plane refitted, in place, by least squares to the scan's own points on its face.

    The mesh comes from the denoised cloud, whose filter leaves a bias of a few tenths of a
    millimetre near edges and holes; the scan itself is unbiased, and a face holds many more of
    its points. A point serves plane k when the nearest vertex of the regularised surface
    (`surface`, with its plane per vertex in `label`; -1 where none, or where only a looser rule
    gave one) lies on plane k, when it lies within 2.5 sigma of the plane, and when, seen along
    the plane's normal, it is farther than 3 sigma from every other vertex within 3 sigma of the
    plane: a neighbouring face's points
    that reach into plane k's slab lie over that face's own vertices, while plane k's points are
    dropped there alike on both sides of it. sigma is the points' own robust spread about the
    plane, re-estimated each round. A refit that moves the plane by more than max_move or turns it
    by more than max_turn_deg, or that rests on fewer than min_points points, is not taken (a
    small face whose points are mostly the neighbours' or noise). Returns, per plane, the points
    used, sigma, how far the plane moved and whether the refit was taken; and, per plane taken,
    the (centroid, scatter matrix, sigma) of its points (for `snap_parallel`)."""
    from scipy.spatial import cKDTree
    _, near = cKDTree(surface).query(cloud, workers=-1)
    lab = label[near]
    info = []
    stats: dict = {}
    # the scan's noise, over all faces at once: a small face's own points hold too many outliers
    # for a robust spread of their own at the start
    ok = lab >= 0
    N = np.array([p.normal for p in planes])
    D = np.array([p.offset for p in planes])
    r_all = np.einsum("ij,ij->i", cloud[ok], N[lab[ok]]) - D[lab[ok]]
    sigma0 = 1.4826 * float(np.median(np.abs(r_all))) if len(r_all) else 0.0
    for k, p in enumerate(planes):
        pts = cloud[lab == k]
        entry: dict = {"points": 0}
        if len(pts) < min_points or sigma0 <= 0:
            info.append(entry)
            continue
        r = pts @ p.normal - p.offset
        sigma = sigma0
        other = surface[label != k]
        other = other[np.abs(other @ p.normal - p.offset) < 3 * sigma]
        if len(other):
            u = np.cross(p.normal, [1.0, 0, 0] if abs(p.normal[0]) < 0.9 else [0, 1.0, 0])
            u /= np.linalg.norm(u)
            w = np.cross(p.normal, u)
            d2, _ = cKDTree(np.c_[other @ u, other @ w]).query(np.c_[pts @ u, pts @ w], distance_upper_bound=3 * sigma,
                                                               workers=-1)
            pts, r = pts[d2 > 3 * sigma], r[d2 > 3 * sigma]
        n, off, used = p.normal, p.offset, 0
        for _ in range(rounds):
            keep = np.abs(r) <= 2.5 * sigma
            if keep.sum() < min_points:
                break
            n, off = _fit_plane(pts[keep])
            if n @ p.normal < 0:
                n, off = -n, -off
            r = pts @ n - off
            used = int(keep.sum())
            last = pts[keep]
            sigma = 1.4826 * float(np.median(np.abs(r[np.abs(r) <= 2.5 * sigma])))
        if used:
            c = surface[label == k].mean(0)
            entry = {"points": used, "sigma_m": sigma, "moved_m": float(abs(c @ n - off - (c @ p.normal - p.offset))),
                     "turned_deg": float(np.degrees(np.arccos(min(1.0, abs(float(n @ p.normal))))))}
            entry["taken"] = entry["moved_m"] <= max_move and entry["turned_deg"] <= max_turn_deg
            if entry["taken"]:
                p.normal, p.offset = n, float(off)
                cen = last.mean(0)
                stats[k] = (cen, (last - cen).T @ (last - cen), sigma)
        info.append(entry)
    return info, stats


CHI2_2DOF_99 = 9.21


def _normal_var(scatter: np.ndarray, sigma: float) -> float:
    """Variance (rad^2, both tilt axes together) of a least-squares plane's normal: sigma^2 over
    the points' spread along each in-plane axis."""
    ev = np.linalg.eigvalsh(scatter)
    return float(sigma ** 2 * (1 / max(ev[1], 1e-30) + 1 / max(ev[2], 1e-30)))


def snap_parallel(planes: list[Plane], stats: dict) -> list[list[int]]:
    """Planes the scan cannot tell from parallel are made exactly parallel (design intent: a
    box's opposite faces, the walls of one building): two planes join a class when the angle
    between them is within the 99% bound of their normals' own uncertainty (chi-square, 2 degrees
    of freedom), and a class takes one normal, the least-squares normal of all its members'
    points about their own centroids; each member keeps its offset through its centroid. A real
    angle of a few tenths of a degree on well-sampled faces is far outside that bound and stays.
    stats: per plane, (centroid, scatter matrix, sigma) of the points it was refitted on.
    Returns the classes of two or more planes."""
    order = sorted(stats, key=lambda k: -np.trace(stats[k][1]))
    classes: list[list[int]] = []
    for k in order:
        _, S, sig = stats[k]
        n = planes[k].normal
        var = _normal_var(S, sig)
        for cl in classes:
            Sc = sum(stats[j][1] for j in cl)
            nc = np.linalg.eigh(Sc)[1][:, 0]
            sc = float(np.sqrt(np.mean([stats[j][2] ** 2 for j in cl])))
            ang = np.arccos(min(1.0, abs(float(n @ nc))))
            if ang ** 2 < CHI2_2DOF_99 * (var + _normal_var(Sc, sc)):
                cl.append(k)
                break
        else:
            classes.append([k])
    multi = [sorted(cl) for cl in classes if len(cl) > 1]
    for cl in multi:
        nc = np.linalg.eigh(sum(stats[j][1] for j in cl))[1][:, 0]
        for j in cl:
            n = nc if nc @ planes[j].normal >= 0 else -nc
            planes[j].normal, planes[j].offset = n, float(n @ stats[j][0])
    return multi
