"""Model IR: frozen dataclasses for expressions, parameters, parts, repetition and models.

Every node keeps the `Span` it came from, so later stages can point at the source.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from genfit.diagnostics import Span

# --- expressions -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Num:
    value: float
    unit: str | None
    span: Span
    is_int: bool = False  # written without a decimal point or exponent, and without a unit


@dataclass(frozen=True)
class Name:
    id: str
    span: Span


@dataclass(frozen=True)
class Str:
    value: str
    span: Span


@dataclass(frozen=True)
class Bool:
    value: bool
    span: Span


@dataclass(frozen=True)
class BinOp:
    op: str  # one of + - * / ^
    left: "Expr"
    right: "Expr"
    span: Span


@dataclass(frozen=True)
class Neg:
    operand: "Expr"
    span: Span


@dataclass(frozen=True)
class Attr:
    obj: "Expr"
    name: str
    span: Span


@dataclass(frozen=True)
class Index:
    obj: "Expr"
    index: "Expr"
    span: Span


@dataclass(frozen=True)
class KwArg:
    name: str
    value: "Expr"
    span: Span


@dataclass(frozen=True)
class Call:
    func: str
    args: tuple["Expr", ...]
    kwargs: tuple[KwArg, ...]
    span: Span


@dataclass(frozen=True)
class List:
    """`[a, b, c]`: a list of values of one type (a B-spline's control points)."""

    items: tuple["Expr", ...]
    span: Span


@dataclass(frozen=True)
class ListComp:
    """`[expr for i in start .. stop]` (stop exclusive; constant bounds)."""

    elem: "Expr"
    var: str
    start: "Expr"
    stop: "Expr"
    span: Span


Expr = Num | Name | Str | Bool | BinOp | Neg | Attr | Index | Call | List | ListComp

# --- statements --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Param:
    name: str
    type: str  # real length angle int bool vec2 vec3
    lo: Expr | None  # `in lo .. hi`, or `in BOX` (then hi is None)
    hi: Expr | None
    default: Expr | None
    span: Span
    type_span: Span

    @property
    def free(self) -> bool:
        """Declared with bounds: a fit variable unless fixed with --set."""
        return self.lo is not None


@dataclass(frozen=True)
class Let:
    name: str
    value: Expr
    span: Span


@dataclass(frozen=True)
class Part:
    name: str
    index: tuple[Expr, ...]
    cls: str | None
    shape: Expr
    span: Span


@dataclass(frozen=True)
class For:
    var: str
    start: Expr
    stop: Expr
    body: tuple["Stmt", ...]
    span: Span


Stmt = Let | Part | For


@dataclass(frozen=True)
class Require:
    """A constraint `require a >= b` between parameters: violations are penalised in the fit."""

    left: Expr
    op: str
    right: Expr
    span: Span


@dataclass(frozen=True)
class Meta:
    key: str
    value: Expr
    span: Span


@dataclass(frozen=True)
class Model:
    name: str
    doc: str
    cls: str | None
    params: tuple[Param, ...]
    body: tuple[Stmt, ...]
    meta: tuple[Meta, ...]
    span: Span
    requires: tuple[Require, ...] = ()

    def param(self, name: str) -> Param | None:
        for p in self.params:
            if p.name == name:
                return p
        return None


@dataclass(frozen=True)
class Use:
    path: str  # e.g. "stdlib.column_row"
    span: Span


@dataclass(frozen=True)
class Unit:
    """One .gm file: its `use` lines and its models (the first model is the file's main model)."""

    file: str
    source: str
    uses: tuple[Use, ...]
    models: tuple[Model, ...]


@dataclass(frozen=True)
class Program:
    """A loaded model with every model it uses, by name (resolved, checked)."""

    main: Model
    models: dict[str, Model] = field(default_factory=dict)
    file: str = ""
    source: str = ""
