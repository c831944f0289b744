"""`genfit regularize --model result.json`: a fitted generative model as the reference surface.

Vertices within the fit's inlier threshold of a part's surface are projected onto it (the
closest point, from the gradient of the squared distance: q - grad(d^2) / 2), and the straight
edges of its boxes and rectangles are lines like those where two planes meet.
"""
from __future__ import annotations

import numpy as np

from genfit.result import FitResult


def _closest(kind, R, t, p, pts):
    from genfit.compiler.sdf import kernel
    from genfit.jaxcfg import jax, jnp
    f = kernel(kind)
    grad = jax.vmap(jax.grad(lambda q: f(jnp.asarray(p), q[None])[0]))
    q = (pts - t) @ R
    d2 = np.asarray(f(jnp.asarray(p), jnp.asarray(q)))
    g = np.asarray(grad(jnp.asarray(q)))
    return (q - g / 2) @ R.T + t, np.sqrt(d2)


def model_edges(parts) -> list[tuple[np.ndarray, np.ndarray]]:
    """Straight edges (a, b) of the box and rectangle parts, in world coordinates."""
    from genfit.compiler.canonical import from_json
    out = []
    for part in parts:
        kind, R, t, p = from_json(part["primitive"])
        if kind == "box":
            h = np.asarray(p[:3]) / 2
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
            for i in range(8):
                for j in range(i + 1, 8):
                    if np.sum(corners[i] != corners[j]) == 1:
                        out.append((corners[i] @ R.T + t, corners[j] @ R.T + t))
        elif kind == "rectangle":
            h = np.asarray(p[:2]) / 2
            c = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * h
            c3 = np.c_[c, np.zeros(4)] @ R.T + t
            out += [(c3[i], c3[(i + 1) % 4]) for i in range(4)]
    return out


def project_on_model(vertices: np.ndarray, result: FitResult, beta: float | None = None):
    """Returns (new vertices, figures)."""
    from genfit.compiler.canonical import from_json
    thr = float(result.objective.get("inlier_threshold") or 0.0)
    parts = [p for inst in result.instances for p in inst.parts]
    out = np.asarray(vertices, float).copy()
    best = np.full(len(out), np.inf)
    target = np.full_like(out, np.nan)
    for part in parts:
        kind, R, t, p = from_json(part["primitive"])
        c, d = _closest(kind, R, t, p, out)
        hit = (d < thr) & (d < best)
        target[hit], best[hit] = c[hit], d[hit]
    on = ~np.isnan(target[:, 0])
    out[on] = target[on]
    beta = thr if beta is None else beta
    snapped = 0
    for a, b in model_edges(parts):
        ab = b - a
        tt = np.clip((out - a) @ ab / (ab @ ab), 0, 1)
        foot = a + tt[:, None] * ab
        near = np.linalg.norm(out - foot, axis=1) < beta
        out[near] = foot[near]
        snapped += int(near.sum())
    return out, {"projected_on_model": int(on.sum()), "snapped_to_model_edges": snapped, "threshold_m": thr}
