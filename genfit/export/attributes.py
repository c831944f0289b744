"""What every exported part says about itself: one flat, typed dictionary per part, the same in
STEP (XDE named data), glTF (node extras), IFC (the Genfit_FitResult property set) and JSON-LD.

Keys: `label`, `class`, `model`, `instance`, `param.NAME` (a vector: `param.NAME[i]`),
`stderr.NAME`, `fit.rms_m`, `fit.inliers`, `fit.score`, `fit.objective`, `fit.noise_m`,
`scan.sha256`, `scan.file`, `genfit.version`. Lengths in metres, angles in radians. A value the
fit could not determine (a standard error of None) is absent rather than NaN.
"""
from __future__ import annotations

from pathlib import Path

from genfit.result import FitResult, Instance

Value = str | float | int


def _flat(prefix: str, name: str, v) -> dict[str, Value]:
    """A value or vector as typed entries; an undetermined one (None: a standard error the data
    do not fix) is left out, since STEP, IFC and JSON have no valid NaN."""
    if isinstance(v, list):
        return {f"{prefix}.{name}[{i}]": float(x) for i, x in enumerate(v) if x is not None}
    if isinstance(v, bool):
        return {f"{prefix}.{name}": int(v)}
    if isinstance(v, int):
        return {f"{prefix}.{name}": v}
    return {} if v is None else {f"{prefix}.{name}": float(v)}


def instance_attributes(result: FitResult, inst: Instance) -> dict[str, Value]:
    out: dict[str, Value] = {"model": str(result.model.get("name", "")), "instance": inst.id}
    for k, v in inst.params.items():
        out.update(_flat("param", k, v))
    for k, v in inst.stderr.items():
        out.update(_flat("stderr", k, v))
    out.update({**({"fit.rms_m": float(inst.rms)} if inst.rms is not None else {}),
                "fit.inliers": int(inst.inliers), "fit.score": float(inst.score),
                "fit.objective": str(result.objective.get("type", "")),
                **({"fit.noise_m": float(result.objective["noise"])} if result.objective.get("noise") else {}),
                "scan.sha256": str(result.cloud.get("sha256", "")),
                "scan.file": Path(str(result.cloud.get("path", ""))).name,
                "genfit.version": str(result.genfit)})
    return out


def part_attributes(result: FitResult, inst: Instance, part: dict) -> dict[str, Value]:
    return {"label": part["label"], "class": part.get("class") or "", **instance_attributes(result, inst)}
