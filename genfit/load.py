"""load_model(path | "stdlib:NAME"): parse, lower, resolve `use` lines, check."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

from genfit.diagnostics import InputError, ModelError, Span
from genfit.genmodel import ir
from genfit.genmodel.check import check_model
from genfit.grammar.lower import parse_unit

STDLIB_PACKAGE = "genfit.stdlib_models"


def stdlib_names() -> list[str]:
    return sorted(p.name[:-3] for p in resources.files(STDLIB_PACKAGE).iterdir() if p.name.endswith(".gm"))


def _read_stdlib(name: str) -> tuple[str, str]:
    f = resources.files(STDLIB_PACKAGE) / f"{name}.gm"
    if not f.is_file():
        raise KeyError(name)
    return f"stdlib:{name}", f.read_text(encoding="utf-8")


def _read_file(path: str) -> tuple[str, str]:
    p = Path(path)
    if p.is_dir():
        raise InputError("is a directory, not a .gm model", file=path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise InputError("no such model file", file=path) from None
    except OSError as e:
        raise InputError(f"cannot read model file: {e.strerror}", file=path) from None
    try:
        return path, data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"not a text file (bad UTF-8 at byte {e.start})", file=path) from None


def _source(ref: str) -> tuple[str, str]:
    if ref.startswith("stdlib:"):
        name = ref[len("stdlib:"):]
        try:
            return _read_stdlib(name)
        except KeyError:
            raise InputError(f"unknown standard model '{name}'", file=ref,
                             hint="known: " + ", ".join(stdlib_names())) from None
    return _read_file(ref)


class _Loader:
    def __init__(self):
        self.models: dict[str, ir.Model] = {}
        self.origin: dict[str, str] = {}
        self.loaded: set[str] = set()

    def load(self, key: str, file: str, text: str, stack: tuple[str, ...]) -> ir.Unit:
        unit = parse_unit(text, file)
        for u in unit.uses:
            self.use(u, file, stack + (key,))
        for m in unit.models:
            if m.name in self.models and self.origin[m.name] != key:
                raise ModelError(f"model '{m.name}' is already defined in {self.origin[m.name]}", m.span)
            self.models[m.name] = m
            self.origin[m.name] = key
        for m in unit.models:
            _no_recursive_calls(m, self.models)
            check_model(m, self.models)
        self.loaded.add(key)
        return unit

    def use(self, u: ir.Use, file: str, stack: tuple[str, ...]) -> None:
        parts = u.path.split(".")
        if parts[0] == "stdlib":
            if len(parts) != 2:
                raise ModelError(f"'use {u.path}': write 'use stdlib.NAME'", u.span)
            key = f"stdlib:{parts[1]}"
            try:
                f, text = _read_stdlib(parts[1])
            except KeyError:
                raise ModelError(f"unknown standard model '{parts[1]}'", u.span,
                                 hint="known: " + ", ".join(stdlib_names())) from None
        else:
            base = Path(file).parent if not file.startswith("stdlib:") else Path(".")
            path = base.joinpath(*parts[:-1], parts[-1] + ".gm")
            key = str(path.resolve())
            if not path.is_file():
                raise ModelError(f"'use {u.path}': no file {path}", u.span)
            f, text = str(path), path.read_text(encoding="utf-8")
        if key in stack:
            raise ModelError(f"recursive 'use': {u.path} uses itself (through {' -> '.join(stack)})", u.span)
        if key in self.loaded:
            return
        self.load(key, f, text, stack)


def _calls(stmts):
    for s in stmts:
        if isinstance(s, ir.For):
            yield from _calls(s.body)
        elif isinstance(s, (ir.Part, ir.Let)):
            yield from _expr_calls(s.shape if isinstance(s, ir.Part) else s.value)


def _expr_calls(e):
    if isinstance(e, ir.Call):
        yield e
        for a in e.args:
            yield from _expr_calls(a)
        for k in e.kwargs:
            yield from _expr_calls(k.value)
    elif isinstance(e, ir.BinOp):
        yield from _expr_calls(e.left)
        yield from _expr_calls(e.right)
    elif isinstance(e, (ir.Neg,)):
        yield from _expr_calls(e.operand)


def _no_recursive_calls(m: ir.Model, models: dict[str, ir.Model], stack=()) -> None:
    for c in _calls(m.body):
        if c.func == m.name or c.func in stack:
            raise ModelError(f"model '{m.name}' calls itself (recursive composition)", c.span)
        if c.func in models:
            _no_recursive_calls(models[c.func], models, stack + (m.name,))


MESH_MODEL = """# A rigid template: the triangles of {name}, fitted by their pose alone (paper 1's isometric case).
model RigidPart {{
    doc   "Rigid template {name}: its position and orientation in the scan"
    class RigidPart

    param place : pose in scan.box    # where the file's origin lies, and the rotation vector

    part body = place * mesh(file: "{file}", unit: {unit})
}}
"""


def mesh_model_text(path: str, unit: float = 1e-3) -> str:
    """The .gm text of a rigid template made from a mesh file (STL/OBJ/PLY/OFF), its coordinates
    in `unit` metres: `genfit fit part.stl scan.ply` fits the part's 6-DoF pose."""
    p = Path(path).resolve()
    if any(c in str(p) for c in '"\\\n'):
        raise InputError("a mesh file's path cannot hold quotes, backslashes or line breaks", file=path)
    return MESH_MODEL.format(name=p.name, file=str(p), unit=f"{unit * 1000:.9f} mm")


def is_mesh_file(ref: str) -> bool:
    from genfit.compiler.mesh import MESH_SUFFIXES
    return not ref.startswith("stdlib:") and Path(ref).suffix.lower() in MESH_SUFFIXES


def load_model(ref: str, mesh_unit: float = 1e-3) -> ir.Program:
    """Load a model by path or 'stdlib:NAME', or a mesh file as a rigid template (mesh_unit: the
    unit of its coordinates, m). The file's first model is the main one."""
    if is_mesh_file(ref):
        from genfit.compiler import mesh
        mesh.load(ref, mesh_unit)  # a file that cannot serve is reported as itself, read once
        file, text = ref, mesh_model_text(ref, mesh_unit)
    else:
        file, text = _source(ref)
    loader = _Loader()
    unit = loader.load(ref, file, text, ())
    if not unit.models:
        raise ModelError("no model in this file", Span(file, 1, 1, source=text))
    return ir.Program(unit.models[0], dict(loader.models), file, text)
