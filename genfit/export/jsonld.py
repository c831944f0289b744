"""JSON-LD provenance sidecar: CIDOC-CRM for the objects, CRMdig and PROV-O for scan -> fit -> CAD.

Graph, for a digital library's catalogue:
- each fitted part an `crm:E22_Human-Made_Object` (typed by its .gm class through `crm:P2_has_type`),
  with one `crm:E54_Dimension` per scalar parameter of its instance (`crm:P90_has_value`, lower and
  upper limits at -+2 standard errors, unit as a QUDT IRI) and its fit residual (`genfit:rms`);
- the scan and each written CAD file `crmdig:D9_Data_Object` + `prov:Entity`, with sha256;
- the fit a `crmdig:D3_Formal_Derivation` + `prov:Activity` (source: the scan; derivatives: the
  CAD files; software: `crmdig:D14_Software` + `prov:SoftwareAgent`);
- each CAD file `crm:P67_refers_to` the objects it holds and `prov:wasDerivedFrom` the scan.
The context is inlined (no network needed to read it). Namespaces are configurable: CRMdig's IRI
differs between sources (FIELD_NOTES), and a library mints its own base IRI.
"""
from __future__ import annotations

import json
from pathlib import Path
from urllib.parse import quote

from genfit.cloud import file_sha256
from genfit.result import FitResult, write_atomic

NAMESPACES = {
    "crm": "http://www.cidoc-crm.org/cidoc-crm/",
    "crmdig": "http://www.ics.forth.gr/isl/CRMdig/",
    "prov": "http://www.w3.org/ns/prov#",
    "rdfs": "http://www.w3.org/2000/01/rdf-schema#",
    "xsd": "http://www.w3.org/2001/XMLSchema#",
    "unit": "http://qudt.org/vocab/unit/",
    "genfit": "https://w3id.org/genfit/ns#",
}
ANGLES = ("tilt", "azimuth", "heading", "yaw", "pitch", "roll", "angle")


def _context(ns: dict) -> dict:
    ctx = dict(ns)
    ctx.update({"label": "rdfs:label",
                "value": {"@id": "crm:P90_has_value", "@type": "xsd:double"},
                "lower": {"@id": "crm:P90a_has_lower_value_limit", "@type": "xsd:double"},
                "upper": {"@id": "crm:P90b_has_upper_value_limit", "@type": "xsd:double"},
                "sha256": "genfit:sha256"})
    return ctx


def _unit(result: FitResult, name: str) -> str:
    """QUDT unit of a parameter: the checked model's type when result.json has it, else by name."""
    types = result.model.get("types") or {}
    t = types.get(name)
    if t == "angle" or (t is None and any(a in name.lower() for a in ANGLES)):
        return "unit:RAD"
    if t == "int" or name in ("count", "steps", "long", "short"):
        return "unit:NUM"
    if t == "real":
        return "unit:UNITLESS"
    return "unit:M"


def jsonld_document(result: FitResult, files: dict[str, Path], base: str | None = None,
                    namespaces: dict | None = None) -> dict:
    """files: role -> path of each CAD file written beside (e.g. {'step': .../model.step})."""
    ns = {**NAMESPACES, **(namespaces or {})}
    scan_sha = str(result.cloud.get("sha256", ""))
    model = str(result.model.get("name", "model"))
    base = base or f"urn:genfit:{scan_sha[:16] or 'scan'}:{model}/"
    iri = lambda s: base + quote(s, safe="/")  # noqa: E731  (ColumnRow_0/column%5B3%5D)
    software = {"@id": iri("software/genfit-" + str(result.genfit)), "@type": ["crmdig:D14_Software", "prov:SoftwareAgent"],
                "label": f"genfit {result.genfit}"}
    scan = {"@id": iri("scan"), "@type": ["crmdig:D9_Data_Object", "prov:Entity"],
            "label": Path(str(result.cloud.get("path", "scan"))).name, "sha256": scan_sha,
            "genfit:points": int(result.cloud.get("points", 0))}
    cads = []
    for role, path in files.items():
        cads.append({"@id": iri(f"cad/{Path(path).name}"), "@type": ["crmdig:D9_Data_Object", "prov:Entity"],
                     "label": Path(path).name, "genfit:format": role, "sha256": file_sha256(Path(path)),
                     "prov:wasDerivedFrom": {"@id": scan["@id"]}, "prov:wasGeneratedBy": {"@id": iri("fit")},
                     "prov:wasAttributedTo": {"@id": software["@id"]}})
    obj = result.objective
    fit = {"@id": iri("fit"), "@type": ["crmdig:D3_Formal_Derivation", "prov:Activity"],
           "label": f"genfit fit {result.model.get('source', model)}",
           "crmdig:L21_used_as_derivation_source": {"@id": scan["@id"]},
           "crmdig:L23_used_software_or_firmware": {"@id": software["@id"]},
           "crmdig:L22_created_derivative": [{"@id": c["@id"]} for c in cads],
           "prov:used": {"@id": scan["@id"]}, "prov:wasAssociatedWith": {"@id": software["@id"]},
           "genfit:objective": str(obj.get("type")), "genfit:noise_m": float(obj.get("noise") or 0.0),
           "genfit:noise_source": str(obj.get("noise_source", ""))}
    graph = [software, scan, fit, *cads]
    types = {}
    for inst in result.instances:
        dims = []
        for name, v in inst.params.items():
            if isinstance(v, list) or isinstance(v, bool):
                continue  # vectors are positions, not dimensions
            se = inst.stderr.get(name)
            se = float(se) if isinstance(se, (int, float)) and se is not None else 0.0
            dims.append({"@id": iri(f"{inst.id}/dimension/{name}"), "@type": "crm:E54_Dimension", "label": name,
                         "value": float(v), "lower": float(v) - 2 * se, "upper": float(v) + 2 * se,
                         "genfit:stderr": se, "crm:P91_has_unit": {"@id": _unit(result, name)}})
        graph.extend(dims)
        for part in inst.parts:
            cls = part.get("class") or "Part"
            if cls not in types:
                types[cls] = {"@id": iri(f"type/{cls}"), "@type": "crm:E55_Type", "label": cls}
            graph.append({"@id": iri(part["label"]), "@type": "crm:E22_Human-Made_Object", "label": part["label"],
                          "crm:P2_has_type": {"@id": types[cls]["@id"]},
                          "crm:P43_has_dimension": [{"@id": d["@id"]} for d in dims],
                          "crm:P67i_is_referred_to_by": [{"@id": c["@id"]} for c in cads],
                          "prov:wasDerivedFrom": {"@id": scan["@id"]},
                          "genfit:instance": inst.id, "genfit:rms_m": float(inst.rms or 0.0),
                          "genfit:inliers": int(inst.inliers)})
    for c in cads:
        c["crm:P67_refers_to"] = [{"@id": iri(p["label"])} for inst in result.instances for p in inst.parts]
    graph.extend(types.values())
    return {"@context": _context(ns), "@graph": graph}


def write_jsonld(result: FitResult, path: Path, files: dict[str, Path], base: str | None = None,
                 namespaces: dict | None = None) -> Path:
    doc = jsonld_document(result, files, base, namespaces)
    write_atomic(Path(path), (json.dumps(doc, indent=1) + "\n").encode())
    return Path(path)
