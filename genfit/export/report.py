"""One self-contained HTML report: the scan coloured by its signed deviation from the fit (with a
legend), the fitted model overlaid, the parameters with standard errors, and the objective's
convergence. three.js r147 is inlined from genfit/export/vendor (no network when opened).
"""
from __future__ import annotations

import base64
import html
import json
import re
from importlib import resources
from pathlib import Path

import numpy as np

from genfit.result import FitResult, write_atomic

MAX_POINTS = 200_000
MODEL_RGB = (230, 160, 20)     # the fitted model's colour (amber), distinct from the colour map
FAR_RGB = (150, 150, 150)      # points farther than the legend's range: clutter, other objects


# Characters that could end or re-open the <script> element (or an HTML comment) in which the
# data sits, and the line separators that older JavaScript parsers take for line ends.
_SCRIPT_UNSAFE = {"<": "\\u003c", ">": "\\u003e", "&": "\\u0026", "\u2028": "\\u2028", "\u2029": "\\u2029"}


def script_json(obj) -> str:
    """JSON that is safe inside an inline <script>: whatever the strings (labels, names from
    result.json), the text cannot close the element, and the value read is the same."""
    text = json.dumps(obj, allow_nan=False)
    return re.sub("[<>&\u2028\u2029]", lambda m: _SCRIPT_UNSAFE[m.group()], text)


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode()


def colour_map(dev: np.ndarray, scale: float) -> np.ndarray:
    """Signed deviation -> RGB (uint8): blue (inside, -scale) - white (0) - red (outside, +scale);
    beyond +-2 scale grey."""
    t = np.clip(dev / scale, -1, 1)
    rgb = np.empty((len(dev), 3))
    neg, pos = t < 0, t >= 0
    rgb[neg] = (1 - (-t[neg])[:, None]) * np.array([1.0, 1.0, 1.0]) + (-t[neg])[:, None] * np.array([0.13, 0.35, 0.95])
    rgb[pos] = (1 - t[pos][:, None]) * np.array([1.0, 1.0, 1.0]) + t[pos][:, None] * np.array([0.9, 0.1, 0.1])
    out = (rgb * 255).astype(np.uint8)
    out[np.abs(dev) > 2 * scale] = FAR_RGB
    return out


def _meshes(result: FitResult, plane_size: float, centre: np.ndarray) -> list[dict]:
    from genfit.compiler.cad import part_shape
    out = []
    for inst in result.instances:
        for part in inst.parts:
            shape = part_shape(part["primitive"], plane_size=plane_size)
            size = float(shape.bounding_box().diagonal)
            verts, tris = shape.tessellate(max(size / 300, 1e-4), 0.3)
            v = np.array([[p.X, p.Y, p.Z] for p in verts], float) - centre
            out.append({"label": part["label"], "v": _b64(v.astype(np.float32)),
                        "i": _b64(np.asarray(tris, np.uint32).reshape(-1))})
    return out


def _table(result: FitResult) -> str:
    rows = []
    fixed = (result.model or {}).get("fixed", {})  # --set: no error of its own
    for inst in result.instances:
        rows.append(f"<tr class=inst><th colspan=3>{html.escape(inst.id)}: {inst.inliers} inliers, "
                    f"rms {inst.rms * 1000 if inst.rms is not None else float('nan'):.2f} mm</th></tr>")
        for k, v in inst.params.items():
            se = inst.stderr.get(k)
            fmt = lambda x: "-" if x is None else f"{x:.6g}"  # noqa: E731
            vs = ", ".join(fmt(x) for x in v) if isinstance(v, list) else fmt(v)
            ss = "set" if k in fixed else ", ".join(fmt(x) for x in se) if isinstance(se, list) else fmt(se)
            rows.append(f"<tr><td>{html.escape(k)}</td><td>{vs}</td><td>{ss}</td></tr>")
    return "<table><tr><th>parameter</th><th>value</th><th>std. error</th></tr>" + "".join(rows) + "</table>"


def _convergence_svg(history: list[dict], w: int = 320, h: int = 150) -> str:
    """The global search's stages (sigma coarse to fine, on its subsample); the final polish
    is on all points, another scale, so it is stated below rather than plotted."""
    final = [hh for hh in history if hh.get("stage") == "polish"]
    history = [hh for hh in history if isinstance(hh.get("stage"), int)]
    pts = [(i, float(hh["objective"])) for i, hh in enumerate(history) if hh.get("objective") is not None]
    note = (f"<p>final polish at sigma {final[0]['sigma'] * 1000:.2f} mm, all points: F = {final[0]['objective']:.6g}</p>"
            if final else "")
    if len(pts) < 2:
        return "<p>no convergence history</p>" + note
    ys = np.array([y for _, y in pts])
    lo, hi = float(ys.min()), float(ys.max())
    span = hi - lo or 1.0
    coords = [(30 + (w - 40) * i / (len(pts) - 1), 10 + (h - 30) * (1 - (y - lo) / span)) for i, y in pts]
    line = " ".join(f"{x:.1f},{y:.1f}" for x, y in coords)
    dots = "".join(f"<circle cx='{x:.1f}' cy='{y:.1f}' r='3'/>" for x, y in coords)
    labels = "".join(f"<text x='{x:.1f}' y='{h - 4}' font-size='9' text-anchor='middle'>"
                     f"{hh['sigma'] * 1000:.3g} mm</text>" for (x, _), hh in zip(coords, history))
    return (f"<svg width='{w}' height='{h}' id='convergence'><polyline fill='none' stroke='#333' points='{line}'/>"
            f"<g fill='#e6a014'>{dots}</g>{labels}<text x='2' y='12' font-size='9'>{hi:.4g}</text>"
            f"<text x='2' y='{h - 20}' font-size='9'>{lo:.4g}</text></svg>"
            "<p>global search: objective on its subsample at each sigma</p>" + note)


def report_html(result: FitResult, points: np.ndarray, dev: np.ndarray, plane_size: float = 2.0,
                seed: int = 0) -> str:
    if len(points) > MAX_POINTS:
        keep = np.random.default_rng(seed).choice(len(points), MAX_POINTS, replace=False)
        points, dev = points[keep], dev[keep]
    # the legend spans the inlier threshold (about 3 noise levels): within it the colours grade
    # the surface's departure from the model, beyond twice it a point is clutter (grey)
    scale = float(result.objective.get("inlier_threshold") or 0.0)
    if not scale > 0:
        scale = float(np.median(np.abs(dev))) if len(dev) else 1.0
    centre = (points.min(0) + points.max(0)) / 2 if len(points) else np.zeros(3)
    data = {"points": _b64((points - centre).astype(np.float32)), "colours": _b64(colour_map(dev, scale)),
            "n": int(len(points)), "meshes": _meshes(result, plane_size, centre),
            "model_rgb": MODEL_RGB, "extent": float(np.linalg.norm(np.ptp(points, axis=0))) if len(points) else 1.0}
    vendor = resources.files("genfit.export") / "vendor"
    three = (vendor / "three.min.js").read_text()
    orbit = (vendor / "OrbitControls.js").read_text()
    title = f"genfit: {result.model.get('name', '')} on {Path(str(result.cloud.get('path', ''))).name}"
    mm = lambda x: f"{x * 1000:+.2f} mm"  # noqa: E731
    legend = (f"<div id=legend><div class=bar></div><div class=ticks><span>{mm(-scale)}</span><span>0</span>"
              f"<span>{mm(scale)}</span></div><div class=note>signed deviation (blue inside, red outside); "
              f"grey beyond {mm(2 * scale)[1:]}; <label><input type=checkbox id=showmodel checked> "
              f"<span class=model>&#9632;</span> fitted model</label></div></div>")
    return _PAGE.format(title=html.escape(title), three=three, orbit=orbit, data=script_json(data), legend=legend,
                        table=_table(result), svg=_convergence_svg(result.objective.get("history") or []),
                        mr=MODEL_RGB[0], mg=MODEL_RGB[1], mb=MODEL_RGB[2],
                        meta=html.escape(f"{result.cloud.get('points')} points, sha256 {str(result.cloud.get('sha256', ''))[:16]}..., "
                                         f"objective {result.objective.get('type')}, noise "
                                         f"{(result.objective.get('noise') or 0) * 1000:.2f} mm, genfit {result.genfit}"))


def write_report(result: FitResult, points: np.ndarray, dev: np.ndarray, path: Path, plane_size: float = 2.0) -> Path:
    write_atomic(Path(path), report_html(result, points, dev, plane_size).encode())
    return Path(path)


_PAGE = """<!DOCTYPE html>
<html lang=en><head><meta charset=utf-8><title>{title}</title>
<style>
body {{ margin: 0; font: 13px sans-serif; display: flex; height: 100vh; }}
#view {{ flex: 1; position: relative; background: #20242a; }}
#side {{ width: 360px; overflow: auto; padding: 10px; box-sizing: border-box; }}
table {{ border-collapse: collapse; width: 100%; }} td, th {{ border-bottom: 1px solid #ddd; padding: 2px 4px; text-align: right; }}
td:first-child {{ text-align: left; }} tr.inst th {{ text-align: left; background: #f3f3f3; }}
#legend {{ position: absolute; left: 12px; bottom: 12px; width: 300px; background: rgba(255,255,255,.9); padding: 8px; border-radius: 4px; }}
#legend .bar {{ height: 18px; background: linear-gradient(to right, rgb(33,89,242), #fff, rgb(230,26,26)); }}
#legend .ticks {{ display: flex; justify-content: space-between; }}
.model {{ color: rgb({mr},{mg},{mb}); }}
</style></head>
<body><div id=view>{legend}</div>
<div id=side><h3>{title}</h3><p>{meta}</p>{table}<h4>objective during the fit</h4>{svg}</div>
<script>{three}</script>
<script>{orbit}</script>
<script>
const DATA = {data};
function bytes(b64) {{ const s = atob(b64), a = new Uint8Array(s.length); for (let i = 0; i < s.length; i++) a[i] = s.charCodeAt(i); return a; }}
const view = document.getElementById('view');
const renderer = new THREE.WebGLRenderer({{antialias: true, preserveDrawingBuffer: true}});
renderer.setPixelRatio(window.devicePixelRatio);
renderer.setSize(view.clientWidth, view.clientHeight);
view.insertBefore(renderer.domElement, view.firstChild);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x20242a);
const camera = new THREE.PerspectiveCamera(45, view.clientWidth / view.clientHeight, DATA.extent / 1000, DATA.extent * 20);
camera.up.set(0, 0, 1);
camera.position.set(DATA.extent * 0.7, -DATA.extent * 0.9, DATA.extent * 0.6);
const controls = new THREE.OrbitControls(camera, renderer.domElement);
const g = new THREE.BufferGeometry();
g.setAttribute('position', new THREE.BufferAttribute(new Float32Array(bytes(DATA.points).buffer), 3));
g.setAttribute('color', new THREE.BufferAttribute(bytes(DATA.colours), 3, true));
scene.add(new THREE.Points(g, new THREE.PointsMaterial({{size: 1.5, sizeAttenuation: false, vertexColors: true}})));
const mat = new THREE.MeshLambertMaterial({{color: new THREE.Color(DATA.model_rgb[0] / 255, DATA.model_rgb[1] / 255, DATA.model_rgb[2] / 255),
  transparent: true, opacity: 0.8, side: THREE.DoubleSide}});
const model = new THREE.Group(); scene.add(model);
const edgeMat = new THREE.LineBasicMaterial({{color: mat.color, depthTest: false}});
for (const m of DATA.meshes) {{
  const mg = new THREE.BufferGeometry();
  mg.setAttribute('position', new THREE.BufferAttribute(new Float32Array(bytes(m.v).buffer), 3));
  mg.setIndex(new THREE.BufferAttribute(new Uint32Array(bytes(m.i).buffer), 1));
  mg.computeVertexNormals();
  const mesh = new THREE.Mesh(mg, mat); mesh.name = m.label; model.add(mesh);
  const edges = new THREE.LineSegments(new THREE.EdgesGeometry(mg, 30), edgeMat); edges.renderOrder = 2; model.add(edges);
}}
scene.add(new THREE.AmbientLight(0xffffff, 0.8));
const sun = new THREE.DirectionalLight(0xffffff, 0.6); sun.position.set(1, -1, 2); scene.add(sun);
function render() {{ renderer.render(scene, camera); }}
controls.addEventListener('change', render);
document.getElementById('showmodel').addEventListener('change', e => {{ model.visible = e.target.checked; render(); }});
window.addEventListener('resize', () => {{ camera.aspect = view.clientWidth / view.clientHeight; camera.updateProjectionMatrix();
  renderer.setSize(view.clientWidth, view.clientHeight); render(); }});
render();
window.genfitReady = true;
</script></body></html>
"""
