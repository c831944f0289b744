"""Text to lark parse tree, with syntax errors turned into positioned ModelErrors."""
from __future__ import annotations

from functools import lru_cache

import lark
from lark import Lark, Tree, UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken

from genfit.cache import cache_dir
from genfit.diagnostics import ModelError, Span

# How lark's terminal names read to a user.
_READABLE = {
    "COMMA": "','", "RPAR": "')'", "LPAR": "'('", "LBRACE": "'{'", "RBRACE": "'}'",
    "LSQB": "'['", "RSQB": "']'", "COLON": "':'", "EQUAL": "'='", "PLUS": "'+'", "MINUS": "'-'",
    "STAR": "'*'", "SLASH": "'/'", "CIRCUMFLEX": "'^'", "DOT": "'.'", "NAME": "a name",
    "NUMBER": "a number", "STRING": "a string", "UNIT": "a unit (mm, cm, m, deg, rad)",
    "__ANON_0": "'..'", "$END": "end of file",
}


@lru_cache(maxsize=1)
def parser() -> Lark:
    """The LALR parser of the grammar; its tables are cached (genfit.cache, `grammar`): building
    them takes ~0.2 s of every process, loading them 0.02 s. lark keys the file by the grammar's
    and options' hash and rebuilds on any mismatch or unreadable file."""
    d = cache_dir("grammar")
    cache = str(d / f"genmodel-lark{lark.__version__}.cache") if d is not None else False
    return Lark.open_from_package("genfit.grammar", "genmodel.lark", parser="lalr",
                                  propagate_positions=True, maybe_placeholders=True, cache=cache)


def _readable(names) -> str:
    out = []
    for n in sorted(set(names)):
        if n.startswith("_") and n not in _READABLE:
            continue
        out.append(_READABLE.get(n, f"'{n.lower()}'" if n.isupper() and len(n) < 12 else n))
    return ", ".join(out[:8])


def parse(text: str, file: str) -> Tree:
    """Parse .gm source into a lark tree. Raises ModelError (file:line:col) on bad syntax."""
    try:
        return parser().parse(text)
    except UnexpectedInput as e:
        raise _syntax_error(e, text, file) from None


def _syntax_error(e: UnexpectedInput, text: str, file: str) -> ModelError:
    line = getattr(e, "line", None) or 1
    col = getattr(e, "column", None) or 1
    if isinstance(e, UnexpectedEOF) or (isinstance(e, UnexpectedToken) and e.token.type == "$END"):
        lines = text.splitlines() or [""]
        line, col = len(lines), len(lines[-1]) + 1
        msg = "unexpected end of file"
        exp = getattr(e, "expected", None)
        if exp:
            msg += f"; expected {_readable(exp)}"
        hint = "is a closing '}' or ')' missing?"
        return ModelError(msg, Span(file, line, col, source=text), hint=hint)
    if isinstance(e, UnexpectedToken):
        tok = e.token
        msg = f"unexpected {tok.type.lower() if tok.type in ('NAME', 'NUMBER') else 'token'} '{tok}'"
        if e.expected:
            msg += f"; expected {_readable(e.expected)}"
        hint = None
        if "COMMA" in e.expected and tok.type == "NAME":
            hint = "arguments are separated by commas"
        return ModelError(msg, Span(file, line, col, col + max(1, len(str(tok))), text), hint=hint)
    if isinstance(e, UnexpectedCharacters):
        ch = text[e.pos_in_stream] if e.pos_in_stream is not None and e.pos_in_stream < len(text) else "?"
        msg = f"unexpected character {ch!r}"
        allowed = getattr(e, "allowed", None)
        if allowed:
            msg += f"; expected {_readable(allowed)}"
        return ModelError(msg, Span(file, line, col, source=text))
    return ModelError(str(e).splitlines()[0], Span(file, line, col, source=text))
