"""Hypotheses from the data: regions of the scan where an instance of the model likely lies.

The global search (fit.search) samples parameters from the model's box. An object that holds a
small share of the scan (a 0.3 m sphere target, 1.5% of a LiDAR sweep of a room) is then almost
never drawn close enough for its few points to outweigh the walls at a coarse sigma, and the
search ends on a wall or on nothing. RANSAC draws from the data instead. Here, for a model made
of one curved primitive (sphere, cylinder, cone), minimal samples of two points with their
normals give spheres or cylinders (Schnabel et al. 2007, as CGAL's Efficient RANSAC); the best
supported ones whose radius the model can take become regions: their inliers and a margin around
them. The model's own search, run on each region alone (fit.run.fit_one), then gives candidates
in its parameters, which are polished and compared with the global search's on the whole scan:
nothing maps a primitive to the model's parameters, so any model of that primitive benefits.

Normals come from neighbourhoods at the scale the noise estimate found wide enough
(genfit.noise): on a LiDAR sweep a 16-point neighbourhood is a ribbon of one ring, whose
'normal' lies in the surface.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from genfit.fit.degenerate import plane_piece, plane_pieces, ransac_plane

SAMPLE = 10_000      # points the hypotheses are drawn and scored on
DRAWS = 8000         # minimal samples per search
REGIONS = 3          # best distinct hypotheses searched by the model
RESCORE = 200        # hypotheses scored again on the whole sample
NORMAL_COS = 0.9     # a point supports a hypothesis when its normal is within ~25 deg of the surface's
MARGIN = 0.25        # a region holds the points within this share of the radius beyond the inliers
MIN_SUPPORT = 30     # of the sample: fewer is no hypothesis
FLAT = 0.985         # normals this aligned (largest eigenvalue of their scatter) show no curvature: a cap < ~12 deg
RULE = (f"for a model of one curved primitive, {DRAWS} minimal samples (two points with normals, the second "
        f"within the model's largest radius of the first) give spheres or cylinders; the {REGIONS} best supported "
        f"(points within 3 noise levels, normals within ~25 deg, more than 2 b + 5 sqrt(b) for b the points 1 to 4 "
        f"noise levels out, / 3) whose radius the model can take are searched "
        f"by the model on their inliers and a margin alone, and compete with the global search's candidates")


@dataclass
class Region:
    kind: str             # the primitive drawn: sphere | cylinder
    support: int          # points of the sample that back it
    radius: float
    points: np.ndarray    # the scan's points of the region (m, 3)
    inliers: np.ndarray   # bool over the scan's points: within 3 noise levels of the primitive

    @property
    def source(self) -> str:
        return f"data: {self.kind} from 2 points + normals ({self.support} of {SAMPLE} supporting, r {self.radius:.4g} m)"


def curved_kind(problem) -> tuple[str, float, float] | None:
    """(primitive, least radius, largest radius) when the model is one curved part, else None.
    The radius range is read off the parts at parameters drawn over the box: a model's radius
    may be a parameter, a function of several, or fixed."""
    if "curved_kind" not in problem.meta:
        problem.meta["curved_kind"] = _curved_kind(problem)
    return problem.meta["curved_kind"]


def _curved_kind(problem) -> tuple[str, float, float] | None:
    lo, hi = problem.spec.bounds()
    if not len(lo):
        return None
    rng = np.random.default_rng(0)
    kinds, radii = set(), []
    for u in rng.random((64, len(lo))):
        parts = problem.parts(lo + u * (hi - lo))
        if len(parts) != 1:
            return None
        prim = parts[0]["primitive"]
        kinds.add(prim["type"])
        radii.append(float(prim.get("radius", np.nan)))
    for end in (lo, hi):
        parts = problem.parts(end)
        radii.append(float(parts[0]["primitive"].get("radius", np.nan)) if len(parts) == 1 else np.nan)
    if len(kinds) != 1 or not np.isfinite(radii).all():
        return None
    kind = kinds.pop()
    if kind not in ("sphere", "cylinder", "cone"):
        return None
    return ("sphere" if kind == "sphere" else "cylinder"), float(np.min(radii)), float(np.max(radii))


def normals_at(points: np.ndarray, sample: np.ndarray, neighbours: int, rng) -> np.ndarray:
    """Unit normals (m, 3) at `sample` from their `neighbours` nearest points of the cloud, as
    64 nearest of a subsample where that is more (genfit.noise's scales)."""
    from scipy.spatial import cKDTree
    k = min(neighbours, 64, len(points) - 1)
    pool = points
    if neighbours > 64:
        pool = points[rng.choice(len(points), size=max(len(points) * 64 // neighbours, k + 1), replace=False)]
    _, idx = cKDTree(pool).query(sample, k=k)
    nb = pool[idx]
    nb = nb - nb.mean(axis=1, keepdims=True)
    _, vec = np.linalg.eigh(np.matmul(nb.transpose(0, 2, 1), nb))
    return vec[:, :, 0]


PLANE_SHARE = 0.03   # a plane holding this share of the sample is a large one (hypotheses' first points avoid it)
MAX_PLANES = 10


def _on_large_planes(sample: np.ndarray, normals: np.ndarray, tol: float, rng) -> np.ndarray:
    """Bool over the sample: on one of up to MAX_PLANES planes that each hold PLANE_SHARE of it
    (fit.degenerate.ransac_plane: inliers within tol whose normals agree)."""
    on = np.zeros(len(sample), bool)
    for _ in range(MAX_PLANES):
        left = np.flatnonzero(~on)
        if len(left) < 3:
            break
        plane = ransac_plane(sample[left], tol, rng, normals[left], NORMAL_COS, draws=300)
        if plane is None:
            break
        c, n = plane
        band = (np.abs((sample - c) @ n) < tol) & (np.abs(normals @ n) > NORMAL_COS) & ~on
        if band.sum() < PLANE_SHARE * len(sample):
            break
        on |= band
    return on


def _spheres(p1, n1, p2, n2):
    """Centres and radii of the spheres through p1 and p2 normal to n1 and n2 there (the closest
    points of the two normal lines), with how far the lines miss each other."""
    w = p1 - p2
    b = np.einsum("ij,ij->i", n1, n2)
    d, e = np.einsum("ij,ij->i", n1, w), np.einsum("ij,ij->i", n2, w)
    den = 1 - b * b
    with np.errstate(divide="ignore", invalid="ignore"):  # parallel normals: no sphere (nan)
        s = (b * e - d) / den
        t = (e - b * d) / den
        c1, c2 = p1 + s[:, None] * n1, p2 + t[:, None] * n2
        c = (c1 + c2) / 2
        r = (np.linalg.norm(c - p1, axis=1) + np.linalg.norm(c - p2, axis=1)) / 2
        return c, r, np.linalg.norm(c1 - c2, axis=1)


def _cylinders(p1, n1, p2, n2):
    """Axis points, directions and radii of the cylinders through p1 and p2 normal to n1 and n2
    (the axis along n1 x n2; in the plane across it, the normal lines meet at the axis)."""
    a = np.cross(n1, n2)
    na = np.linalg.norm(a, axis=1)
    a = a / np.maximum(na, 1e-12)[:, None]
    q1 = n1 - np.einsum("ij,ij->i", n1, a)[:, None] * a
    q2 = n2 - np.einsum("ij,ij->i", n2, a)[:, None] * a
    q1 /= np.maximum(np.linalg.norm(q1, axis=1), 1e-12)[:, None]
    q2 /= np.maximum(np.linalg.norm(q2, axis=1), 1e-12)[:, None]
    c, r, miss = _spheres(p1, q1, p2 - np.einsum("ij,ij->i", p2 - p1, a)[:, None] * a, q2)
    return c, a, r, miss, na


def _support(kind, sample, normals, c, a, r, tol, background: bool = False):
    """(h,) points of the sample within tol of each hypothesis whose normals agree (0 where those
    normals are `flat`), in blocks; with background=True also (h,) its background (stands_out):
    the points 1 to 4 tol out, / 3."""
    out, bg = np.zeros(len(c), np.int64), np.zeros(len(c))
    outer = np.einsum("mi,mj->mij", normals, normals).reshape(-1, 9)
    for s in range(0, len(c), 64):
        cc, rr = c[s:s + 64], r[s:s + 64]
        v = sample[None, :, :] - cc[:, None, :]
        if kind == "cylinder":
            aa = a[s:s + 64]
            v = v - np.einsum("hmi,hi->hm", v, aa)[..., None] * aa[:, None, :]
        dist = np.linalg.norm(v, axis=2)
        near = np.abs(dist - rr[:, None]) < tol
        cos = np.abs(np.einsum("hmi,mi->hm", v, normals)) / np.maximum(dist, 1e-12)
        backs = near & (cos > NORMAL_COS)
        out[s:s + 64] = np.count_nonzero(backs, axis=1)
        # its curvature must show in the normals that back it: a wall's patch seen as a huge sphere does not
        scatter = (backs.astype(float) @ outer).reshape(-1, 3, 3) / np.maximum(out[s:s + 64], 1)[:, None, None]
        out[s:s + 64] = np.where(np.linalg.eigvalsh(scatter)[:, -1] > FLAT, 0, out[s:s + 64])
        if background:
            off = np.abs(dist - rr[:, None])
            bg[s:s + 64] = np.count_nonzero((off >= tol) & (off < 4 * tol), axis=1) / 3
    return (out, bg) if background else out


def regions(problem, points: np.ndarray, eps: float, rng, neighbours: int | None = None) -> list[Region]:
    """Up to REGIONS regions of `points` where a curved instance of the model likely lies, best
    supported first; [] for models that are not one curved primitive. neighbours: the size of
    the neighbourhoods normals are taken from (genfit.noise.noise_scale's, by default)."""
    spec = curved_kind(problem)
    if spec is None or len(points) < 2 * MIN_SUPPORT:
        return []
    kind, r_lo, r_hi = spec
    if neighbours is None:
        from genfit.noise import noise_scale
        scale = noise_scale(points, rng)
        neighbours = scale.neighbours if scale is not None else 16
    sample = points if len(points) <= SAMPLE else points[rng.choice(len(points), SAMPLE, replace=False)]
    normals = normals_at(points, sample, neighbours, rng)
    from scipy.spatial import cKDTree
    tree = cKDTree(sample)
    # the first point off the scan's large planes (walls, floor, table tops hold most points, and
    # the curved object a few per cent of them), as CGAL's detection takes planes first
    off = np.flatnonzero(~_on_large_planes(sample, normals, 3 * eps, rng))
    pool1 = off if len(off) >= MIN_SUPPORT else np.arange(len(sample))
    i1 = pool1[rng.integers(len(pool1), size=DRAWS)]
    reach = 2 * min(r_hi, float(np.linalg.norm(np.ptp(sample, axis=0))))
    # the second point among the first's neighbours within the largest diameter (local draws: an
    # object of 1% of the scan is drawn twice in 1e-4 of global pairs)
    _, near = tree.query(sample[i1], k=min(32, len(sample)), distance_upper_bound=reach)
    pick = near[np.arange(DRAWS), rng.integers(1, near.shape[1], size=DRAWS)]
    ok = pick < len(sample)
    i1, i2 = i1[ok], pick[ok]
    p1, n1, p2, n2 = sample[i1], normals[i1], sample[i2], normals[i2]
    tol = 3 * eps
    if kind == "sphere":
        c, r, miss = _spheres(p1, n1, p2, n2)
        a = np.zeros_like(c)
        good = miss < np.maximum(tol, 0.1 * r)
    else:
        c, a, r, miss, sin = _cylinders(p1, n1, p2, n2)
        good = (miss < np.maximum(tol, 0.1 * r)) & (sin > 0.2)
    good &= np.isfinite(r) & (r >= r_lo) & (r <= r_hi) & (r > 2 * tol)
    if not good.any():
        return []
    c, a, r = c[good], a[good], r[good]
    # scored on half the sample first, the best RESCORE again on all of it
    few = rng.choice(len(sample), size=min(len(sample), SAMPLE // 2), replace=False)
    first, fbg = _support(kind, sample[few], normals[few], c, a, r, tol, background=True)
    top = np.argsort(-(first - 2 * fbg - 5 * np.sqrt(fbg)))[:RESCORE]  # by how far they stand out of their background
    c, a, r = c[top], a[top], r[top]
    sup, bg = _support(kind, sample, normals, c, a, r, tol, background=True)
    sup = np.where(sup >= 2 * bg + 5 * np.sqrt(bg), sup, 0)  # a wall seen as a huge sphere does not stand out
    out: list[Region] = []
    for h in np.argsort(-sup):
        if sup[h] < MIN_SUPPORT or len(out) == REGIONS:
            break
        v = points - c[h]
        if kind == "cylinder":
            v = v - (v @ a[h])[:, None] * a[h]
        d = np.abs(np.linalg.norm(v, axis=1) - r[h])
        inl = d < tol
        if kind == "cylinder" and inl.any():  # the tube's extent along its axis: its inliers'
            s = (points - c[h]) @ a[h]
            lo_s, hi_s = np.percentile(s[inl], [1, 99])
            inl &= (s >= lo_s) & (s <= hi_s)
            keep = (d < tol + MARGIN * r[h]) & (s >= lo_s - MARGIN * r[h]) & (s <= hi_s + MARGIN * r[h])
        else:
            keep = d < tol + MARGIN * r[h]
        if inl.sum() < MIN_SUPPORT or plane_piece(points, inl, tol) is not None:
            continue  # too few, or a piece of a larger plane (a wall seen as a huge sphere)
        if any(np.count_nonzero(inl & q.inliers) > 0.5 * inl.sum() for q in out):
            continue  # mostly a region already taken: the same object again
        out.append(Region(kind, int(sup[h]), float(r[h]), points[keep], inl))
    return out


AGREE = 0.3  # a candidate whose inliers' normals agree with its surface's for under this share of them is accidental
CENTRAL = 0.55  # ... as is one with under this share of its inliers within a third of the inlier distance
AGREE_RULE = (f"the polished candidates of a model of one curved primitive are judged before the objective picks "
              f"one: it is accidental when its inliers' normals (at the noise estimate's scale) lie within ~37 deg of "
              f"its own for under {AGREE:.0%} of them (0 where its normals there turn less than a 12 deg cap's: a "
              f"wall seen as a huge sphere), when they are no more than 2 b + 5 sqrt(b), b the points 1 to 4 inlier "
              f"distances out / 3, or when they lie on planes of the scan; and it ranks below the others when under "
              f"{CENTRAL:.0%} of them lie within a third of the inlier distance (Gaussian noise puts ~75% there, "
              f"bands of crossing surfaces ~33%, a real object that is no ideal shape in between). The lowest "
              f"objective among those that pass wins; where none passes, the lowest of all, reported when it failed "
              f"one of the first three")


def model_normals(problem, theta, pts: np.ndarray, h: float) -> np.ndarray:
    """(m, 3) unit directions of the model's distance gradient at pts (central differences of the
    squared distance, exact for a plane: 2 d grad d)."""
    from genfit.fit.objective import sqdistances
    off = np.concatenate([np.eye(3), -np.eye(3)]) * h
    d2 = sqdistances(problem, theta, (pts[None, :, :] + off[:, None, :]).reshape(-1, 3)).reshape(6, -1)
    g = (d2[:3] - d2[3:]).T
    return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)


def agreement(problem, theta, points: np.ndarray, inliers: np.ndarray, threshold: float, neighbours: int, rng,
              most: int = 2000) -> float:
    """Share of the candidate's inliers (bool over `points`; at most `most` of them) whose data
    normal lies within ~37 deg of the model's surface normal there. 1 when it has none."""
    near = points[inliers]
    if len(near) < 3:
        return 1.0
    if len(near) > most:
        near = near[rng.choice(len(near), most, replace=False)]
    data = normals_at(points, near, neighbours, rng)
    model = model_normals(problem, theta, near, threshold)
    if flat(model):  # its inliers lie where it is all but flat: no curved surface is seen
        return 0.0
    return float(np.mean(np.abs(np.einsum("ij,ij->i", data, model)) > 0.8))


def flat(normals: np.ndarray) -> bool:
    """Whether unit normals (m, 3), whatever their signs, turn too little for a curved surface to
    show: the largest eigenvalue of their mean outer product above FLAT (1 for a plane; a
    sphere's cap of half-angle 12 deg gives ~0.985, a hemisphere ~0.5)."""
    if len(normals) < 3:
        return True
    return bool(np.linalg.eigvalsh(normals.T @ normals / len(normals))[-1] > FLAT)


def stands_out(problem, theta, points: np.ndarray, threshold: float, d2: np.ndarray | None = None) -> bool:
    """Whether the candidate's inliers among `points` exceed 2 b + 5 sqrt(b), b its background:
    the points 1 to 4 inlier distances from its surface, / 3 (fit.auto.AUTO_RULE's background).
    A surface crossed at a shallow angle fills the background band as densely as the inlier band.
    d2: the points' squared distances to it, where known."""
    from genfit.fit.objective import sqdistances
    d2 = sqdistances(problem, theta, points) if d2 is None else d2
    n_in = int(np.count_nonzero(d2 < threshold * threshold))
    b = np.count_nonzero((d2 >= threshold * threshold) & (d2 < 16 * threshold * threshold)) / 3
    return n_in >= max(MIN_SUPPORT, 2 * b + 5 * np.sqrt(b))


def self_check(problem, thetas, values, points: np.ndarray, threshold: float, neighbours: int):
    """(index of the winner, its normal agreement, why it is doubtful or None) among polished
    candidates, by AGREE_RULE."""
    from genfit.fit.objective import sqdistances
    whys = []  # (share, why it fails, whether that makes a winner doubtful)
    rng = np.random.default_rng(0)  # the checks' own draws: judging candidates must not move the search's stream
    for t in thetas:
        d2 = sqdistances(problem, t, points)
        inl = d2 < threshold * threshold
        share = agreement(problem, t, points, inl, threshold, neighbours, rng)
        central = float(np.mean(d2[inl] < (threshold / 3) ** 2)) if inl.any() else 0.0
        hard = [f"its normals agree with the data's at {share:.0%} of its inliers" if share < AGREE else None,
                "it does not stand out of the points around it" if not stands_out(problem, t, points, threshold, d2)
                else None,
                "its inliers lie on planes of the scan" if plane_pieces(points, inl, threshold, rng) is not None else None]
        hard = [h for h in hard if h]
        soft = f"only {central:.0%} of its inliers lie within a third of the inlier distance" if central < CENTRAL else None
        whys.append((share, hard[0] if hard else soft, bool(hard)))
    ok = [why is None for _, why, _ in whys]
    v = np.where(ok, values, np.inf) if any(ok) else np.asarray(values, float)
    k = int(np.argmin(v))
    # a real object that is no ideal shape (a mug: 0.28 mm about its cylinder where the table's noise
    # is 0.17 mm) fills its inlier band as evenly as crossing surfaces do: that ranks, it does not warn
    return k, whys[k][0], whys[k][1] if whys[k][2] else None


def region_bounds(problem, reg: Region) -> tuple[np.ndarray, np.ndarray]:
    """The problem's bounds with every parameter that locates the object (a centre, a base:
    its declared range reads the scan's coordinates) narrowed to the region's box grown by 1.5x
    the drawn radius: the model's search on a region of 300 points must not range over the room."""
    lo, hi = (b.copy() for b in problem.spec.bounds())
    box_lo = reg.points.min(axis=0) - 1.5 * reg.radius
    box_hi = reg.points.max(axis=0) + 1.5 * reg.radius
    k = 0
    for p in problem.spec.free:
        if p.located and p.type in ("vec2", "vec3"):
            s = slice(k, k + p.size)
            nlo, nhi = np.maximum(lo[s], box_lo[:p.size]), np.minimum(hi[s], box_hi[:p.size])
            if np.all(nlo < nhi):
                lo[s], hi[s] = nlo, nhi
        k += p.size
    return lo, hi
