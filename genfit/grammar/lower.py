"""Parse tree to model IR (frozen dataclasses that keep their source spans)."""
from __future__ import annotations

from lark import Token, Transformer, Tree, v_args

from genfit.diagnostics import ModelError, Span
from genfit.genmodel import ir
from genfit.grammar.parse import parse


class _Lower(Transformer):
    def __init__(self, file: str, source: str):
        super().__init__()
        self.file, self.source = file, source

    def _span(self, meta_or_tok) -> Span:
        line = getattr(meta_or_tok, "line", 1) or 1
        col = getattr(meta_or_tok, "column", 1) or 1
        end_line = getattr(meta_or_tok, "end_line", line)
        end_col = getattr(meta_or_tok, "end_column", None) if end_line == line else None
        return Span(self.file, line, col, end_col, self.source)

    # --- expressions ---
    @v_args(meta=True)
    def quantity(self, meta, items):
        num, unit = items[0], (items[1] if len(items) > 1 else None)
        text = str(num)
        is_int = unit is None and "." not in text and "e" not in text.lower()
        return ir.Num(float(text), str(unit) if unit is not None else None, self._span(meta), is_int)

    @v_args(meta=True)
    def name(self, meta, items):
        return ir.Name(str(items[0]), self._span(items[0]))

    @v_args(meta=True)
    def string(self, meta, items):
        return ir.Str(_unquote(str(items[0])), self._span(meta))

    @v_args(meta=True)
    def true(self, meta, items):
        return ir.Bool(True, self._span(meta))

    @v_args(meta=True)
    def false(self, meta, items):
        return ir.Bool(False, self._span(meta))

    def _bin(op):  # noqa: N805 - a small factory for the binary operators
        @v_args(meta=True)
        def f(self, meta, items):
            return ir.BinOp(op, items[0], items[1], self._span(meta))
        return f

    add, sub, mul, div, pow = _bin("+"), _bin("-"), _bin("*"), _bin("/"), _bin("^")

    @v_args(meta=True)
    def neg(self, meta, items):
        return ir.Neg(items[0], self._span(meta))

    def pos(self, items):
        return items[0]

    @v_args(meta=True)
    def attr(self, meta, items):
        return ir.Attr(items[0], str(items[1]), self._span(meta))

    @v_args(meta=True)
    def index(self, meta, items):
        return ir.Index(items[0], items[1], self._span(meta))

    @v_args(meta=True)
    def list(self, meta, items):
        return ir.List(tuple(i for i in items if i is not None), self._span(meta))

    @v_args(meta=True)
    def listcomp(self, meta, items):
        return ir.ListComp(items[0], str(items[1]), items[2], items[3], self._span(meta))

    @v_args(meta=True)
    def kwarg(self, meta, items):
        return ir.KwArg(str(items[0]), items[1], self._span(items[0]))

    def posarg(self, items):
        return items[0]

    @v_args(meta=True)
    def call(self, meta, items):
        fname, args = items[0], [a for a in items[1:] if a is not None]
        pos = tuple(a for a in args if not isinstance(a, ir.KwArg))
        kws = tuple(a for a in args if isinstance(a, ir.KwArg))
        seen_kw = False
        for a in args:
            if isinstance(a, ir.KwArg):
                seen_kw = True
            elif seen_kw:
                raise ModelError("positional argument after a named one", _span_of(a))
        names = [k.name for k in kws]
        for k in kws:
            if names.count(k.name) > 1:
                raise ModelError(f"argument '{k.name}' given twice", k.span)
        return ir.Call(str(fname), pos, kws, self._span(fname))

    # --- statements ---
    def dotted(self, items):
        return ".".join(str(t) for t in items)

    @v_args(meta=True)
    def use_stmt(self, meta, items):
        return ir.Use(items[0], self._span(meta))

    @v_args(meta=True)
    def doc_stmt(self, meta, items):
        return ("doc", _unquote(str(items[0])), self._span(meta))

    @v_args(meta=True)
    def class_stmt(self, meta, items):
        return ("class", str(items[0]), self._span(meta))

    @v_args(meta=True)
    def meta_stmt(self, meta, items):
        return ir.Meta(str(items[0]), items[1], self._span(meta))

    @v_args(meta=True)
    def require_stmt(self, meta, items):
        return ir.Require(items[0], str(items[1]), items[2], self._span(meta))

    def bound(self, items):
        return ("bound", items[0], items[1] if len(items) > 1 else None)

    def default(self, items):
        return ("default", items[0])

    @v_args(meta=True)
    def param_stmt(self, meta, items):
        name, typ = items[0], items[1]
        lo = hi = dflt = None
        for it in items[2:]:
            if it is None:
                continue
            if it[0] == "bound":
                lo, hi = it[1], it[2]
            else:
                dflt = it[1]
        return ir.Param(str(name), str(typ), lo, hi, dflt, self._span(name), self._span(typ))

    @v_args(meta=True)
    def let_stmt(self, meta, items):
        return ir.Let(str(items[0]), items[1], self._span(items[0]))

    def part_index(self, items):
        return ("index", tuple(items))

    @v_args(meta=True)
    def part_stmt(self, meta, items):
        name = items[0]
        index, cls = (), None
        rest = [i for i in items[1:-1] if i is not None]
        for it in rest:
            if isinstance(it, tuple) and it[0] == "index":
                index = it[1]
            elif isinstance(it, Token):
                cls = str(it)
        return ir.Part(str(name), index, cls, items[-1], self._span(name))

    @v_args(meta=True)
    def for_stmt(self, meta, items):
        var, start, stop, body = items[0], items[1], items[2], items[3:]
        return ir.For(str(var), start, stop, tuple(body), self._span(var))

    @v_args(meta=True)
    def model(self, meta, items):
        name, stmts = items[0], items[1:]
        doc, cls, params, body, metas, reqs = "", None, [], [], [], []
        for s in stmts:
            if isinstance(s, tuple) and s[0] == "doc":
                doc = s[1]
            elif isinstance(s, tuple) and s[0] == "class":
                cls = s[1]
            elif isinstance(s, ir.Param):
                params.append(s)
            elif isinstance(s, ir.Meta):
                metas.append(s)
            elif isinstance(s, ir.Require):
                reqs.append(s)
            elif isinstance(s, ir.For):
                _no_params_inside(s)
                body.append(s)
            else:
                body.append(s)
        return ir.Model(str(name), doc, cls, tuple(params), tuple(body), tuple(metas), self._span(name),
                        tuple(reqs))

    def start(self, items):
        uses = tuple(i for i in items if isinstance(i, ir.Use))
        models = tuple(i for i in items if isinstance(i, ir.Model))
        return ir.Unit(self.file, self.source, uses, models)


def _no_params_inside(f: ir.For) -> None:
    for s in f.body:
        if isinstance(s, tuple) or isinstance(s, (ir.Param, ir.Meta, ir.Require)):
            span = s[2] if isinstance(s, tuple) else s.span
            raise ModelError("only 'let', 'part' and 'for' may appear inside a 'for' loop", span)
        if isinstance(s, ir.For):
            _no_params_inside(s)


def _span_of(e) -> Span | None:
    return getattr(e, "span", None)


def _unquote(s: str) -> str:
    return s[1:-1].encode("utf-8").decode("unicode_escape") if len(s) >= 2 else s


def lower(tree: Tree, file: str, source: str) -> ir.Unit:
    try:
        return _Lower(file, source).transform(tree)
    except Exception as e:  # lark wraps errors raised in callbacks
        inner = getattr(e, "orig_exc", e)
        if isinstance(inner, ModelError):
            raise inner from None
        raise


def parse_unit(text: str, file: str) -> ir.Unit:
    """Source text -> IR unit (uses and models, unchecked)."""
    return lower(parse(text, file), file, text)
