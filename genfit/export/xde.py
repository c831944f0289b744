"""A fit result as an OCCT XDE (XCAF) document: the one CAD model that STEP and glTF are written from.

Root assembly `<Model>_fit` > one sub-assembly per instance (`Column_Row_0`) > one product per
part, named by its path (`ColumnRow_0/column[3]`), carrying `attributes.part_attributes` as
`TDataStd_NamedData` (strings, reals, integers). The document's length unit is the metre.
build123d has no public API for named data (FIELD_NOTES), so this module talks to OCP directly.
"""
from __future__ import annotations

from dataclasses import dataclass

from genfit.compiler.cad import part_shape
from genfit.export.attributes import Value, instance_attributes, part_attributes
from genfit.result import FitResult


@dataclass
class XdeDocument:
    doc: object           # OCP TDocStd_Document
    shape_tool: object    # OCP XCAFDoc_ShapeTool
    part_labels: list     # TDF_Label of each part's product, in result order
    root: object          # TDF_Label of the root assembly


def _es(s: str):
    from OCP.TCollection import TCollection_ExtendedString
    return TCollection_ExtendedString(s)


def set_named_data(label, attrs: dict[str, Value]) -> None:
    from OCP.TDataStd import TDataStd_NamedData
    nd = TDataStd_NamedData.Set_s(label)
    for k, v in attrs.items():
        if isinstance(v, bool) or isinstance(v, int):
            nd.SetInteger(_es(k), int(v))
        elif isinstance(v, float):
            nd.SetReal(_es(k), v)
        else:
            nd.SetString(_es(k), _es(str(v)))


def _name(label, text: str) -> None:
    from OCP.TDataStd import TDataStd_Name
    TDataStd_Name.Set_s(label, _es(text))


def quiet_occt() -> None:
    """OCCT's translators print statistics to stdout, which would corrupt `--json` output."""
    from OCP.Message import Message, Message_Gravity
    for printer in Message.DefaultMessenger_s().Printers():
        printer.SetTraceLevel(Message_Gravity.Message_Fail)


def build_document(result: FitResult, plane_size: float = 2.0) -> XdeDocument:
    from OCP.TDocStd import TDocStd_Document
    from OCP.TopLoc import TopLoc_Location
    from OCP.XCAFDoc import XCAFDoc_DocumentTool

    quiet_occt()
    doc = TDocStd_Document(_es("XmlOcaf"))
    XCAFDoc_DocumentTool.SetLengthUnit_s(doc, 1.0)  # metres: what result.json holds
    st = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    root = st.NewShape()
    _name(root, (result.model.get("name") or "genfit") + "_fit")
    set_named_data(root, {"model": str(result.model.get("name", "")), "scan.sha256": str(result.cloud.get("sha256", "")),
                          "genfit.version": str(result.genfit)})
    labels = []
    for inst in result.instances:
        sub = st.NewShape()
        _name(sub, inst.id)
        set_named_data(sub, instance_attributes(result, inst))
        for part in inst.parts:
            shape = part_shape(part["primitive"], plane_size=plane_size).wrapped
            # the product holds the shape at the origin; its placement goes on the component
            # (XCAF drops a located shape's location from the product)
            lab = st.AddShape(shape.Located(TopLoc_Location()), False)
            _name(lab, part["label"])
            set_named_data(lab, part_attributes(result, inst, part))
            comp = st.AddComponent(sub, lab, shape.Location())
            _name(comp, part["label"])
            labels.append(lab)
        comp = st.AddComponent(root, sub, TopLoc_Location())
        _name(comp, inst.id)
    st.UpdateAssemblies()
    return XdeDocument(doc, st, labels, root)


def read_named_data(label, keys) -> dict[str, Value]:
    """The named data on a label under the given keys (OCP cannot list a map's keys)."""
    from OCP.TDataStd import TDataStd_NamedData
    nd = TDataStd_NamedData()
    out: dict[str, Value] = {}
    if not label.FindAttribute(TDataStd_NamedData.GetID_s(), nd):
        return out
    for k in keys:
        e = _es(k)
        if nd.HasString(e):
            out[k] = nd.GetString(e).ToExtString()
        elif nd.HasReal(e):
            out[k] = float(nd.GetReal(e))
        elif nd.HasInteger(e):
            out[k] = int(nd.GetInteger(e))
    return out
