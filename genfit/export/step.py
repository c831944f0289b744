"""STEP export (AP242): one assembly, each part a product named by its path (ColumnRow_0/column[3])
with its attributes as STEP properties (XDE named data in metadata mode), lengths in metres."""
from __future__ import annotations

from pathlib import Path

from genfit.export.xde import build_document
from genfit.result import FitResult, atomic_output


def write_step(result: FitResult, path: Path, plane_size: float = 2.0) -> Path:
    """Write result's parts as a STEP assembly (atomically). Returns the path."""
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.Interface import Interface_Static
    from OCP.STEPCAFControl import STEPCAFControl_Writer
    from OCP.STEPControl import STEPControl_StepModelType

    xde = build_document(result, plane_size)
    writer = STEPCAFControl_Writer()  # its constructor resets the static settings: set them after
    Interface_Static.SetCVal_s("write.step.unit", "M")
    Interface_Static.SetCVal_s("write.step.schema", "AP242DIS")
    Interface_Static.SetCVal_s("write.step.product.name", (result.model.get("name") or "genfit") + "_fit")
    writer.SetNameMode(True)
    writer.SetMetadataMode(True)
    path = Path(path)
    with atomic_output(path, ".step") as tmp:
        if not writer.Transfer(xde.doc, STEPControl_StepModelType.STEPControl_AsIs):
            raise OSError(f"STEP transfer failed for {path}")
        if writer.Write(tmp) != IFSelect_ReturnStatus.IFSelect_RetDone:
            raise OSError(f"STEP writer failed for {path}")
    return path


def read_step(path: Path) -> list[dict]:
    """Read a STEP file back with OCP's XDE reader: [{name, attributes, assembly}] per label, in
    file order (tests, and users checking what a CAD tool will see)."""
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.STEPCAFControl import STEPCAFControl_Reader
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDF import TDF_ChildIterator
    from OCP.TDataStd import TDataStd_Name
    from OCP.TDocStd import TDocStd_Document
    from OCP.XCAFDoc import XCAFDoc_DocumentTool

    import re

    from genfit.export.xde import read_named_data
    keys = sorted(set(re.findall(r"PROPERTY_DEFINITION\('([^']*)'", Path(path).read_text(errors="replace"))))
    reader = STEPCAFControl_Reader()
    reader.SetNameMode(True)
    reader.SetMetaMode(True)
    if reader.ReadFile(str(path)) != IFSelect_ReturnStatus.IFSelect_RetDone:
        raise OSError(f"cannot read STEP file {path}")
    doc = TDocStd_Document(TCollection_ExtendedString("XmlOcaf"))
    if not reader.Transfer(doc):
        raise OSError(f"cannot transfer STEP file {path}")
    st = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    out = []
    it = TDF_ChildIterator(st.Label(), False)
    while it.More():
        lab = it.Value()
        name = TDataStd_Name()
        out.append({"name": name.Get().ToExtString() if lab.FindAttribute(TDataStd_Name.GetID_s(), name) else None,
                    "attributes": read_named_data(lab, keys), "assembly": bool(st.IsAssembly_s(lab)),
                    "shape": st.GetShape_s(lab)})
        it.Next()
    return out
