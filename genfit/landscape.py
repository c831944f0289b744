"""`genfit landscape`: the objective around a fitted optimum, as paper 2's sensitivity plots.

One parameter gives a curve (paper 2's figures 6, 7, 9: e against an offset, against w or h),
two give a map. The range is +-span standard errors of each parameter (from result.json), or
+-5% of its bounds where the standard error is unknown or zero. The metric is the result's own
(data-to-model: paper 1's robust objective at the fit's sigma; model-to-data: the mean distance
from the template's samples to the region), unless --metric says otherwise. Values are written
beside the PNG as JSON (axis values, objective), so the figure can be redrawn or checked.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from genfit.diagnostics import UsageError
from genfit.result import write_atomic

_COMP = re.compile(r"^([A-Za-z_][A-Za-z0-9_.]*)(?:\[(\d+)\])?$")


def resolve_axis(spec, name: str) -> tuple[int, str, str, float]:
    """'w' or 'place[1]' -> (index into theta, label, unit label, factor SI -> unit label)."""
    m = _COMP.match(name.strip())
    if not m:
        raise UsageError("expected NAME or NAME[K]", field=f"--param {name}")
    base, comp = m.group(1), m.group(2)
    k = 0
    for p in spec.free:
        if p.name == base:
            if p.size > 1 and comp is None:
                raise UsageError(f"'{base}' has {p.size} components: say which, e.g. {base}[0]",
                                 field=f"--param {name}")
            c = int(comp or 0)
            if c >= p.size:
                raise UsageError(f"'{base}' has components 0 .. {p.size - 1}", field=f"--param {name}")
            angle = p.type == "angle" or (p.type == "pose" and c >= 3)
            length = p.type in ("length", "vec2", "vec3") or (p.type == "pose" and c < 3)
            unit, f = ("deg", 180 / np.pi) if angle else ("mm", 1000.0) if length else ("", 1.0)
            return k + c, name.strip(), unit, f
        k += p.size
    names = [p.name for p in spec.free]
    if any(p.name == base for p in spec.params):
        raise UsageError(f"'{base}' is fixed in this fit, not a free parameter", field=f"--param {name}")
    raise UsageError(f"the model has no free parameter '{base}'", field=f"--param {name}",
                     hint="free parameters: " + ", ".join(names))


def theta_of(spec, params: dict) -> np.ndarray:
    """result.json's instance params -> theta (the free components, in order)."""
    out = []
    for p in spec.free:
        if p.name not in params:
            raise UsageError(f"result.json has no value for '{p.name}': was it fitted with this model?",
                             field="--result")
        out += list(np.atleast_1d(np.asarray(params[p.name], float)))
    return np.asarray(out, float)


def stderr_of(spec, stderr: dict) -> np.ndarray:
    out = []
    for p in spec.free:
        v = stderr.get(p.name)
        vals = np.atleast_1d(np.asarray([np.nan if x is None else x for x in np.atleast_1d(v)] if v is not None
                                        else [np.nan] * p.size, float))
        out += list(np.broadcast_to(vals, (p.size,)))
    return np.asarray(out, float)


def landscape(objective, theta: np.ndarray, axes: list[tuple[int, str, str, float]], se: np.ndarray,
              lo: np.ndarray, hi: np.ndarray, span: float, steps: int) -> dict:
    """Objective on a line or grid through theta; objective: (thetas (m, dim)) -> (m,)."""
    grids = []
    for idx, _, _, _ in axes:
        half = span * se[idx] if np.isfinite(se[idx]) and se[idx] > 0 else 0.05 * (hi[idx] - lo[idx])
        grids.append(np.clip(theta[idx] + np.linspace(-half, half, steps), lo[idx], hi[idx]))
    mesh = np.meshgrid(*grids, indexing="ij")
    cands = np.repeat(theta[None], mesh[0].size, axis=0)
    for (idx, _, _, _), g in zip(axes, mesh):
        cands[:, idx] = g.reshape(-1)
    vals = np.asarray(objective(cands), float).reshape(mesh[0].shape)
    return {"axes": [{"param": lab, "unit": unit, "values": (g * f).tolist(), "optimum": float(theta[i] * f)}
                     for (i, lab, unit, f), g in zip(axes, grids)],
            "objective": vals.tolist()}


def plot(data: dict, ylabel: str, path: Path, title: str) -> Path:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise UsageError("genfit landscape draws with matplotlib, which is not installed", field="landscape",
                         hint="pip install 'genfit[plot]'") from None
    ax_info = data["axes"]
    z = np.asarray(data["objective"])
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=120)
    lab = [f"{a['param']} ({a['unit']})" if a["unit"] else a["param"] for a in ax_info]
    if len(ax_info) == 1:
        ax.plot(ax_info[0]["values"], z, "-", color="#1f5fa8", lw=1.6)
        ax.axvline(ax_info[0]["optimum"], color="#c0392b", ls="--", lw=1, label="fitted value")
        ax.set_xlabel(lab[0])
        ax.set_ylabel(ylabel)
        ax.legend(loc="best", fontsize=8)
    else:
        x, y = ax_info[0]["values"], ax_info[1]["values"]
        im = ax.contourf(x, y, z.T, levels=24, cmap="viridis")
        fig.colorbar(im, ax=ax, label=ylabel)
        ax.plot([ax_info[0]["optimum"]], [ax_info[1]["optimum"]], "r+", ms=12, mew=2, label="fitted value")
        ax.set_xlabel(lab[0])
        ax.set_ylabel(lab[1])
        ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    import io
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    write_atomic(path, buf.getvalue())
    return path


def write_landscape(data: dict, path: Path, ylabel: str, title: str) -> list[Path]:
    png = plot(data, ylabel, path, title)
    js = path.with_suffix(".json")
    write_atomic(js, json.dumps({**data, "ylabel": ylabel, "title": title}, indent=1).encode())
    return [png, js]
