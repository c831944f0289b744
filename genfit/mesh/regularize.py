"""Paper 3's regularisation of a triangle mesh: planes from its facets, vertices projected onto
them, edge vertices snapped onto 3-D lines.

Planes. Facet normals are first filtered (`smooth_normals`: a scanned mesh's small facets are
noisy). Two facets are coplanar when the angle between their normals is below delta1 and the
offset of one's centroid from the other's plane is below delta2. Both thresholds come from the
mesh itself (no hand tuning, see `facet_thresholds`). Reference
facets are drawn at random (RANSAC): each collects the facets coplanar with it that it reaches
through coplanar neighbours; the three best supported (by area) give the plane through
their nine vertices (paper 3); that plane collects its coplanar connected facets and is refitted by
least squares on all their vertices, in turn, until the set stops changing (a single facet's
plane is too rough to collect a whole face at the mesh's own delta2). Its facets are taken out; this repeats until no reference collects `MIN_SHARE` of the area.

Lines. Two planes at more than delta1 to each other meet in a line; it is a feature where both
planes have vertices within 2 beta of it (the segment is where their extents overlap). Vertices
within beta of it (beta = 1.5 median edge lengths: the band of facets an edge's rounding
spreads over), of either plane or of neither, are snapped onto it, but never all three vertices of one triangle onto the same
line (paper 3's rule against slivers: the farthest stays). Vertices on three planes go to their
corner. Everything else on a plane is projected onto it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from genfit.diagnostics import InputError

LINE_BAND = 1.5     # beta = 1.5 median edge lengths
MIN_SHARE = 0.005   # a plane must hold at least 0.5% of the mesh's area ...
MIN_FACETS = 12     # ... and this many facets
SEEDS = 40          # reference facets tried per plane (RANSAC draws)
GROW_ROUNDS = 8     # refit-and-collect rounds of a plane


@dataclass
class Plane:
    normal: np.ndarray
    offset: float          # normal . x = offset
    facets: np.ndarray     # facet indices
    area: float

    def to_dict(self) -> dict:
        return {"normal": [float(v) for v in self.normal], "offset": float(self.offset),
                "facets": int(len(self.facets)), "area_m2": float(self.area)}


@dataclass
class Line:
    planes: tuple[int, int]
    point: np.ndarray
    direction: np.ndarray
    snapped: int = 0

    def to_dict(self) -> dict:
        return {"planes": list(self.planes), "point": [float(v) for v in self.point],
                "direction": [float(v) for v in self.direction], "vertices_snapped": self.snapped}


@dataclass
class Regularized:
    vertices: np.ndarray
    faces: np.ndarray
    planes: list[Plane]
    lines: list[Line]
    thresholds: dict = field(default_factory=dict)
    moved: dict = field(default_factory=dict)

    def report(self) -> dict:
        return {"thresholds": self.thresholds, "planes": [p.to_dict() for p in self.planes],
                "lines": [ln.to_dict() for ln in self.lines], "vertices_moved": self.moved}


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
    nf = len(n)
    for _ in range(rounds):
        dot = np.einsum("ij,ij->i", n[a], n[b])
        sgn = np.where(dot < 0, -1.0, 1.0)
        w = np.exp(-np.arccos(np.clip(np.abs(dot), 0, 1)) ** 2 / (2 * np.radians(width_deg) ** 2))
        acc = n * areas[:, None]
        np.add.at(acc, a, (w * sgn * areas[b])[:, None] * n[b])
        np.add.at(acc, b, (w * sgn * areas[a])[:, None] * n[a])
        n = acc / np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-30)
    return n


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
    """The candidate facets reachable from seed through adjacent candidate facets."""
    a, b = adjacency[:, 0], adjacency[:, 1]
    keep = cand[a] & cand[b]
    g = coo_matrix((np.ones(keep.sum()), (a[keep], b[keep])), shape=(n_f, n_f))
    _, lab = connected_components(g, directed=False)
    return np.nonzero(cand & (lab == lab[seed]))[0]


def find_planes(vertices, faces, rng=None) -> tuple[list[Plane], dict]:
    import trimesh
    rng = rng or np.random.default_rng(0)
    m = trimesh.Trimesh(vertices, faces, process=False)
    cents, areas = m.triangles_center, m.area_faces
    adj = m.face_adjacency
    if len(adj) == 0:
        raise InputError("the mesh has no two facets sharing an edge: nothing to regularise")
    normals = smooth_normals(m.face_normals, areas, adj)
    d1, d2 = facet_thresholds(normals, vertices, adj)
    free = np.ones(len(faces), bool)
    total = areas.sum()
    planes: list[Plane] = []

    def collect(n, off, seed):
        cand = free & (np.abs(normals @ n) > np.cos(d1)) & (np.abs(cents @ n - off) < d2)
        if not cand[seed]:
            cand[seed] = True
        return _component(seed, cand, adj, len(faces))

    while free.sum() >= MIN_FACETS:
        idx = np.nonzero(free)[0]
        seeds = rng.choice(idx, min(SEEDS, len(idx)), replace=False, p=areas[idx] / areas[idx].sum())
        support = {}
        for s in seeds:  # each reference facet's coplanar support, by its own plane
            support[int(s)] = areas[collect(normals[s], float(normals[s] @ cents[s]), s)].sum()
        top = sorted(support, key=lambda f: -support[f])[:3]
        # paper 3: the plane through the 9 vertices of the 3 best supported reference facets ...
        n, off = _fit_plane(vertices[faces[np.asarray(top)]].reshape(-1, 3))
        seed = top[0]
        comp = collect(n, off, seed)
        for _ in range(GROW_ROUNDS):  # ... grown: least squares on all the vertices its facets hold
            n, off = _fit_plane(vertices[faces[comp]].reshape(-1, 3), np.repeat(areas[comp], 3))
            new = collect(n, off, seed)
            if len(new) == len(comp) and np.array_equal(new, comp):
                break
            comp = new
        if areas[comp].sum() < MIN_SHARE * total or len(comp) < MIN_FACETS:
            if max(support.values()) < MIN_SHARE * total * 0.2:
                break  # not even the best reference gathers a fifth of a plane's minimum: done
            free[top] = False
            continue
        planes.append(Plane(n, off, comp, float(areas[comp].sum())))
        free[comp] = False
    planes = _merge(planes, vertices, faces, areas, d1, d2)
    return planes, {"delta1_deg": float(np.degrees(d1)), "delta2_m": float(d2)}


def _merge(planes, vertices, faces, areas, d1, d2):
    """One face split in two (a hole cut its facets apart): planes within delta1 and delta2 of
    each other are merged and refitted."""
    merged = True
    while merged and len(planes) > 1:
        merged = False
        for i in range(len(planes)):
            for j in range(i + 1, len(planes)):
                p, q = planes[i], planes[j]
                c = float(p.normal @ q.normal)
                sgn = 1.0 if c >= 0 else -1.0
                if abs(c) > np.cos(d1) and abs(p.offset - sgn * q.offset) < d2:
                    f = np.concatenate([p.facets, q.facets])
                    n, off = _fit_plane(vertices[faces[f]].reshape(-1, 3), np.repeat(areas[f], 3))
                    planes[i] = Plane(n, off, f, p.area + q.area)
                    del planes[j]
                    merged = True
                    break
            if merged:
                break
    return planes


def _intersect(p: Plane, q: Plane) -> tuple[np.ndarray, np.ndarray] | None:
    d = np.cross(p.normal, q.normal)
    s = np.linalg.norm(d)
    if s < np.sin(np.radians(10)):  # nearly parallel planes meet far away or nowhere
        return None
    d /= s
    A = np.stack([p.normal, q.normal, d])
    x = np.linalg.solve(A, np.array([p.offset, q.offset, 0.0]))
    return x, d


def regularize(vertices: np.ndarray, faces: np.ndarray, rng=None, refine: bool = True) -> Regularized:
    """Planes, projection, lines. refine: the facets along the lines are first split in four
    (one midpoint subdivision), so that an edge has twice as many vertices to snap: with paper
    3's rule against slivers, a line is only as dense as the vertices beside it."""
    import trimesh
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, np.int64)
    planes, thr = find_planes(vertices, faces, rng)
    if not planes:
        raise InputError("no plane found in the mesh: its facets agree nowhere within the thresholds "
                         f"(delta1 {thr['delta1_deg']:.1f} deg, delta2 {thr['delta2_m'] * 1000:.2f} mm)")
    face_plane = np.full(len(faces), -1)
    for k, p in enumerate(planes):
        face_plane[p.facets] = k
    beta = LINE_BAND * float(np.median(trimesh.Trimesh(vertices, faces, process=False).edges_unique_length))
    if refine:
        first = _apply(vertices, faces, planes, face_plane, dict(thr), beta)
        band = first.moved.pop("_band")
        split = np.nonzero(band[faces].any(1))[0]
        if len(split):
            v2, f2, parent = _subdivide(vertices, faces, split)
            vertices, faces, face_plane = v2, f2, face_plane[parent]
    out = _apply(vertices, faces, planes, face_plane, thr, beta)
    out.moved.pop("_band", None)
    return out


def _subdivide(vertices, faces, split):
    """Midpoint subdivision of the faces `split`; a neighbour that shares a split edge is cut in
    two (or three) so the mesh stays conforming. Returns (vertices, faces, parent face index)."""
    edge_mid: dict = {}
    verts = [vertices]
    nxt = len(vertices)

    def mid(a, b):
        nonlocal nxt
        key = (a, b) if a < b else (b, a)
        if key not in edge_mid:
            edge_mid[key] = nxt
            verts.append(((vertices[a] + vertices[b]) / 2)[None])
            nxt += 1
        return edge_mid[key]

    for f in split:
        a, b, c = faces[f]
        mid(a, b), mid(b, c), mid(c, a)
    new_faces, parent = [], []
    for fi, (a, b, c) in enumerate(faces):
        m = [edge_mid.get((min(x, y), max(x, y))) for x, y in ((a, b), (b, c), (c, a))]
        k = sum(x is not None for x in m)
        if k == 0:
            new_faces.append((a, b, c))
        elif k == 3:
            ab, bc, ca = m
            new_faces += [(a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)]
        else:  # fan from the first vertex after each cut edge
            ring = []
            for (x, y), mm in zip(((a, b), (b, c), (c, a)), m):
                ring.append(x)
                if mm is not None:
                    ring.append(mm)
            for i in range(1, len(ring) - 1):
                new_faces.append((ring[0], ring[i], ring[i + 1]))
        parent += [fi] * (len(new_faces) - len(parent))
    return np.vstack(verts), np.asarray(new_faces, np.int64), np.asarray(parent)


def _apply(vertices, faces, planes, face_plane, thr, beta) -> Regularized:
    nv = len(vertices)
    # the planes each vertex touches
    vp = [set() for _ in range(nv)]
    for f, k in zip(faces, face_plane):
        if k >= 0:
            for v in f:
                vp[v].add(int(k))
    out = vertices.copy()
    # (a) project onto the plane
    single = np.array([len(s) == 1 for s in vp])
    for k, p in enumerate(planes):
        sel = np.nonzero(single & np.array([k in s for s in vp]))[0] if single.any() else np.zeros(0, int)
        out[sel] -= np.outer(out[sel] @ p.normal - p.offset, p.normal)
    moved = {"projected": int(single.sum())}
    # (b) lines where two planes meet. beta: 1.5 median edges, the band of facets an edge's
    # rounding spreads over; a line runs where both planes have vertices within 2 beta of it
    med_edge = beta / LINE_BAND
    thr["beta_m"] = beta
    member = [np.nonzero(np.array([k in s for s in vp]))[0] for k in range(len(planes))]
    lines, dist_best = [], np.full(nv, np.inf)
    band_pair, band_best = np.full(nv, -1), np.full(nv, np.inf)
    target = np.full((nv, 3), np.nan)
    tline = np.full(nv, -1)
    for i in range(len(planes)):
        for j in range(i + 1, len(planes)):
            if abs(planes[i].normal @ planes[j].normal) > np.cos(thr_rad(thr)):
                continue
            g = _intersect(planes[i], planes[j])
            if g is None:
                continue
            x0, dvec = g
            ext = []
            for k in (i, j):
                r = vertices[member[k]] - x0
                t = r @ dvec
                near = np.linalg.norm(r - np.outer(t, dvec), axis=1) < 2 * beta
                if near.sum() < 5:
                    break
                ext.append((t[near].min(), t[near].max()))
            if len(ext) < 2:
                continue
            lo, hi = max(ext[0][0], ext[1][0]) - beta, min(ext[0][1], ext[1][1]) + beta
            if hi - lo < 3 * med_edge:
                continue
            r = vertices - x0
            t = r @ dvec
            dist = np.linalg.norm(r - np.outer(t, dvec), axis=1)
            li = len(lines)
            inband = (dist < 2 * beta) & (t >= lo) & (t <= hi) & (dist < band_best)
            band_pair[inband], band_best[inband] = li, dist[inband]
            ok = (dist < beta) & (t >= lo) & (t <= hi) & (dist < dist_best)
            ok &= np.array([not s or bool(s & {i, j}) for s in vp])  # never a vertex of a third plane
            li = len(lines)
            lines.append(Line((i, j), x0, dvec))
            target[ok] = x0 + np.outer(t[ok], dvec)
            tline[ok], dist_best[ok] = li, dist[ok]
    # corners: three planes whose lines all exist meet in a point
    by_pair = {ln.planes: k for k, ln in enumerate(lines)}
    for a, b, c in ((a, b, c) for a in range(len(planes)) for b in range(a + 1, len(planes)) for c in range(b + 1, len(planes))):
        if (a, b) in by_pair and (a, c) in by_pair and (b, c) in by_pair:
            x = _corner([planes[a], planes[b], planes[c]])
            if x is None:
                continue
            near = np.linalg.norm(vertices - x, axis=1) < beta
            target[near], tline[near] = x, -2
    # no triangle with all three vertices on one line: the farthest stays (checked again after
    # each change, since one vertex kept off the line fixes all its triangles)
    kept = 0
    t = tline[faces]
    cands = np.nonzero((t[:, 0] >= 0) & (t[:, 0] == t[:, 1]) & (t[:, 1] == t[:, 2]))[0]
    for f in cands:
        vs = faces[f]
        if not (tline[vs[0]] >= 0 and tline[vs[0]] == tline[vs[1]] == tline[vs[2]]):
            continue
        far = vs[np.argmax(np.linalg.norm(target[vs] - vertices[vs], axis=1))]
        tline[far] = -1
        target[far] = np.nan
        kept += 1
    snap = ~np.isnan(target[:, 0])
    out[snap] = target[snap]
    for li in tline[snap]:
        if li >= 0:
            lines[li].snapped += 1
    moved.update({"snapped_to_lines": int((tline >= 0).sum()), "snapped_to_corners": int((tline == -2).sum()),
                  "kept_against_slivers": kept})
    # vertices near a line that did not snap (the rounded band of an edge, or kept against
    # slivers) go onto the nearer of its two planes
    rest = np.nonzero(~snap & (band_pair >= 0))[0]
    for v in rest:
        ln = lines[band_pair[v]]
        k = min(ln.planes, key=lambda k: abs(out[v] @ planes[k].normal - planes[k].offset))
        out[v] -= (out[v] @ planes[k].normal - planes[k].offset) * planes[k].normal
    moved["band_projected"] = int(len(rest))
    used = [ln for ln in lines if ln.snapped]
    moved["_band"] = band_pair >= 0
    return Regularized(out, faces, planes, used, thr, moved)


def thr_rad(thr: dict) -> float:
    return float(np.radians(thr["delta1_deg"]))


def _pairs(s):
    s = sorted(s)
    return [(a, b) for i, a in enumerate(s) for b in s[i + 1:]]


def _dist_line(x, ln: Line) -> float:
    r = x - ln.point
    return float(np.linalg.norm(r - (r @ ln.direction) * ln.direction))


def _corner(ps) -> np.ndarray | None:
    A = np.stack([p.normal for p in ps])
    if abs(np.linalg.det(A)) < 0.05:
        return None
    return np.linalg.solve(A, np.array([p.offset for p in ps]))
