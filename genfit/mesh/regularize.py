"""Paper 3's regularisation of a triangle mesh: planes from its facets, vertices projected onto
them, the surface cut along the 3-D lines where the planes meet.

Planes (`planes.find_planes`): filtered facet normals, adaptive coplanarity thresholds delta1
(angle) and delta2 (offset), RANSAC-drawn reference facets grown into planes. A narrow plane
within 2 beta of the line where two larger ones meet is an edge's rounded band (a chamfer the
denoising made) and is dropped (beta = 2.5 median edge lengths: the band an edge's rounding
spreads over).

Vertices. Each vertex takes one plane: of the planes its facets belong to, the nearest one. A
vertex of no plane (a facet the growth did not reach, beside a hole, a small patch) takes the
plane of a labelled neighbour if it lies within 4 delta2 of it; this spreads over the mesh's
edges until nothing changes; small islands left over take the planes around them (within beta).

Lines. Two planes at more than delta1 to each other meet in a line; it is a feature where both
planes have vertices within 2 beta of it; the segment is where their extents overlap. Within
2 beta of a line, a vertex takes the nearer of the planes of the lines it is near (the bisector
between two faces, which is also how a rounded edge of the denoised mesh divides).

With the scan's points at hand (`cloud`), each plane is refitted on them
(`planes.refit_to_cloud`), planes the data cannot tell from parallel are made parallel
(`planes.snap_parallel`), and the labels and lines are found again. Labelled vertices are
projected onto their plane. Every mesh edge whose two vertices lie on the two planes of a line is
then cut where it crosses that line (`cut.cut_along_lines`), so the surface holds the line
itself, straight, with its facets flat on either side. Paper 3 snaps existing vertices onto the
line instead, which forces its rule against slivers (never all three vertices of one triangle
onto one line) and leaves the edge zig-zagging between the vertices kept off it; a cut puts at
most two vertices of a triangle on a line by construction (tested).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from genfit.diagnostics import InputError
from genfit.mesh.cut import cut_along_lines
from genfit.mesh.planes import Plane, find_planes, refit_to_cloud, snap_parallel

LINE_BAND = 2.5     # beta = 2.5 median edge lengths
SPREAD_HEIGHT = 4   # a vertex of no plane joins a neighbour's plane within 4 delta2 of it
SPREAD_ROUNDS = 50
ISLAND = 50         # a group of at most 50 vertices of no plane, amid planes, takes theirs (within beta)


@dataclass
class Line:
    planes: tuple[int, int]
    point: np.ndarray
    direction: np.ndarray
    extent: tuple[float, float] = (0.0, 0.0)
    vertices: int = 0

    def to_dict(self) -> dict:
        return {"planes": list(self.planes), "point": [float(v) for v in self.point],
                "direction": [float(v) for v in self.direction], "extent_m": [float(v) for v in self.extent],
                "vertices_on_line": self.vertices}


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


def _height(vertices, rows, cols, N, D) -> np.ndarray:
    """|distance| of vertex rows[i] to plane cols[i]."""
    return np.abs(np.einsum("ij,ij->i", vertices[rows], N[cols]) - D[cols])


def _along(points, x0, d) -> tuple[np.ndarray, np.ndarray]:
    """(t, dist): each point's position along the line x0 + t d and its distance from it."""
    r = points - x0
    t = r @ d
    return t, np.linalg.norm(r - np.outer(t, d), axis=1)


def regularize(vertices: np.ndarray, faces: np.ndarray, rng=None, cloud: np.ndarray | None = None,
               delta1_deg: float | None = None, delta2: float | None = None, parallel: bool = True) -> Regularized:
    """Planes, projection, lines (see the module's docstring). cloud: the scan's points, to
    refit the planes on (optional); with it, planes the scan cannot tell from parallel are made
    parallel unless `parallel` is False (`planes.snap_parallel`). delta1_deg, delta2: coplanarity
    thresholds instead of the measured ones."""
    import trimesh
    vertices = np.asarray(vertices, float)
    faces = np.asarray(faces, np.int64)
    planes, thr = find_planes(vertices, faces, rng, delta1_deg, delta2)
    if not planes:
        raise InputError("no plane found in the mesh: its facets agree nowhere within the thresholds "
                         f"(delta1 {thr['delta1_deg']:.1f} deg, delta2 {thr['delta2_m'] * 1000:.2f} mm)")
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    edges = mesh.edges_unique
    beta = LINE_BAND * float(np.median(mesh.edges_unique_length))
    thr["beta_m"] = beta
    planes, chamfers = _drop_chamfers(planes, vertices, faces, thr["delta1_deg"], beta)
    thr["chamfers_dropped"] = len(chamfers)
    rounded = np.zeros(len(vertices), bool)  # the vertices of an edge's rounded band
    for c in chamfers:
        rounded[faces[c.facets]] = True
    face_plane = np.full(len(faces), -1)
    for k, p in enumerate(planes):
        face_plane[p.facets] = k
    h_max = SPREAD_HEIGHT * thr["delta2_m"]
    out, label, core, lines, moved = _project(vertices, faces, face_plane, edges, planes, thr["delta1_deg"], beta,
                                              h_max, rounded)
    if cloud is not None:  # the planes again, from the scan's points, and everything after them
        thr["refit"], stats = refit_to_cloud(planes, out, core, np.asarray(cloud, float),
                                             max_move=thr["delta2_m"], max_turn_deg=thr["delta1_deg"] / 4)
        if parallel:
            thr["parallel_classes"] = snap_parallel(planes, stats)
        out, label, core, lines, moved = _project(vertices, faces, face_plane, edges, planes, thr["delta1_deg"], beta,
                                              h_max, rounded)
    v2, f2, counts = cut_along_lines(out, faces, label, lines, planes, beta)
    return Regularized(v2, f2, planes, [ln for ln in lines if ln.vertices], thr, {**moved, **counts})


def _project(vertices, faces, face_plane, edges, planes, delta1_deg, beta, h_max, rounded):
    """Labels, lines, the band's labels, and each labelled vertex projected onto its plane.
    Returns (projected vertices, labels, core labels: those of the facets and the spread, lines,
    counts)."""
    N = np.array([p.normal for p in planes])
    D = np.array([p.offset for p in planes])
    label, core, spread = _labels(vertices, faces, face_plane, edges, N, D, h_max, beta)
    lines = _lines(vertices, planes, label, delta1_deg, beta)
    relabelled = _band_labels(vertices, label, lines, N, D, beta, h_max, rounded)
    out = vertices.copy()
    on = label >= 0
    out[on] -= ((np.einsum("ij,ij->i", out[on], N[label[on]]) - D[label[on]]))[:, None] * N[label[on]]
    core[core != label] = -1  # a core vertex the band gave to another plane is no longer core
    return out, label, core, lines, {"projected": int(on.sum()), "labelled_from_neighbours": spread,
                                     "band_relabelled": relabelled}


def _labels(vertices, faces, face_plane, edges, N, D, h_max, island_height):
    """One plane per vertex: the nearest of its facets' planes; then, over the mesh's edges, a
    vertex of none takes the plane of the neighbour whose plane it is nearest to, within h_max
    (these are the core labels, also returned); then small islands (`_islands`). Returns (labels,
    core labels, how many were added)."""
    nv = len(vertices)
    ok = face_plane >= 0
    rows = faces[ok].ravel()
    cols = np.repeat(face_plane[ok], 3)
    label = _nearest(nv, rows, cols, vertices, N, D)
    before = int((label >= 0).sum())
    a, b = edges[:, 0], edges[:, 1]
    for _ in range(SPREAD_ROUNDS):
        la, lb = label[a], label[b]
        m1, m2 = (la < 0) & (lb >= 0), (lb < 0) & (la >= 0)
        v = np.concatenate([a[m1], b[m2]])
        k = np.concatenate([lb[m1], la[m2]])
        if not len(v):
            break
        near = _height(vertices, v, k, N, D) < h_max
        if not near.any():
            break
        new = _nearest(nv, v[near], k[near], vertices, N, D)
        take = (label < 0) & (new >= 0)
        label[take] = new[take]
    core = label.copy()
    _islands(label, edges, vertices, N, D, island_height)
    return label, core, int((label >= 0).sum()) - before


def _islands(label, edges, vertices, N, D, h_max) -> None:
    """Small groups of vertices of no plane (at most ISLAND vertices; the denoising leaves a few
    vertices off the surface beside holes and borders, deeper than the spread reaches) take the
    nearest of the planes around them, within h_max. A face that was not found is a larger group
    and keeps its shape."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    nv = len(vertices)
    un = label < 0
    if not un.any():
        return
    a, b = edges[:, 0], edges[:, 1]
    both = un[a] & un[b]
    g = coo_matrix((np.ones(both.sum()), (a[both], b[both])), shape=(nv, nv))
    _, comp = connected_components(g, directed=False)
    size = np.bincount(comp[un], minlength=comp.max() + 1)
    small = un & (size[comp] <= ISLAND)
    # the planes around each small group (groups renumbered 0..g-1), given to each of its vertices
    groups, gid = np.unique(comp[small], return_inverse=True)
    touch = np.zeros((len(groups), len(N)), bool)
    m1, m2 = small[a] & (label[b] >= 0), small[b] & (label[a] >= 0)
    touch[np.searchsorted(groups, comp[a[m1]]), label[b[m1]]] = True
    touch[np.searchsorted(groups, comp[b[m2]]), label[a[m2]]] = True
    members = np.nonzero(small)[0]
    i, cols = np.nonzero(touch[gid])
    rows = members[i]
    near = _height(vertices, rows, cols, N, D) < h_max
    new = _nearest(nv, rows[near], cols[near], vertices, N, D)
    take = un & (new >= 0)
    label[take] = new[take]


def _nearest(nv, rows, cols, vertices, N, D) -> np.ndarray:
    """Per vertex, the nearest plane among the (vertex, plane) pairs given; -1 for none."""
    label = np.full(nv, -1)
    if not len(rows):
        return label
    order = np.lexsort((_height(vertices, rows, cols, N, D), rows))
    r = rows[order]
    first = np.r_[True, r[1:] != r[:-1]]
    label[r[first]] = cols[order][first]
    return label


def _lines(vertices, planes, label, delta1_deg, beta) -> list[Line]:
    """The lines where two planes meet and both have vertices within 2 beta of it."""
    med_edge = beta / LINE_BAND
    member = [vertices[label == k] for k in range(len(planes))]
    lines = []
    for i in range(len(planes)):
        for j in range(i + 1, len(planes)):
            if abs(planes[i].normal @ planes[j].normal) > np.cos(np.radians(delta1_deg)):
                continue
            g = _intersect(planes[i], planes[j])
            if g is None:
                continue
            x0, dvec = g
            ext = []
            for k in (i, j):
                t, dist = _along(member[k], x0, dvec)
                near = dist < 2 * beta
                if near.sum() < 5:
                    break
                ext.append((t[near].min(), t[near].max()))
            if len(ext) < 2:
                continue
            lo, hi = max(ext[0][0], ext[1][0]) - beta, min(ext[0][1], ext[1][1]) + beta
            if hi - lo < 3 * med_edge:
                continue
            lines.append(Line((i, j), x0, dvec, (float(lo), float(hi))))
    return lines


def _drop_chamfers(planes, vertices, faces, delta1_deg, beta) -> tuple[list[Plane], list[Plane]]:
    """Planes that are the rounded band of an edge: a strip whose normal lies between those of two
    larger planes (in their span, within delta1, and near neither), whose vertices (90% of them)
    lie within 2 beta of the line where those two meet, and which runs along that line for at
    least 3x that width. Denoising rounds an edge over about beta on each side, and the facets
    there agree with each other well enough to grow into a narrow plane of their own, which would
    take the edge's place. A small face of its own (a pyramid's facet beside two larger faces) is
    not in their span or not a strip."""
    order = sorted(range(len(planes)), key=lambda k: -planes[k].area)
    kept: list[int] = []
    s1 = np.sin(np.radians(delta1_deg))
    for k in order:
        vs = vertices[np.unique(faces[planes[k].facets])]
        nk = planes[k].normal
        chamfer = False
        for a in range(len(kept)):
            for b in range(a + 1, len(kept)):
                p, q = planes[kept[a]], planes[kept[b]]
                if abs(p.normal @ q.normal) > np.cos(np.radians(delta1_deg)):
                    continue
                g = _intersect(p, q)
                if g is None:
                    continue
                if abs(nk @ g[1]) > s1 or max(abs(nk @ p.normal), abs(nk @ q.normal)) > np.cos(np.radians(delta1_deg)):
                    continue  # not in the span of the two normals, or one of the two planes again
                t, dist = _along(vs, *g)
                near = dist < 2 * beta
                if near.mean() >= 0.9 and np.ptp(t[near]) > 3 * 2 * beta:
                    chamfer = True
                    break
            if chamfer:
                break
        if not chamfer:
            kept.append(k)
    kept.sort()
    return [planes[k] for k in kept], [planes[k] for k in range(len(planes)) if k not in kept]


def _band_labels(vertices, label, lines, N, D, beta, h_max, rounded) -> int:
    """Within 2 beta of lines, a vertex takes the nearest of the planes of those lines and its
    own, if that is within h_max of it, or within beta for a vertex of a dropped chamfer
    (`rounded`: deeper than h_max where the noise is low; a vertex of an unfound face is not taken
    that far)."""
    rows, cols = [np.nonzero(label >= 0)[0]], [label[label >= 0]]
    for ln in lines:
        t, dist = _along(vertices, ln.point, ln.direction)
        near = np.nonzero((dist < 2 * beta) & (t >= ln.extent[0]) & (t <= ln.extent[1]))[0]
        for k in ln.planes:
            rows.append(near)
            cols.append(np.full(len(near), k))
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    h = _height(vertices, rows, cols, N, D)
    near = (h < h_max) | (cols == label[rows]) | (rounded[rows] & (h < beta))
    new = _nearest(len(vertices), rows[near], cols[near], vertices, N, D)
    changed = (new >= 0) & (new != label)
    label[changed] = new[changed]
    return int(changed.sum())
