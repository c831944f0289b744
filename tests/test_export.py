"""genfit export / fit --formats: every format read back by an independent reader (OCP's STEP
reader, pygltflib and trimesh, ifcopenshell, rdflib, plyfile, headless Chromium) and compared
with result.json."""
from __future__ import annotations

import json
import os
import shutil
import subprocess

import numpy as np
import pytest

from conftest import run_cli

ROW = dict(count=4, first="-3,-1", last="3,-1", radius=0.3, base=0, height=4)


@pytest.fixture(scope="module")
def row_fit(tmp_path_factory):
    """A fitted 4-column row (fit from the standard bounds), exported in every format."""
    d = tmp_path_factory.mktemp("row")
    sets = [a for k, v in ROW.items() for a in ("--set", f"{k}={v}")]
    r = run_cli("sample", "stdlib:column_row", *sets, "-n", "30000", "--noise", "0.005", "--outliers", "0.1",
                "--seed", "3", "-o", d / "row.ply")
    assert r.returncode == 0, r.stderr
    r = run_cli("fit", "stdlib:column_row", d / "row.ply", "--set", "base=0", "--set", "height=4", "-o", d / "out",
                "--formats", "all", "--seed", "0")
    assert r.returncode == 0, r.stderr
    return d / "out", json.loads((d / "out" / "result.json").read_text())


def test_terminal_table_marks_set_parameters(row_fit, capsys):
    """The summary's std. error column says `set` for a --set parameter (result.json's 0 is no
    measured error) and gives the fitted ones their numbers."""
    from genfit.commands import _summary
    from genfit.result import load_result
    out, res = row_fit
    _summary(load_result(str(out / "result.json")), out)
    rows = {ln.split("│")[1].strip(): [c.strip() for c in ln.split("│")[2:4]]
            for ln in capsys.readouterr().out.splitlines() if ln.count("│") == 4}
    assert rows["base"] == ["0", "set"] and rows["height"] == ["4", "set"]
    assert float(rows["radius"][1]) == pytest.approx(res["instances"][0]["stderr"]["radius"], rel=1e-5)
    assert rows["count"] == ["4", "0"]


def _close(a, b, rel=1e-9):
    return abs(a - b) <= rel * max(1.0, abs(b))


def test_step_names_attributes_units_and_placement(row_fit):
    from genfit.export.step import read_step
    out, res = row_fit
    inst = res["instances"][0]
    assert inst["params"]["count"] == 4
    items = {i["name"]: i for i in read_step(out / "model.step")}
    labels = [p["label"] for p in inst["parts"]]
    assert set(labels) <= set(items) and "ColumnRow_0" in items and "ColumnRow_fit" in items
    text = (out / "model.step").read_text()
    assert "SI_UNIT($,.METRE.)" in text and ".MILLI." not in text
    assert "AP242" in text
    for part in inst["parts"]:
        a = items[part["label"]]["attributes"]
        assert a["class"] == "Column" and a["label"] == part["label"] and a["instance"] == "ColumnRow_0"
        assert _close(a["param.radius"], inst["params"]["radius"])
        assert _close(a["stderr.radius"], inst["stderr"]["radius"])
        assert _close(a["param.first[0]"], inst["params"]["first"][0])
        assert a["fit.inliers"] == inst["inliers"] and a["scan.sha256"] == res["cloud"]["sha256"]
    # the placement survives: build123d reads the file independently (in mm, its unit)
    import build123d as bd
    asm = bd.import_step(out / "model.step")
    centres = sorted(round(s.bounding_box().center().X / 1000, 3) for s in asm.solids() + asm.faces()
                     if abs(s.bounding_box().size.Z / 1000 - 4) < 1e-3 and s.bounding_box().size.X / 1000 < 1)
    want = sorted(round(p["primitive"]["base"][0], 3) for p in inst["parts"])
    assert sorted(set(centres)) == want


def test_gltf_nodes_carry_the_attributes_and_z_is_up(row_fit):
    import pygltflib
    import trimesh
    out, res = row_fit
    inst = res["instances"][0]
    g = pygltflib.GLTF2().load(str(out / "model.glb"))
    nodes = {n.name: n for n in g.nodes}
    for part in inst["parts"]:
        ex = nodes[part["label"]].extras
        assert ex["class"] == "Column" and _close(ex["param.radius"], inst["params"]["radius"])
    scene = trimesh.load(out / "model.glb")
    lo, hi = scene.bounds
    # glTF is Y-up: the columns' 4 m height is along y, the row's -1 m offset along -z
    assert abs(hi[1] - lo[1] - 4) < 1e-3 and abs(lo[1]) < 1e-3
    assert abs((lo[2] + hi[2]) / 2 - 1.0) < 0.01 and abs(hi[0] - lo[0] - 6.6) < 0.02


def test_ifc_columns_psets_units_and_validation(row_fit):
    import ifcopenshell
    import ifcopenshell.util.element as ue
    import ifcopenshell.util.placement as up
    import ifcopenshell.validate
    out, res = row_fit
    inst = res["instances"][0]
    f = ifcopenshell.open(str(out / "model.ifc"))
    assert f.schema == "IFC4"
    cols = {c.Name: c for c in f.by_type("IfcColumn")}
    assert set(cols) == {p["label"] for p in inst["parts"]}
    units = [u for u in f.by_type("IfcSIUnit") if u.UnitType == "LENGTHUNIT"]
    assert units and units[0].Name == "METRE" and units[0].Prefix is None
    for part in inst["parts"]:
        c = cols[part["label"]]
        ps = ue.get_psets(c)
        assert ps["Pset_ColumnCommon"]["Reference"] == part["label"]
        assert _close(ps["Genfit_FitResult"]["param.radius"], inst["params"]["radius"])
        m = up.get_local_placement(c.ObjectPlacement)
        assert np.allclose(m[:3, 3], part["primitive"]["base"], atol=1e-9)
        prof = c.Representation.Representations[0].Items[0].SweptArea
        assert prof.is_a("IfcCircleProfileDef") and _close(prof.Radius, part["primitive"]["radius"])
    assert f.by_type("IfcElementAssembly")[0].Name == "ColumnRow_0"
    log = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(f, log)
    assert log.statements == []


def test_jsonld_sparql_column_to_cad_to_scan_to_residual(row_fit):
    import rdflib
    out, res = row_fit
    inst = res["instances"][0]
    doc = json.loads((out / "model.jsonld").read_text())
    assert isinstance(doc["@context"], dict)  # inlined: parses offline
    g = rdflib.Graph()
    g.parse(out / "model.jsonld", format="json-ld")
    q = """PREFIX crm: <http://www.cidoc-crm.org/cidoc-crm/>
    PREFIX prov: <http://www.w3.org/ns/prov#>
    PREFIX rdfs: <http://www.w3.org/2000/01/rdf-schema#>
    PREFIX genfit: <https://w3id.org/genfit/ns#>
    SELECT ?label ?cadname ?scansha ?rms WHERE {
      ?col a crm:E22_Human-Made_Object ; rdfs:label ?label ; crm:P2_has_type/rdfs:label "Column" ;
           crm:P67i_is_referred_to_by ?cad ; genfit:rms_m ?rms .
      ?cad rdfs:label ?cadname ; prov:wasDerivedFrom ?scan . ?scan genfit:sha256 ?scansha }"""
    rows = {(str(r[0]), str(r[1])): (str(r[2]), float(r[3])) for r in g.query(q)}
    labels = [p["label"] for p in inst["parts"]]
    assert {lab for lab, _ in rows} == set(labels)
    assert {cad for _, cad in rows} == {"model.step", "model.glb", "model.ifc"}
    assert all(sha == res["cloud"]["sha256"] and _close(rms, inst["rms"]) for sha, rms in rows.values())
    q2 = """PREFIX crm: <http://www.cidoc-crm.org/cidoc-crm/>
    PREFIX rdfs: <http://www.w3.org/2000/01/rdf-schema#>
    SELECT ?v ?lo ?hi ?unit WHERE { ?d a crm:E54_Dimension ; rdfs:label "radius" ; crm:P90_has_value ?v ;
      crm:P90a_has_lower_value_limit ?lo ; crm:P90b_has_upper_value_limit ?hi ; crm:P91_has_unit ?unit }"""
    (v, lo, hi, unit), = list(g.query(q2))
    r, se = inst["params"]["radius"], inst["stderr"]["radius"]
    assert _close(float(v), r) and _close(float(lo), r - 2 * se) and _close(float(hi), r + 2 * se)
    assert str(unit) == "http://qudt.org/vocab/unit/M"
    # the CAD files' hashes are those of the files written
    import hashlib
    cads = [n for n in doc["@graph"] if n.get("genfit:format") == "step"]
    assert cads[0]["sha256"] == hashlib.sha256((out / "model.step").read_bytes()).hexdigest()


def test_deviation_ply_and_summary(row_fit):
    from plyfile import PlyData
    out, res = row_fit
    v = PlyData.read(str(out / "deviation.ply"))["vertex"]
    assert len(v) == res["cloud"]["points"]
    dev, part = np.asarray(v["deviation"]), np.asarray(v["part"])
    inliers = np.abs(dev) < res["objective"]["inlier_threshold"]
    assert inliers.mean() > 0.8  # 10% outliers
    assert abs(np.median(dev[inliers])) < 1e-3 and set(np.unique(part)) == {0, 1, 2, 3}
    # a point pushed 5 cm out of column 0's surface reads +0.05, one pushed in reads -0.05
    from genfit.export.deviation import signed_deviation
    p0 = res["instances"][0]["parts"][0]["primitive"]
    c, r = np.asarray(p0["base"]), p0["radius"]
    pts = np.array([c + [r + 0.05, 0, 1.0], c + [r - 0.05, 0, 1.0]])
    d, w = signed_deviation(res["instances"][0]["parts"], pts)
    assert np.allclose(d, [0.05, -0.05], atol=1e-9) and list(w) == [0, 0]
    s = json.loads((out / "deviation.json").read_text())
    assert [p["label"] for p in s["parts"]] == [p["label"] for p in res["instances"][0]["parts"]]
    assert all(abs(p["median_m"]) < 2e-3 and p["points"] > 1000 for p in s["parts"])


def _browser():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    if os.environ.get("GENFIT_REQUIRE_BROWSER"):
        pytest.fail("GENFIT_REQUIRE_BROWSER is set but no Chromium is installed")
    pytest.skip("no headless Chromium here (.ci/run installs Debian's)")


def _chromium(page, *what):
    """Headless Chromium on a local page: what = ('--screenshot=...',) or ('--dump-dom',)."""
    return subprocess.run([_browser(), "--headless", "--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
                           "--disable-gpu-sandbox", "--disable-background-networking", "--disable-component-update",
                           "--disable-default-apps", "--disable-sync", "--no-first-run", "--hide-scrollbars",
                           "--window-size=1200,800", "--virtual-time-budget=10000", *what, page.as_uri()],
                          capture_output=True, text=True, timeout=120)


def _amber_pixels(page, tmp_path):
    shot = tmp_path / "shot.png"
    r = _chromium(page, f"--screenshot={shot}")
    assert shot.exists(), r.stderr[-2000:]
    from PIL import Image
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    view = img[:, :840]  # the 3-D view; the side panel is 360 px wide
    return img, view, (np.abs(view - [230, 160, 20]).sum(axis=2) < 60).sum()


HOSTILE = ["</script><script>document.documentElement.setAttribute('data-pwned','label')</script>",
           "<!--<script>", "</SCRIPT ><img src=x onerror=\"document.documentElement.setAttribute('data-pwned','img')\">",
           "a\u2028b\u2029c & d > e", "é ü 柱 \U0001f3db"]


def test_html_report_is_safe_for_hostile_labels(row_fit, tmp_path):
    """result.json is untrusted: a label or model name that closes the <script> element must
    neither run nor break the page, and reads back intact from the embedded data."""
    import re
    out, res = row_fit
    doc = json.loads((out / "result.json").read_text())
    parts = doc["instances"][0]["parts"]
    for part, text in zip(parts, HOSTILE):
        part["label"] = text
    assert len(parts) == 4
    doc["model"]["name"] = HOSTILE[0] + HOSTILE[4]
    doc["instances"][0]["id"] = HOSTILE[2]
    (tmp_path / "result.json").write_text(json.dumps(doc))
    r = run_cli("export", tmp_path / "result.json", "--to", "html", "-o", tmp_path / "e")
    assert r.returncode == 0, r.stderr
    page = tmp_path / "e" / "report.html"
    text = page.read_text()
    data = json.loads(re.search(r"^const DATA = (.*);$", text, re.M).group(1))
    assert [m["label"] for m in data["meshes"]] == HOSTILE[:4]
    assert "<title>genfit: &lt;/script&gt;" in text and "🏛" in text
    body = text.split("<script>")[0]
    assert "<script>document" not in body and "<img" not in body
    dom = _chromium(page, "--dump-dom")
    assert dom.returncode == 0 and "</html>" in dom.stdout, dom.stderr[-2000:]
    assert 'data-pwned="' not in dom.stdout  # the attribute a script that ran would set
    assert _amber_pixels(page, tmp_path)[2] > 300  # the page's own script still ran on that data


def test_html_report_renders_model_and_legend(row_fit, tmp_path):
    out, res = row_fit
    page = (out / "report.html").read_text()
    assert "<script src" not in page and "http://" not in page.split("<script>")[0]  # self-contained
    assert "ColumnRow_0" in page and "radius" in page
    assert "<tr><td>base</td><td>0</td><td>set</td></tr>" in page  # a --set parameter: no error of its own
    img, view, amber = _amber_pixels(out / "report.html", tmp_path)
    bar = img[700:800, :400]  # the legend sits in the bottom-left corner
    blue = ((bar[..., 2] > 200) & (bar[..., 0] < 80)).sum()
    red = ((bar[..., 0] > 200) & (bar[..., 2] < 60)).sum()
    assert amber > 300, f"fitted model not visible ({amber} amber pixels)"
    assert blue > 100 and red > 100, "colour legend missing"
    assert view.std() > 10  # not blank


def test_export_command_formats_and_errors(row_fit, tmp_path):
    out, res = row_fit
    r = run_cli("export", out / "result.json", "--to", "step,jsonld", "-o", tmp_path / "e",
                "--ns", "crmdig=http://example.org/crmdig/", "--base-iri", "https://lib.example/obj/")
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "e" / "model.jsonld").read_text())
    assert doc["@context"]["crmdig"] == "http://example.org/crmdig/"
    assert any(n["@id"].startswith("https://lib.example/obj/ColumnRow_0/column%5B0%5D") for n in doc["@graph"])
    r = run_cli("export", out / "result.json", "--to", "step,dwg", "-o", tmp_path / "e2")
    assert r.returncode == 2 and "unknown format 'dwg'" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("export", tmp_path / "missing.json", "--to", "step")
    assert r.returncode == 1 and "missing.json" in r.stderr
    other = tmp_path / "other.ply"
    from genfit.writers import write_cloud
    write_cloud(other, np.random.default_rng(0).uniform(-1, 1, (100, 3)))
    r = run_cli("export", out / "result.json", "--to", "deviation", "--cloud", other, "-o", tmp_path / "e3")
    assert r.returncode == 1 and "is not the scan of this result" in r.stderr and "other.ply" in r.stderr
    assert not (tmp_path / "e3" / "deviation.ply").exists()


def test_stairway_and_temple_map_to_ifc_entities(tmp_path):
    """Classes to IFC: a stairway -> IfcStair + IfcStairFlight with Pset_StairCommon; the temple's
    columns -> IfcColumn, its platform -> IfcSlab (BASESLAB). All parameters set: nothing to fit."""
    import ifcopenshell
    import ifcopenshell.util.element as ue
    import ifcopenshell.validate
    from genfit.writers import write_cloud
    write_cloud(tmp_path / "c.ply", np.random.default_rng(0).uniform([-2, -2, 0], [2, 2, 2], (200, 3)))
    write_cloud(tmp_path / "t.ply", np.random.default_rng(0).uniform([-16, -10, 0], [16, 10, 10], (200, 3)))
    r = run_cli("fit", "stdlib:stairway", tmp_path / "c.ply", "--set", "origin=0,0,0", "--set", "heading=30deg",
                "--set", "steps=6", "--set", "rise=0.17", "--set", "going=0.28", "--set", "width=1.2",
                "-o", tmp_path / "s", "--formats", "ifc,step")
    assert r.returncode == 0, r.stderr
    f = ifcopenshell.open(str(tmp_path / "s" / "model.ifc"))
    (stair,), (flight,) = f.by_type("IfcStair"), f.by_type("IfcStairFlight")
    ps = ue.get_psets(stair)["Pset_StairCommon"]
    assert ps["NumberOfRiser"] == 6 and ps["NumberOfTreads"] == 6
    assert abs(ps["RiserHeight"] - 0.17) < 1e-9 and abs(ps["TreadLength"] - 0.28) < 1e-9
    assert ue.get_aggregate(flight) == stair
    log = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(f, log)
    assert log.statements == []
    sets = dict(center="0,0", heading="0deg", length=25, width=15, long=11, short=5, radius=0.4, base=1.5,
                height=8, margin="2.5,1.5", plinth=1.5)
    r = run_cli("fit", "stdlib:temple", tmp_path / "t.ply", *[a for k, v in sets.items() for a in ("--set", f"{k}={v}")],
                "-o", tmp_path / "t", "--formats", "all")
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "t" / "result.json").read_text())
    labels = {p["label"] for p in res["instances"][0]["parts"]}
    assert len(labels) == 29 and "Temple_0/north/column[10]" in labels and "Temple_0/platform" in labels
    f = ifcopenshell.open(str(tmp_path / "t" / "model.ifc"))
    assert len(f.by_type("IfcColumn")) == 28
    (slab,) = f.by_type("IfcSlab")
    assert slab.PredefinedType == "BASESLAB" and slab.Name == "Temple_0/platform"
    from genfit.export.step import read_step
    import pygltflib
    import rdflib
    step = {i["name"]: i["attributes"] for i in read_step(tmp_path / "t" / "model.step")}
    assert labels <= set(step) and step["Temple_0/platform"]["class"] == "Platform"
    assert all(step[lab]["param.long"] == 11 and abs(step[lab]["param.radius"] - 0.4) < 1e-12 for lab in labels)
    nodes = {n.name: n.extras for n in pygltflib.GLTF2().load(str(tmp_path / "t" / "model.glb")).nodes}
    assert labels <= set(nodes)
    g = rdflib.Graph()
    g.parse(tmp_path / "t" / "model.jsonld", format="json-ld")
    n = g.query("""PREFIX crm: <http://www.cidoc-crm.org/cidoc-crm/> PREFIX rdfs: <http://www.w3.org/2000/01/rdf-schema#>
        SELECT (COUNT(?c) AS ?n) WHERE { ?c a crm:E22_Human-Made_Object ; crm:P2_has_type/rdfs:label "Column" }""")
    assert int(list(n)[0][0]) == 28
    from plyfile import PlyData
    dev = PlyData.read(str(tmp_path / "t" / "deviation.ply"))["vertex"]
    assert len(dev) == 200 and set(np.unique(dev["part"])) <= set(range(29))
    summary = json.loads((tmp_path / "t" / "deviation.json").read_text())
    assert {p["label"] for p in summary["parts"]} == labels
    page = (tmp_path / "t" / "report.html").read_text()
    assert all(lab in page for lab in ("Temple_0/north/column[10]", "Temple_0/platform"))
