"""IFC4 export (ifcopenshell, the `ifc` extra): the fitted parts as building elements of a
project > site > building > storey, lengths in metres (IFC's default unit is the millimetre).

`class` from the .gm maps to IFC entities: Column -> IfcColumn (extruded circle profile);
a model of class Stair -> IfcStair aggregating one IfcStairFlight (Pset_StairCommon with
NumberOfRiser, NumberOfTreads, RiserHeight, TreadLength); Slab/Platform -> IfcSlab (extruded
rectangle); anything else -> IfcBuildingElementProxy. Other multi-part instances become an
IfcElementAssembly. Every element carries `Genfit_FitResult` (attributes.part_attributes) and
the standard set of its entity; curved or freeform parts go in tessellated (IfcPolygonalFaceSet).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from genfit.diagnostics import UsageError
from genfit.export.attributes import part_attributes, instance_attributes
from genfit.result import FitResult, write_atomic

ENTITY = {"Column": "IfcColumn", "Slab": "IfcSlab", "Platform": "IfcSlab"}
STAIR_PARTS = ("StairTread", "StairRiser", "StairStep")


def _api():
    try:
        import ifcopenshell
        import ifcopenshell.api
    except ImportError:
        raise UsageError("IFC export needs ifcopenshell", field="--to ifc",
                         hint="pip install 'genfit[ifc]' (or pip install ifcopenshell)") from None
    return ifcopenshell, ifcopenshell.api.run


def _matrix(R, t) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = R, t
    return m


def _clean(attrs: dict) -> dict:
    """IFC has no NaN; long labels are cut to IfcLabel's 255 characters."""
    out = {}
    for k, v in attrs.items():
        if isinstance(v, float) and not math.isfinite(v):
            continue
        out[k] = v[:255] if isinstance(v, str) else v
    return out


def _tessellated(run, f, body, primitive, plane_size, tol):
    from genfit.compiler.cad import part_shape
    shape = part_shape(primitive, plane_size=plane_size)
    verts, tris = shape.tessellate(tol)
    v = [[float(p.X), float(p.Y), float(p.Z)] for p in verts]
    return run("geometry.add_mesh_representation", f, context=body, vertices=[v],
               faces=[[list(map(int, t)) for t in tris]])


def _body(run, f, body, part, plane_size, tol):
    """(representation, placement matrix) of one part: analytic extrusions where IFC has them."""
    from genfit.compiler.canonical import from_json
    kind, R, t, p = from_json(part["primitive"])
    if kind == "cylinder":
        prof = f.createIfcCircleProfileDef("AREA", None, None, float(p[0]))
        return run("geometry.add_profile_representation", f, context=body, profile=prof, depth=float(p[1])), _matrix(R, t)
    if kind == "box":
        prof = f.createIfcRectangleProfileDef("AREA", None, None, float(p[0]), float(p[1]))
        return (run("geometry.add_profile_representation", f, context=body, profile=prof, depth=float(p[2])),
                _matrix(R, t - R[:, 2] * p[2] / 2))
    return _tessellated(run, f, body, part["primitive"], plane_size, tol), np.eye(4)


def _element(run, f, body, cls_ifc, name, placement, rep, attrs, pset_std=None):
    el = run("root.create_entity", f, ifc_class=cls_ifc, name=name)
    if rep is not None:
        run("geometry.assign_representation", f, product=el, representation=rep)
    run("geometry.edit_object_placement", f, product=el, matrix=placement)
    if pset_std:
        name_std, props = pset_std
        ps = run("pset.add_pset", f, product=el, name=name_std)
        run("pset.edit_pset", f, pset=ps, properties=props)
    ps = run("pset.add_pset", f, product=el, name="Genfit_FitResult")
    run("pset.edit_pset", f, pset=ps, properties=_clean(attrs))
    return el


def _stair_numbers(parts) -> dict:
    risers = [p for p in parts if p.get("class") == "StairRiser"]
    treads = [p for p in parts if p.get("class") == "StairTread"]
    out = {"NumberOfRiser": len(risers), "NumberOfTreads": len(treads)}
    if risers and risers[0]["primitive"]["type"] == "rectangle":
        out["RiserHeight"] = float(risers[0]["primitive"]["size"][1])
    if treads and treads[0]["primitive"]["type"] == "rectangle":
        out["TreadLength"] = float(treads[0]["primitive"]["size"][0])
    return out


def ifc_file(result: FitResult, plane_size: float = 2.0):
    ifcopenshell, run = _api()
    f = run("project.create_file", version="IFC4")
    project = run("root.create_entity", f, ifc_class="IfcProject", name=f"genfit: {result.model.get('name', '')}")
    run("unit.assign_unit", f, length={"is_metric": True, "raw": "METERS"})
    model = run("context.add_context", f, context_type="Model")
    body = run("context.add_context", f, context_type="Model", context_identifier="Body", target_view="MODEL_VIEW",
               parent=model)
    site = run("root.create_entity", f, ifc_class="IfcSite", name="Site")
    building = run("root.create_entity", f, ifc_class="IfcBuilding", name="Building")
    storey = run("root.create_entity", f, ifc_class="IfcBuildingStorey", name="Scan")
    run("aggregate.assign_object", f, products=[site], relating_object=project)
    run("aggregate.assign_object", f, products=[building], relating_object=site)
    run("aggregate.assign_object", f, products=[storey], relating_object=building)
    tol = 0.002
    for inst in result.instances:
        iattrs = instance_attributes(result, inst)
        if result.model.get("class") == "Stair" or all(p.get("class") in STAIR_PARTS for p in inst.parts):
            nums = _stair_numbers(inst.parts)
            stair = _element(run, f, body, "IfcStair", inst.id, np.eye(4), None, iattrs,
                             ("Pset_StairCommon", {"Reference": inst.id, **nums}))
            meshes = [_tessellated(run, f, body, p["primitive"], plane_size, tol) for p in inst.parts]
            items = [it for m in meshes for it in m.Items]
            rep = f.createIfcShapeRepresentation(body, "Body", "Tessellation", items)
            flight = _element(run, f, body, "IfcStairFlight", f"{inst.id}/flight", np.eye(4), rep, iattrs,
                              ("Pset_StairFlightCommon", {"Reference": f"{inst.id}/flight", **nums}))
            run("aggregate.assign_object", f, products=[flight], relating_object=stair)
            run("spatial.assign_container", f, products=[stair], relating_structure=storey)
            continue
        els = []
        for part in inst.parts:
            cls = part.get("class") or ""
            ifc_cls = ENTITY.get(cls, "IfcBuildingElementProxy")
            rep, placement = _body(run, f, body, part, plane_size, tol)
            std = {"IfcColumn": "Pset_ColumnCommon", "IfcSlab": "Pset_SlabCommon",
                   "IfcBuildingElementProxy": "Pset_BuildingElementProxyCommon"}[ifc_cls]
            el = _element(run, f, body, ifc_cls, part["label"], placement, rep, part_attributes(result, inst, part),
                          (std, {"Reference": part["label"]}))
            if ifc_cls == "IfcSlab":
                el.PredefinedType = "BASESLAB" if cls == "Platform" else "FLOOR"
            els.append(el)
        if len(els) > 1:
            asm = _element(run, f, body, "IfcElementAssembly", inst.id, np.eye(4), None, iattrs)
            run("aggregate.assign_object", f, products=els, relating_object=asm)
            run("spatial.assign_container", f, products=[asm], relating_structure=storey)
        elif els:
            run("spatial.assign_container", f, products=els, relating_structure=storey)
    return f


def write_ifc(result: FitResult, path: Path, plane_size: float = 2.0) -> Path:
    f = ifc_file(result, plane_size)
    write_atomic(Path(path), f.to_string().encode())
    return Path(path)
