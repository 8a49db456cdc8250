"""Stage 1: read ``.cir`` text into :mod:`eleves_cir.language.syntax` dataclasses.

This module is the lark parser: the grammar ``grammar/cir.lark`` (LALR, strict: see
:func:`build_parser`), built once and stored under ``ELEVES_CACHE/lark``, and the entry points
:func:`parse_text` (one file's text) and :func:`parse_expr` (one expression).  Its helpers, one
job each:

* :mod:`eleves_cir.language.ast_builder`: lark's tree to the dataclasses (and the checks of a statement);
* :mod:`eleves_cir.language.syntax_errors`: a parse error as a ModelError at ``file:line:col`` saying what
  was expected, in words;
* :mod:`eleves_cir.language.statement_store`: the library's parsed statements kept on disk;
* :mod:`eleves_cir.language.includes`: a system with its ``.include`` files (:func:`load_program`,
  also importable from here).

A file with syntax errors is parsed once: after each error the parse goes on from the line end
before the statement that holds it, as if that statement were blank (:func:`_parse_tree`).
"""

from __future__ import annotations

import functools
import math
import re
from collections import deque
from copy import copy
from pathlib import Path

import lark
from lark import Token

from ..errors import ModelError, SourceRegistry, Span
from ..paths import cache_subdir, grammar_dir, write_cache_file
from . import ast_builder, statement_store
from . import expr as E  # noqa: N812
from .ast_builder import GROUND_NODE
from .includes import Program, default_search_path, display_path, load_program
from .syntax_errors import blank_statement, statement_start, syntax_error

# names other modules import from here
__all__ = ["GROUND_NODE", "Program", "build_parser", "default_search_path", "display_path",
           "grammar_text", "load_program", "parse_expr", "parse_metric", "parse_text",
           "parser_cache_key"]

# The parser's options.  The grammar is LALR and conflict-free: tests/unit/test_grammar.py builds
# it with strict=True (a shift/reduce conflict is an error, and so are two terminals that can match
# the same text, which interegular checks: about 0.5 s).  Without conflicts, strict changes no
# table, so a user's process loads the parser stored in the cache and checks nothing again.
_LARK_OPTIONS = dict(parser="lalr", propagate_positions=True, start=["start", "expr"],
                     maybe_placeholders=True)
_CACHE_MAGIC = b"eleves-cir lark parser 1\n"
_CACHE_FILE = "cir-parser.lark"


def grammar_text() -> str:
    return (grammar_dir() / "cir.lark").read_text(encoding="utf-8")


def build_parser(text: str | None = None, strict: bool = False) -> lark.Lark:
    """Build the LALR parser from the grammar (strict: lark's conflict and collision checks)."""
    return lark.Lark(grammar_text() if text is None else text, strict=strict, **_LARK_OPTIONS)


def parser_cache_key(text: str) -> str:
    """What a stored parser depends on: the grammar text, the options, lark's and Python's
    versions (as lark's own ``cache=`` option keys it)."""
    import hashlib
    import sys
    opts = repr(sorted(_LARK_OPTIONS.items()))
    s = "\0".join((text, opts, lark.__version__, repr(sys.version_info[:2])))
    return hashlib.sha256(s.encode("utf-8")).hexdigest()


def _load_stored_parser(path: Path, key: str) -> lark.Lark | None:
    """The parser stored at ``path`` for ``key``, or None: missing, stale (another grammar,
    options or version), truncated or damaged (its checksum) files are all a miss."""
    import hashlib
    import io
    try:
        data = path.read_bytes()
    except (OSError, ValueError):
        return None
    head, sep, rest = data.partition(b"\n")
    if head + b"\n" != _CACHE_MAGIC or not sep:
        return None
    stored_key, _, rest = rest.partition(b"\n")
    digest, _, payload = rest.partition(b"\n")
    if stored_key != key.encode() or digest != hashlib.sha256(payload).hexdigest().encode():
        return None
    try:
        return lark.Lark.load(io.BytesIO(payload))
    except Exception:  # noqa: BLE001 - whatever a damaged pickle raises: build instead
        return None


def _store_parser(path: Path, key: str, parser: lark.Lark) -> None:
    """Store ``parser`` atomically (a temporary file, then a rename); silently skipped when the
    cache cannot be written."""
    import hashlib
    import io
    buf = io.BytesIO()
    parser.save(buf)
    payload = buf.getvalue()
    blob = _CACHE_MAGIC + key.encode() + b"\n" + hashlib.sha256(payload).hexdigest().encode() + b"\n"
    write_cache_file(path, blob + payload, ".cir-parser.")


@functools.lru_cache(maxsize=1)
def _lark() -> lark.Lark:
    """The parser: loaded from the project's cache (``ELEVES_CACHE``/lark) when a parser of this
    grammar is stored there, else built (about 0.7 s) and stored for the next process."""
    text = grammar_text()
    key = parser_cache_key(text)
    d = cache_subdir("lark")
    path = d / _CACHE_FILE if d is not None else None
    if path is not None:
        parser = _load_stored_parser(path, key)
        if parser is not None:
            return parser
    parser = build_parser(text)
    if path is not None:
        _store_parser(path, key, parser)
    return parser


# ---------------------------------------------------------------------------------------------
# a file's parse, going on after syntax errors

_MAX_SYNTAX_ERRORS = 20
# The heuristics and the blanking read the whole text once per error: on a very large file the
# errors stop after about this many characters read (4 errors of a 1 MB file, 20 of 200 kB).
_RECOVERY_BUDGET = 4_000_000
_KEPT_LINE_ENDS = 4  # the line ends whose parser state is kept (the last ones)


class _Pass:
    """One left-to-right parse of a file (with a newline in front) that can go on after a syntax
    error.

    The loop is lark's own (each token of the contextual lexer fed to the LALR parser), which
    also keeps the parser's state stack at the last few line ends (an ``_NL`` token, before it
    is fed).  :meth:`resume` goes on from the line end before a given line, in the text with the
    lines from there on changed: the tokens before that line end and the parser's states are
    those that parsing the changed text from its start would have, so the parse goes on exactly
    as a new parse of the changed text would, without reading the lines before again.
    """

    def __init__(self, grammar: lark.Lark, text: str):
        self.grammar = grammar
        self.ip = grammar.parse_interactive(text, start="start")
        self.line_ends: deque = deque(maxlen=_KEPT_LINE_ENDS)
        self.error: lark.exceptions.UnexpectedInput | None = None
        self.reparses = 0  # parses of the text from its start again (no kept line end before it)

    def run(self):
        """Parse on to the end: the tree, or None and ``self.error``."""
        ip = self.ip
        state = ip.parser_state
        stack = state.state_stack  # changed in place by feed_token
        feed = state.feed_token
        keep = self.line_ends.append
        self.error = None
        tok = None
        try:
            for tok in ip.lexer_thread.lex(state):
                if tok.type == "_NL":
                    keep((tok, stack[:]))
                feed(tok)
            end = Token.new_borrow_pos("$END", "", tok) if tok else Token("$END", "", 0, 1, 1)
            return feed(end, True)
        except lark.exceptions.UnexpectedInput as exc:
            exc.interactive_parser = ip  # as lark's parse does: the heuristics ask what it accepts
            self.error = exc
            return None

    def resume(self, text: str, lines: list[str], line: int) -> None:
        """Set the parse to go on in ``text`` (``"\\n"`` and ``lines``), whose lines from file line
        ``line`` on have changed, from the last line end before that line.  No tree is built
        any more (after an error only further errors count)."""
        while self.line_ends:
            tok, stack = self.line_ends.pop()
            if tok.line <= line:  # lexer line tok.line is file line tok.line - 1
                break
        else:  # no kept line end before the change (a '+' first on line 1 makes the newline in
            # front a continuation, and the change starts on line 1): go on from the text's start
            self.reparses += 1
            self.ip = self.grammar.parse_interactive(text, start="start")
            self._without_tree()
            return
        k = tok.line  # the line end's position in ``text``: its line and column are unchanged
        at = (1 + sum(map(len, lines[:k - 2])) + (k - 2) if k >= 2 else 0) + tok.column - 1
        self.ip = self.grammar.parse_interactive(text, start="start")
        lc = self.ip.lexer_thread.state.line_ctr
        lc.char_pos, lc.line, lc.column, lc.line_start_pos = at, k, tok.column, at - tok.column + 1
        self._without_tree(stack)

    def _without_tree(self, stack: list | None = None) -> None:
        state = self.ip.parser_state
        conf = copy(state.parse_conf)
        conf.callbacks = {}  # the parser's states only: no tree node is made
        state.parse_conf = conf
        if stack is not None:
            state.state_stack = stack
            state.value_stack = [None] * (len(stack) - 1)


def _parse_tree(text: str, file: str):
    """Parse a whole file, collecting up to 20 syntax errors in one pass.

    After an error, the parse goes on as if the statement that holds it were blank (see
    :func:`~eleves_cir.language.syntax_errors.blank_statement`): the messages are those of parsing that
    text again from its start, which an earlier version did once per error.
    """
    grammar = _lark()
    run = _Pass(grammar, "\n" + text)
    tree = run.run()
    if run.error is None:
        return tree
    lines = [ln[:-1] if ln.endswith("\r") else ln for ln in text.split("\n")]
    read = len(text)
    diags = []
    seen: set[int] = set()
    budget = _RECOVERY_BUDGET
    while True:
        diag, stop = syntax_error(run.error, file, lines, grammar)
        diags.append(diag)
        line = diag.span.line if diag.span else 0
        budget -= read
        if stop or line in seen or len(diags) >= _MAX_SYNTAX_ERRORS or budget <= 0:
            break
        seen.add(line)
        new_lines = blank_statement(lines, line)
        if new_lines == lines:
            break
        start = statement_start(lines, line)
        lines = new_lines
        work = "\n".join(lines)
        read = len(work)
        run.resume("\n" + work, lines, start)
        run.run()
        if run.error is None:
            break
    raise ModelError(diags)


# ---------------------------------------------------------------------------------------------
# the entry points

_PARSED: dict[tuple[str, str], tuple] = {}  # (file, text) -> statements: the library is read often
_PARSED_MAX_TEXT = 256_000
_PARSED_MAX_ENTRIES = 64

# the library's statements on disk (statement_store): the names its tests use
_STORE_MAGIC = statement_store.MAGIC
_statements_key = statement_store.code_key


@functools.lru_cache(maxsize=1)
def _grammar_key() -> str:
    return parser_cache_key(grammar_text())


def _library_store(file: str, text: str) -> Path | None:
    """Where the statements of ``file`` are kept, if it is one of the library's files."""
    return statement_store.store_path(file, text, _grammar_key())


def parse_text(text: str, file: str) -> list:
    """Parse one file's text into a list of statements (component definitions included).

    Parsing is a pure function of (file, text); the results for small texts are kept, so that
    compiling many systems (sweeps, tests) reads each library file once; those of the library's
    files are also kept on disk (:mod:`eleves_cir.language.statement_store`).
    """
    SourceRegistry.add(file, text)
    key = (file, text)
    cached = _PARSED.get(key)
    if cached is not None:
        return list(cached)
    stored = _library_store(file, text)
    out = statement_store.load(stored) if stored is not None else None
    if out is None:
        out = ast_builder.statements(_parse_tree(text, file), file, text)
        if stored is not None:
            statement_store.store(stored, out)
    if len(text) <= _PARSED_MAX_TEXT:
        if len(_PARSED) >= _PARSED_MAX_ENTRIES:
            _PARSED.pop(next(iter(_PARSED)))
        _PARSED[key] = tuple(out)
    return out


_PLAIN_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*")
_PLAIN_NUMBER = re.compile(r"(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


def parse_expr(text: str, file: str = "<expr>") -> E.Expr:
    """Parse one expression (used by the ``.net`` reader and ``--set``)."""
    # most fields of a .net are one name or one plain number: the same tree, without the parser
    if _PLAIN_NAME.fullmatch(text):
        return E.Sym(text, span=Span(file, 1, 1, 1, len(text) + 1))
    if _PLAIN_NUMBER.fullmatch(text):
        value = float(text)
        if math.isfinite(value):
            return E.Num(value, None, span=Span(file, 1, 1, 1, len(text) + 1))
    return ast_builder.expression(_expr_tree(text, file), file)


def parse_metric(text: str, file: str = "<metric>") -> E.Expr:
    """Parse a metric's expression: the language's, with the reductions (``final(vx)``,
    ``mean(r, 20, 35)``: :data:`~eleves_cir.language.expr.REDUCTIONS`) allowed."""
    if _PLAIN_NAME.fullmatch(text) or _PLAIN_NUMBER.fullmatch(text):
        return parse_expr(text, file)
    return ast_builder.expression(_expr_tree(text, file), file, metric=True)


def _expr_tree(text: str, file: str) -> lark.Tree:
    """The parse tree of one expression; a syntax error is a ModelError at its position."""
    grammar = _lark()
    try:
        return grammar.parse(text, start="expr")
    except lark.exceptions.UnexpectedInput as exc:
        lines = [ln.rstrip("\r") for ln in text.split("\n")]
        raise ModelError(syntax_error(exc, file, lines, grammar, shift=0)[0]) from None
