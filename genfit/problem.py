"""ParamSpec and FitProblem: the seam between the compiler and the fitter.

The fitter only sees a flat vector `theta` of the free parameter components (SI units: m, rad),
bounds, integer flags and closures; it knows nothing of the language.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from genfit.cloud import bbox


@dataclass(frozen=True)
class ScanInfo:
    """What scan-relative bounds (scan.xy, scan.zmin, ...) refer to: the cloud's box, in metres."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    @property
    def center(self) -> np.ndarray:
        return (np.asarray(self.lo) + np.asarray(self.hi)) / 2

    @property
    def diag(self) -> float:
        return float(np.linalg.norm(np.asarray(self.hi) - np.asarray(self.lo)))

    @staticmethod
    def of(points: np.ndarray) -> "ScanInfo":
        lo, hi = bbox(points)
        return ScanInfo(tuple(float(v) for v in lo), tuple(float(v) for v in hi))


@dataclass(frozen=True)
class Param:
    """One model parameter. Vectors have size 2 or 3; all numbers are SI."""

    name: str
    type: str  # real length angle int bool vec2 vec3
    size: int
    lo: np.ndarray | None
    hi: np.ndarray | None
    fixed: np.ndarray | None  # set: not a fit variable
    default: np.ndarray | None = None
    placed: bool = False      # its declared range or value reads the scan (scan.xy, scan.zmin ...): it places the object
    located: bool = False     # ... reads the scan's coordinates (scan.box, scan.xy, scan.zmin), not only its size (scan.diag)

    @property
    def free(self) -> bool:
        return self.fixed is None and self.lo is not None

    @property
    def integer(self) -> bool:
        return self.type == "int"

    @property
    def unit(self) -> str:
        return {"length": "m", "vec2": "m", "vec3": "m", "angle": "rad", "pose": "m, m, m, rad, rad, rad"}.get(self.type, "")


@dataclass(frozen=True)
class ParamSpec:
    params: tuple[Param, ...]

    @property
    def free(self) -> tuple[Param, ...]:
        return tuple(p for p in self.params if p.free)

    @property
    def dim(self) -> int:
        return sum(p.size for p in self.free)

    def names(self) -> list[str]:
        """Names of theta's components: 'radius', 'first[0]', 'first[1]', ..."""
        out = []
        for p in self.free:
            out += [p.name] if p.size == 1 else [f"{p.name}[{k}]" for k in range(p.size)]
        return out

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.concatenate([p.lo for p in self.free]) if self.free else np.zeros(0)
        hi = np.concatenate([p.hi for p in self.free]) if self.free else np.zeros(0)
        return lo.astype(float), hi.astype(float)

    def sizes(self) -> list[int]:
        """Indices into theta of the free lengths whose declaration does not read the scan: sizes
        (a radius, a rise), which a scene's instances of one model often share; positions,
        angles and counts are not."""
        out, k = [], 0
        for p in self.free:
            if p.type == "length" and p.size == 1 and not p.placed:
                out.append(k)
            k += p.size
        return out

    def integrality(self) -> np.ndarray:
        return np.concatenate([[p.integer] * p.size for p in self.free]).astype(bool) \
            if self.free else np.zeros(0, bool)

    def unflatten(self, theta) -> dict[str, Any]:
        """theta (dim,) -> {name: value} for every parameter (fixed ones included)."""
        out, k = {}, 0
        for p in self.params:
            if p.free:
                v = theta[k:k + p.size]
                k += p.size
            elif p.fixed is not None:
                v = p.fixed
            else:
                v = p.default
            out[p.name] = v
        return out

    def to_user(self, theta) -> dict[str, Any]:
        """Plain JSON values (numbers or lists), integers rounded."""
        out = {}
        for name, v in self.unflatten(np.asarray(theta, float)).items():
            p = self.get(name)
            if v is None:
                continue
            a = np.asarray(v, float).reshape(-1)
            if p.type == "int":
                out[name] = int(round(float(a[0])))
            elif p.type == "bool":
                out[name] = bool(a[0])
            else:
                out[name] = float(a[0]) if p.size == 1 else [float(x) for x in a]
        return out

    def get(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)


@dataclass
class FitProblem:
    """A compiled model: parameters plus closures over theta (see DESIGN.md).

    Parameters and parts are in the cloud's own frame; `points` given to the distance closures are
    relative to `origin` (the re-centred cloud, see cloud.recentre).

    distance(theta, points) -> (n,) unsigned distance to the model surface (JAX, jit-able)
    sqdistance(theta, points) -> (n,) its square (smooth, what the objective uses)
    parts(theta) -> list of resolved parts (label, class, primitive dict), numpy
    sample(theta, n, rng) -> (points (n,3), normals (n,3)) on the surface
    """

    model: str
    source_ref: str
    spec: ParamSpec
    scan: ScanInfo | None
    sqdistance: Callable
    distance: Callable
    parts: Callable
    sample: Callable
    part_sqdistance: Callable  # (theta, points) -> (n_parts, n) squared distance per part
    part_labels: list[str] = field(default_factory=list)
    violation: Callable | None = None  # theta -> amount by which `require` constraints fail (>= 0)
    area: Callable | None = None  # theta -> total surface area of the active parts (m^2), JAX
    part_frames: Callable | None = None  # theta -> ((n_parts, 3) part origins, (n_parts,) active), JAX
    template: Callable | None = None  # (theta, n) -> (samples (m, 3), area weights (m,)), JAX: model-to-data
    feet: Callable | None = None  # (theta, points) -> (n_patches, n, 2) closest-point parameters on B-spline patches
    sqdistance_warm: Callable | None = None  # (theta, points, feet) -> (n,): sqdistance from those feet
    native: Callable | None = None  # terms -> compiler.native.Native or None (fit.objective.native_of)
    meta: dict[str, Any] = field(default_factory=dict)
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def surface_area(self, theta) -> float:
        """The active parts' surface area at theta (m^2; 0 without an area closure)."""
        return float(self.area(theta)) if self.area is not None else 0.0

    def bounds(self, theta) -> list[dict]:
        """Per-part axis-aligned boxes of the active parts at theta (for grid culling)."""
        from genfit.compiler.bounds import part_boxes  # lazy: numpy only
        return part_boxes(self.parts(theta))
