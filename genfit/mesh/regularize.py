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
within beta of it (beta = 2.5 median edge lengths: the band of facets an edge's rounding
spreads over), of either plane or of neither, are snapped onto it, but never all three vertices of one triangle onto the same
line (paper 3's rule against slivers: the farthest stays). Vertices on three planes go to their
corner. Everything else on a plane is projected onto it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from genfit.diagnostics import InputError
from genfit.mesh.planes import Plane, find_planes

LINE_BAND = 2.5     # beta = 2.5 median edge lengths
REFINE_ROUNDS = 1   # midpoint subdivisions of the facets along the lines
NEAR_PLANE_EDGES = 2  # a vertex of no plane within 2 median edges of one (and delta2 of it) joins it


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
    for _ in range(int(refine) * REFINE_ROUNDS):
        first = _apply(vertices, faces, planes, face_plane, dict(thr), beta)
        band = first.moved.pop("_band")
        split = np.nonzero(band[faces].any(1))[0]
        if len(split):
            v2, f2, parent = _subdivide(vertices, faces, split)
            vertices, faces, face_plane = v2, f2, face_plane[parent]
            planes = [Plane(p.normal, p.offset, np.nonzero(face_plane == k)[0], p.area) for k, p in enumerate(planes)]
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
    M = np.zeros((nv, len(planes)), bool)  # vertex x plane membership
    for v, sset in enumerate(vp):
        if sset:
            M[v, list(sset)] = True
    single = M.sum(1) == 1
    for k, p in enumerate(planes):
        sel = np.nonzero(single & M[:, k])[0]
        out[sel] -= np.outer(out[sel] @ p.normal - p.offset, p.normal)
    moved = {"projected": int(single.sum())}
    # vertices of no plane (facets the growth did not reach: beside holes, small patches) within
    # delta2 of a plane they stand next to go onto it too
    loose = np.nonzero(~M.any(1))[0]
    if len(loose) and NEAR_PLANE_EDGES > 0:
        from scipy.spatial import cKDTree
        owner = np.nonzero(single)[0]
        if len(owner):
            dist, j = cKDTree(vertices[owner]).query(vertices[loose], workers=-1)
            k_of = M[owner].argmax(1)[j]
            nrm = np.array([planes[k].normal for k in k_of])
            off = np.array([planes[k].offset for k in k_of])
            h = np.einsum("ij,ij->i", out[loose], nrm) - off
            ok = (dist < NEAR_PLANE_EDGES * beta / LINE_BAND) & (np.abs(h) < thr["delta2_m"])
            out[loose[ok]] -= h[ok, None] * nrm[ok]
            moved["projected_beside"] = int(ok.sum())
    # (b) lines where two planes meet. beta: 2.5 median edges, the band of facets an edge's
    # rounding spreads over; a line runs where both planes have vertices within 2 beta of it
    med_edge = beta / LINE_BAND
    thr["beta_m"] = beta
    member = [np.nonzero(M[:, k])[0] for k in range(len(planes))]
    in_none = ~M.any(1)
    lines, dist_best = [], np.full(nv, np.inf)
    band_pair, band_best = np.full(nv, -1), np.full(nv, np.inf)
    target = np.full((nv, 3), np.nan)
    tline = np.full(nv, -1)
    for i in range(len(planes)):
        for j in range(i + 1, len(planes)):
            if abs(planes[i].normal @ planes[j].normal) > np.cos(np.radians(thr["delta1_deg"])):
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
            ok &= in_none | M[:, i] | M[:, j]  # never a vertex of a third plane
            li = len(lines)
            lines.append(Line((i, j), x0, dvec))
            target[ok] = x0 + np.outer(t[ok], dvec)
            tline[ok], dist_best[ok] = li, dist[ok]
    # corners: three planes whose lines all exist meet in a point
    by_pair = {ln.planes: k for k, ln in enumerate(lines)}
    corner_lines: dict = {}
    for a, b, c in ((a, b, c) for a in range(len(planes)) for b in range(a + 1, len(planes)) for c in range(b + 1, len(planes))):
        if (a, b) in by_pair and (a, c) in by_pair and (b, c) in by_pair:
            x = _corner([planes[a], planes[b], planes[c]])
            if x is None:
                continue
            near = np.linalg.norm(vertices - x, axis=1) < beta
            target[near], tline[near] = x, -2
            for v in np.nonzero(near)[0]:
                corner_lines[int(v)] = {by_pair[(a, b)], by_pair[(a, c)], by_pair[(b, c)]}
    # no triangle with all three vertices on one line: the farthest stays (checked again after
    # each change, since one vertex kept off the line fixes all its triangles)
    kept = 0

    def on(v):  # the lines a vertex would sit on: its line, or every line through its corner
        return {int(tline[v])} if tline[v] >= 0 else corner_lines.get(int(v), set()) if tline[v] == -2 else set()

    t = tline[faces]
    for f in np.nonzero((t != -1).all(1))[0]:
        vs = faces[f]
        while on(vs[0]) & on(vs[1]) & on(vs[2]):
            cand = [v for v in vs if tline[v] != -1]
            far = max(cand, key=lambda v: float(np.linalg.norm(target[v] - vertices[v])))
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


def _corner(ps) -> np.ndarray | None:
    A = np.stack([p.normal for p in ps])
    if abs(np.linalg.det(A)) < 0.05:
        return None
    return np.linalg.solve(A, np.array([p.offset for p in ps]))
