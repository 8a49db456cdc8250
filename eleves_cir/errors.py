"""Diagnostics: source spans, user-facing errors, and their ``file:line:col`` rendering.

Every error a user can cause is a :class:`ModelError` holding one or more :class:`Diagnostic`;
the CLI prints them with the source line and a caret and exits 1 (2 for usage errors), never with a
traceback.  Compiler passes collect diagnostics and fail once (PyBaMM / Yosys ``check`` style).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Span:
    """A region of a source file: 1-based line and column, end exclusive."""

    file: str
    line: int
    col: int
    end_line: int = 0
    end_col: int = 0

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.col}"


class SourceRegistry:
    """Texts of the files read in this process, so a diagnostic can quote its line; a file not
    read in this process (a compile loaded from the compile cache) is read when quoted."""

    _texts: dict[str, str] = {}
    _lines: dict[str, list[str]] = {}

    @classmethod
    def add(cls, name: str, text: str) -> None:
        cls._texts[name] = text
        cls._lines.pop(name, None)

    @classmethod
    def forget(cls, name: str) -> None:
        """Drop the text kept for ``name``: its lines are read from the file when next quoted
        (a compile loaded from the cache, whose files may have been other texts earlier in this
        process)."""
        cls._texts.pop(name, None)
        cls._lines.pop(name, None)

    @classmethod
    def lines(cls, name: str) -> list[str] | None:
        """All lines of ``name`` (split once and cached: big files quote many lines)."""
        cached = cls._lines.get(name)
        if cached is not None:
            return cached
        text = cls._texts.get(name)
        if text is None:
            try:
                from .language.sources import read_source
                text = read_source(name)
            except (OSError, ValueError):
                return None
        # the grammar's newline is \n (or \r\n): split on those only, as the parser does
        out = [ln[:-1] if ln.endswith("\r") else ln for ln in text.split("\n")]
        cls._lines[name] = out
        return out

    @classmethod
    def line(cls, name: str, lineno: int) -> str | None:
        lines = cls.lines(name)
        if lines is not None and 1 <= lineno <= len(lines):
            return lines[lineno - 1]
        return None


@dataclass(frozen=True)
class Diagnostic:
    """One problem: where, what, and an optional hint (for instance a "did you mean")."""

    message: str
    span: Span | None = None
    hint: str | None = None
    notes: tuple[str, ...] = field(default=())
    severity: str = "error"  # or "warning": reported, and the command goes on

    def render(self) -> str:
        kind = self.severity
        head = f"{self.span}: {kind}: {self.message}" if self.span else f"{kind}: {self.message}"
        out = [head]
        if self.span is not None:
            src = SourceRegistry.line(self.span.file, self.span.line)
            if src is not None:
                src = src.replace("\t", " ")
                width = 1
                if self.span.end_line == self.span.line and self.span.end_col > self.span.col:
                    width = self.span.end_col - self.span.col
                out.append(f"    {src}")
                out.append("    " + " " * (self.span.col - 1) + "^" + "~" * (width - 1))
        for note in self.notes:
            out.append(f"  note: {note}")
        if self.hint:
            out.append(f"  hint: {self.hint}")
        return "\n".join(out)


class ModelError(Exception):
    """An error in the user's model or its run (exit status 1)."""

    exit_code = 1

    def __init__(self, diagnostics: Diagnostic | Iterable[Diagnostic] | str, span: Span | None = None,
                 hint: str | None = None):
        if isinstance(diagnostics, str):
            diagnostics = [Diagnostic(diagnostics, span, hint)]
        elif isinstance(diagnostics, Diagnostic):
            diagnostics = [diagnostics]
        self.diagnostics: tuple[Diagnostic, ...] = tuple(diagnostics)
        super().__init__(self.render())

    MAX_SHOWN = 50

    def render(self) -> str:
        shown = self.diagnostics[:self.MAX_SHOWN]
        body = "\n".join(d.render() for d in shown)
        if len(self.diagnostics) > len(shown):
            body += f"\n... and {len(self.diagnostics) - len(shown)} more"
        if len(self.diagnostics) > 1:
            body += f"\n{len(self.diagnostics)} errors"
        return body

    @property
    def span(self) -> Span | None:
        return self.diagnostics[0].span if self.diagnostics else None


class UsageError(ModelError):
    """A bad command line (exit status 2)."""

    exit_code = 2


class RunError(ModelError):
    """A failure during a simulation run (exit status 1); may carry the partial result."""

    def __init__(self, message: str, partial=None, hint: str | None = None):
        super().__init__(message, None, hint)
        self.partial = partial


class DiagnosticBag:
    """Collects diagnostics across a pass, then raises them all at once."""

    def __init__(self) -> None:
        self.items: list[Diagnostic] = []

    def error(self, message: str, span: Span | None = None, hint: str | None = None,
              notes: Iterable[str] = ()) -> None:
        self.items.append(Diagnostic(message, span, hint, tuple(notes)))

    def extend(self, err: ModelError) -> None:
        self.items.extend(err.diagnostics)

    def raise_if_any(self) -> None:
        if self.items:
            raise ModelError(self.items)

    def sort(self) -> None:
        """Order by position: files in the order they first appear, then line and column."""
        files: dict[str, int] = {}
        for d in self.items:
            if d.span is not None:
                files.setdefault(d.span.file, len(files))

        def key(d: Diagnostic):
            if d.span is None:
                return (len(files), 0, 0)
            return (files[d.span.file], d.span.line, d.span.col)

        self.items.sort(key=key)

    def __bool__(self) -> bool:
        return bool(self.items)


def did_you_mean(name: str, candidates: Iterable[str]) -> str | None:
    """A "did you mean 'x'?" hint for a misspelt name, or None when nothing is close."""
    if not name:
        return None
    pool = sorted({c for c in candidates if isinstance(c, str) and c and c != name})
    if len(pool) > 5000:  # difflib is quadratic-ish: keep hints cheap on huge netlists
        pool = [c for c in pool if c[:1].lower() == name[:1].lower()][:5000]
    folded = [c for c in pool if c.lower() == name.lower()]
    # 'R' for 'R1.R': the same name inside an instance (a hierarchical name's last part)
    folded += [c for c in pool if "." in c and "." not in name
               and c.rpartition(".")[2].lower() == name.lower() and c not in folded]
    cutoff = 0.5 if len(name) <= 3 else 0.6  # 'Rx' is close to 'Rs'
    close = folded + [c for c in difflib.get_close_matches(name, pool, n=3, cutoff=cutoff)
                      if c not in folded]
    close = close[:3]
    if not close:
        return None
    return "did you mean " + " or ".join(f"'{c}'" for c in close) + "?"
