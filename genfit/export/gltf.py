"""glTF 2.0 binary (.glb): the XDE document tessellated, each part a node named by its path with
its attributes (attributes.part_attributes) in the node's `extras`. genfit's frame is Z-up; glTF
is Y-up, so OCCT's writer converts (a viewer shows the scan's vertical as up)."""
from __future__ import annotations

from pathlib import Path

from genfit.export.xde import build_document
from genfit.result import FitResult, atomic_output


def _deflection(result: FitResult) -> float:
    """Chordal tolerance: 1/500 of the parts' overall size, at least 0.1 mm."""
    import numpy as np
    pts = []
    for inst in result.instances:
        for p in inst.parts:
            for k in ("base", "center", "point"):
                if k in p["primitive"]:
                    pts.append(p["primitive"][k])
    if len(pts) < 2:
        return 0.002
    ext = np.ptp(np.asarray(pts, float), axis=0)
    return max(float(np.linalg.norm(ext)) / 500, 1e-4)


def write_gltf(result: FitResult, path: Path, plane_size: float = 2.0) -> Path:
    from OCP.BRepMesh import BRepMesh_IncrementalMesh
    from OCP.Message import Message_ProgressRange
    from OCP.RWGltf import RWGltf_CafWriter
    from OCP.RWMesh import RWMesh_CoordinateSystem
    from OCP.TCollection import TCollection_AsciiString
    from OCP.collections import IndexedDataMap_TCollection_AsciiString_TCollection_AsciiString as FileInfo

    xde = build_document(result, plane_size)
    tol = _deflection(result)
    for lab in xde.part_labels:
        BRepMesh_IncrementalMesh(xde.shape_tool.GetShape_s(lab), tol, False, 0.3, False)
    path = Path(path)
    with atomic_output(path, ".glb") as tmp:
        writer = RWGltf_CafWriter(TCollection_AsciiString(tmp), True)
        conv = writer.ChangeCoordinateSystemConverter()
        conv.SetInputLengthUnit(1.0)
        conv.SetInputCoordinateSystem(RWMesh_CoordinateSystem.RWMesh_CoordinateSystem_Zup)
        info = FileInfo()
        info.Add(TCollection_AsciiString("generator"), TCollection_AsciiString(f"genfit {result.genfit}"))
        if not writer.Perform(xde.doc, info, Message_ProgressRange()):
            raise OSError(f"glTF writer failed for {path}")
    return path
