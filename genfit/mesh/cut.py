"""The surface cut along 3-D lines (used by regularize): every mesh edge whose two vertices lie on
the two planes of a line gets a new vertex where it crosses the line, and the triangles it bounds
are split (one, two or three cut edges; a triangle on three planes whose lines all exist gets
their corner, or else the mean of its three crossings). The surface then holds the line itself;
no triangle gets three vertices on one line, since its own vertices lie off the lines."""
from __future__ import annotations

import numpy as np


def _corner(ps) -> np.ndarray | None:
    A = np.stack([p.normal for p in ps])
    if abs(np.linalg.det(A)) < 0.05:
        return None
    return np.linalg.solve(A, np.array([p.offset for p in ps]))


def cut_along_lines(out, faces, label, lines, planes, beta):
    """Cut every mesh edge whose ends lie on the two planes of a line where it crosses the line;
    split the triangles it bounds. Returns (vertices, faces, counts)."""
    P = len(planes)
    line_of = np.full((P, P), -1)
    for li, ln in enumerate(lines):
        i, j = ln.planes
        line_of[i, j] = line_of[j, i] = li
    e = np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=1)  # (F, 3, 2)
    la, lb = label[e[..., 0]], label[e[..., 1]]
    cand = (la >= 0) & (lb >= 0) & (la != lb)
    li = np.where(cand, line_of[np.maximum(la, 0), np.maximum(lb, 0)], -1)
    key = np.sort(e, axis=2)
    uk, inv = np.unique(key[li >= 0].reshape(-1, 2), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    uline = np.full(len(uk), -1)
    uline[inv] = li[li >= 0]
    # the crossing: the point of the line nearest to the segment between the edge's projected ends
    mid_pts, valid = np.zeros((len(uk), 3)), np.zeros(len(uk), bool)
    for k in range(len(lines)):
        sel = np.nonzero(uline == k)[0]
        if not len(sel):
            continue
        ln = lines[k]
        p0, p1 = out[uk[sel, 0]], out[uk[sel, 1]]
        s = _segment_line(p0, p1, ln.point, ln.direction)
        q = p0 + s[:, None] * (p1 - p0)
        t = (q - ln.point) @ ln.direction
        x = ln.point + np.outer(t, ln.direction)
        ok = (np.linalg.norm(x - q, axis=1) < 2 * beta) & (t >= ln.extent[0]) & (t <= ln.extent[1])
        mid_pts[sel], valid[sel] = x, ok
    nv = len(out)
    index = np.full(len(uk), -1)
    index[valid] = nv + np.arange(valid.sum())
    allv = np.vstack([out, mid_pts[valid]])
    for k in range(len(lines)):
        lines[k].vertices = int((valid & (uline == k)).sum())
    cut = np.full(e.shape[:2], -1)  # (F, 3): the new vertex on each edge (a-b, b-c, c-a), or -1
    cut[li >= 0] = index[inv]
    ncut = (cut >= 0).sum(1)
    # a corner goes to the one triangle of its three planes nearest to it; the others of the
    # three planes get the mean of their crossings
    at: dict = {}
    for f in np.nonzero(ncut == 3)[0]:
        trip = tuple(sorted(int(k) for k in label[faces[f]]))
        pairs = ((trip[0], trip[1]), (trip[0], trip[2]), (trip[1], trip[2]))
        c = _corner([planes[k] for k in trip]) if all(line_of[p] >= 0 for p in pairs) else None
        if c is None:
            continue
        d = float(np.linalg.norm(allv[cut[f]].mean(0) - c))
        if d < 2 * beta and (trip not in at or d < at[trip][0]):
            at[trip] = (d, f, c)
    corner_at = {f: c for _, f, c in at.values()}
    new_faces = [faces[ncut == 0]]
    extra = []
    for f in np.nonzero(ncut > 0)[0]:
        m = cut[f]
        if ncut[f] == 1:
            r = int(np.argmax(m >= 0))  # rotated so that the cut edge is (a, b)
            a, b, c = np.roll(faces[f], -r)
            new_faces.append([[a, m[r], c], [m[r], b, c]])
        elif ncut[f] == 2:
            r = int(np.argmin(m >= 0)) + 1  # rotated so that the uncut edge is (c, a)
            a, b, c = np.roll(faces[f], -r)
            m0, m1 = np.roll(m, -r)[:2]
            if np.linalg.norm(allv[a] - allv[m1]) <= np.linalg.norm(allv[m0] - allv[c]):  # the shorter diagonal
                new_faces.append([[m0, b, m1], [a, m0, m1], [a, m1, c]])
            else:
                new_faces.append([[m0, b, m1], [a, m0, c], [m0, m1, c]])
        else:
            a, b, c = faces[f]
            m0, m1, m2 = m
            extra.append(corner_at[f] if f in corner_at else allv[m].mean(0))
            x = len(allv) + len(extra) - 1
            new_faces.append([[a, m0, x], [m0, b, x], [b, m1, x], [m1, c, x], [c, m2, x], [m2, a, x]])
    if extra:
        allv = np.vstack([allv, np.asarray(extra)])
    f2 = np.vstack([np.asarray(x, np.int64).reshape(-1, 3) for x in new_faces])
    return allv, f2, {"line_vertices": int(valid.sum()), "corner_vertices": len(corner_at),
                      "split_triangles": int((ncut > 0).sum())}


def _segment_line(p0, p1, x0, d) -> np.ndarray:
    """Per segment p0-p1, the parameter s in [0, 1] of its point nearest to the line x0 + t d."""
    u = p1 - p0
    w = p0 - x0
    uu = np.einsum("ij,ij->i", u, u)
    ud = u @ d
    wd = w @ d
    wu = np.einsum("ij,ij->i", w, u)
    den = uu - ud ** 2  # |u|^2 |d|^2 - (u.d)^2 with |d| = 1
    s = np.where(den > 1e-30, (ud * wd - wu) / np.maximum(den, 1e-30), 0.5)
    return np.clip(s, 0.0, 1.0)
