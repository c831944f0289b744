"""Source spans and the GenfitError family, rendered gcc-style with the source line and a caret."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Span:
    """A position in a source text: 1-based line and column, with the text for caret rendering."""

    file: str
    line: int
    column: int
    end_column: int | None = None
    source: str | None = field(default=None, repr=False, compare=False)

    def render_context(self) -> str:
        if not self.source:
            return ""
        lines = self.source.splitlines()
        if not 1 <= self.line <= len(lines):
            return ""
        text = lines[self.line - 1].rstrip("\n")
        width = 1
        if self.end_column and self.end_column > self.column:
            width = self.end_column - self.column
        caret = " " * (self.column - 1) + "^" + "~" * (width - 1)
        return f"    {text}\n    {caret}"


class GenfitError(Exception):
    """An error the user can cause and fix. Rendered without traceback by the CLI (exit code 1)."""

    exit_code = 1
    kind = "error"

    def __init__(self, message: str, span: Span | None = None, *, file: str | None = None,
                 field: str | None = None, hint: str | None = None):
        super().__init__(message)
        self.message = message
        self.span = span
        self.file = file if file is not None else (span.file if span else None)
        self.field = field
        self.hint = hint

    def render(self) -> str:
        if self.span is not None:
            head = f"{self.span.file}:{self.span.line}:{self.span.column}: {self.kind}: {self.message}"
            ctx = self.span.render_context()
            out = head + ("\n" + ctx if ctx else "")
        else:
            where = self.file or ""
            if self.field:
                where = f"{where}: {self.field}" if where else self.field
            out = f"{where}: {self.kind}: {self.message}" if where else f"{self.kind}: {self.message}"
        if self.hint:
            out += f"\n    hint: {self.hint}"
        return out

    def __str__(self) -> str:
        return self.render()


class ModelError(GenfitError):
    """A syntax or semantic error in a .gm model."""


class InputError(GenfitError):
    """A cloud, result or mesh file that cannot be read or is unusable."""


class UsageError(GenfitError):
    """A bad command-line value (exit code 2)."""

    exit_code = 2


class FitFailure(GenfitError):
    """The fit ran but found nothing or failed a quality gate (exit code 3)."""

    exit_code = 3
