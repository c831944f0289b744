"""STEP export: one assembly, each part a product named by its path (ColumnRow_0/column[3])."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from genfit.compiler.cad import part_shape
from genfit.result import FitResult


def write_step(result: FitResult, path: Path, plane_size: float = 2.0) -> Path:
    """Write result's parts as a STEP assembly (atomically). Returns the path."""
    from build123d import Compound, export_step

    children = []
    for inst in result.instances:
        kids = []
        for part in inst.parts:
            shape = part_shape(part["primitive"], plane_size=plane_size)
            shape.label = part["label"]
            kids.append(shape)
        if kids:
            asm = Compound(children=kids)
            asm.label = inst.id
            children.append(asm)
    root = Compound(children=children)
    root.label = (result.model.get("name") or "genfit") + "_fit"
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".step", dir=path.parent)
    os.close(fd)
    try:
        if not export_step(root, tmp):
            raise OSError(f"STEP writer failed for {path}")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
