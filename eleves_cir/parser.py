"""Stage 1: read ``.cir`` text into :mod:`eleves_cir.syntax` dataclasses, following ``.include``.

The grammar is ``grammar/cir.lark`` (LALR, strict: see :func:`build_parser`).  Parse errors become a
:class:`~eleves_cir.errors.ModelError` at ``file:line:col`` saying what was expected in words.
"""

from __future__ import annotations

import contextlib
import decimal
import difflib
import functools
import math
import os
import re
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

import lark
from lark import Token, Transformer_NonRecursive, v_args

from . import expr as E  # noqa: N812
from . import syntax as S  # noqa: N812
from .errors import Diagnostic, ModelError, SourceRegistry, Span, did_you_mean
from .paths import cache_subdir, grammar_dir, library_dir
from .units import UnitError, split_suffix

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
    import tempfile
    buf = io.BytesIO()
    parser.save(buf)
    payload = buf.getvalue()
    blob = _CACHE_MAGIC + key.encode() + b"\n" + hashlib.sha256(payload).hexdigest().encode() + b"\n"
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=".cir-parser.", dir=path.parent)
        with os.fdopen(fd, "wb") as f:
            f.write(blob + payload)
        os.replace(tmp, path)
        tmp = None
    except OSError:
        pass
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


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


# terminal names as a person would say them
_WORDS = {
    "NAME": "a name", "NUMBER": "a number", "STRING": 'a quoted string ("...")',
    "UNIT": "a unit in brackets ([V])", "_NL": "the end of the line", "$END": "the end of the file",
    "COMPARE": "a comparison (<, <=, >, >=, ==, !=)", "WHEN": "'when'",
}
_OPERAND = {"NAME", "NUMBER", "LPAR"}
_OPERATORS = {"PLUS", "MINUS", "STAR", "SLASH", "CIRCUMFLEX", "COMPARE"}
DIRECTIVES = (".include", ".param", ".state", ".var", ".mode", ".fire", ".in", ".component", ".ends",
              ".output", ".table", ".tran", ".options", ".end")
# SPICE's ground: an instance's node written 0 is tied to the ground (its voltage is 0)
GROUND_NODE = "0"
_SPICE_TYPES = {"r": ("resistor", "R"), "c": ("capacitor", "C"), "l": ("inductor", "L"),
                "v": ("vsource", "V"), "i": ("isource", "I")}


def _spice_value_error(name: str, words: list[str], span: Span) -> tuple[str, Span, str]:
    """SPICE's ``R1 a b 1k``: the value where this language puts the component's type."""
    value = words[-1]
    kind = _SPICE_TYPES.get(name[:1].lower())
    nodes = " ".join(words[:-1])
    if kind is not None:
        hint = (f"write {name} {nodes} {kind[0]} {kind[1]}={value}: the type comes after the "
                "nodes, and values are named (elevesc lib " + kind[0] + " lists them)")
    else:
        hint = (f"write {name} {nodes} TYPE NAME={value}: the type comes after the nodes, and "
                "values are named (elevesc lib lists the types)")
    return (f"instance '{name}': '{value}' stands where the component's type goes", span, hint)


def _terminal_word(name: str) -> str:
    w = _WORDS.get(name)
    if w is not None:
        return w
    if name.startswith("_KW_"):
        return "'." + name[4:].lower() + "'"
    try:
        pat = _lark().get_terminal(name).pattern
    except KeyError:
        return name.lower()
    return "'" + pat.value + "'" if pat.type == "str" else name.lower()


def _join_or(words: list[str]) -> str:
    if len(words) <= 1:
        return "".join(words)
    return ", ".join(words[:-1]) + " or " + words[-1]


def _expected_words(expected) -> str:
    """What the parser would have accepted, in words, grouped (an expression, an operator...)."""
    exp = set(expected)
    words: list[str] = []
    if _OPERAND <= exp:
        exp -= _OPERAND | {"MINUS"}
        words.append("an expression")
    ops = _OPERATORS & exp
    if len(ops) >= 3:
        exp -= ops
        words.append("an operator (+ - * / ^)")
    kws = {n for n in exp if n.startswith("_KW_")}
    if len(kws) >= 4:
        exp -= kws
        words.append("a statement")
    end = bool({"_NL", "$END"} & exp)
    exp -= {"_NL", "$END"}
    for w in sorted(_terminal_word(n) for n in exp):
        if w not in words:
            words.append(w)
    if end:
        words.append("the end of the line")
    return _join_or(words)


class _ToAst(Transformer_NonRecursive):
    """Lark tree -> frozen dataclasses, keeping spans (line numbers shifted by the lead newline)."""

    def __init__(self, file: str, shift: int = 1):
        super().__init__()
        self.file = file
        self.shift = shift  # parse_text puts a newline in front of the text
        self.diags: list[Diagnostic] = []

    def _error(self, message: str, span: Span, hint: str | None = None) -> None:
        self.diags.append(Diagnostic(message, span, hint))

    def _span(self, meta_or_token) -> Span:
        m = meta_or_token
        line = getattr(m, "line", None) or 1 + self.shift
        col = getattr(m, "column", None) or 1
        end_line = getattr(m, "end_line", None) or line
        end_col = getattr(m, "end_column", None) or col + 1
        return Span(self.file, max(1, line - self.shift), col, max(1, end_line - self.shift), end_col)

    def _tok(self, t: Token) -> Span:
        return self._span(t)

    # ----- expressions
    def number(self, children):
        (tok,) = children
        text = str(tok)
        i = len(text)
        while i > 0 and (text[i - 1].isalpha() or text[i - 1] in "µΩ"):
            i -= 1
        # an exponent such as 1e3 is digits after 'e': keep it in the mantissa
        mantissa, suffix = text[:i], text[i:]
        try:
            mult, unit = split_suffix(suffix)
        except UnitError as exc:
            self._error(str(exc), self._tok(tok))
            mult, unit = 1.0, None
        # decimal arithmetic keeps 10u exactly 1e-05 (float(10)*1e-6 is not)
        try:
            value = float(Decimal(mantissa) * Decimal(repr(mult)))
        except (decimal.DecimalException, ValueError):
            value = math.inf
        if not math.isfinite(value):
            self._error(f"number '{text}' is too large", self._tok(tok))
            value = 0.0
        return E.Num(value, unit, span=self._tok(tok))

    def name(self, children):
        (tok,) = children
        return E.Sym(str(tok), span=self._tok(tok))

    @v_args(meta=True)
    def call(self, meta, children):
        fn, *args = children
        args = tuple(a for a in args if a is not None)
        span = self._span(meta)
        if str(fn) not in E.FUNCTIONS:
            self._error(f"unknown function '{fn}'", self._tok(fn),
                        did_you_mean(str(fn), E.FUNCTIONS)
                        or "functions: " + ", ".join(sorted(E.FUNCTIONS)))
            return E.Call(str(fn), args, span=span)
        lo, hi = E.FUNCTIONS[str(fn)]
        if not lo <= len(args) <= hi:
            want = str(lo) if lo == hi else f"{lo} to {hi}"
            self._error(f"{fn}() takes {want} argument{'s' if hi > 1 else ''}, "
                        f"{len(args)} given", span)
        return E.Call(str(fn), args, span=span)

    def _bin(op):  # noqa: N805 - a factory of methods
        @v_args(meta=True)
        def f(self, meta, children):
            a, b = children
            return E.Bin(op, a, b, span=self._span(meta))
        return f

    add, sub, mul, div, pow = _bin("+"), _bin("-"), _bin("*"), _bin("/"), _bin("^")

    @v_args(meta=True)
    def compare(self, meta, children):
        a, op, b = children
        return E.Bin(str(op), a, b, span=self._span(meta))

    @v_args(meta=True)
    def neg(self, meta, children):
        return E.Neg(children[0], span=self._span(meta))

    # ----- statements
    @staticmethod
    def _opt(children, kind):
        return next((c for c in children if isinstance(c, Token) and c.type == kind), None)

    def _unit(self, children):
        u = self._opt(children, "UNIT")
        return str(u)[1:-1].strip() if u is not None else None

    def _doc(self, children):
        s = self._opt(children, "STRING")
        return str(s)[1:-1] if s is not None else None

    @v_args(meta=True)
    def include(self, meta, children):
        return S.Include(str(children[0])[1:-1], self._span(meta))

    @v_args(meta=True)
    def param_decl(self, meta, children):
        return S.ParamDecl(str(children[0]), children[1], self._unit(children), self._doc(children),
                           self._span(meta))

    @v_args(meta=True)
    def param_required(self, meta, children):
        return S.ParamDecl(str(children[0]), None, self._unit(children), self._doc(children),
                           self._span(meta))

    @v_args(meta=True)
    def state_decl(self, meta, children):
        return S.StateDecl(str(children[0]), children[1], self._unit(children), self._doc(children),
                           self._span(meta))

    @v_args(meta=True)
    def var_decl(self, meta, children):
        guess = next((c for c in children[1:] if isinstance(c, E.Expr)), None)
        return S.VarDecl(str(children[0]), guess, self._unit(children), self._doc(children),
                         self._span(meta))

    @v_args(meta=True)
    def mode_decl(self, meta, children):
        names = tuple(str(c) for c in children)
        return S.ModeDecl(names[:-1], names[-1], self._span(meta))

    def names(self, children):
        return tuple(str(c) for c in children)

    @v_args(meta=True)
    def fire(self, meta, children):
        ins, outs, guard = children[0], children[1], children[-1]
        return S.Fire(ins, outs, guard, self._span(meta))

    @v_args(meta=True)
    def in_equation(self, meta, children):
        modes, lhs, rhs = children
        return S.Equation(lhs, rhs, self._span(meta), modes)

    @v_args(meta=True)
    def equation(self, meta, children):
        return S.Equation(children[0], children[1], self._span(meta))

    @v_args(meta=True)
    def port_group(self, meta, children):
        *port_toks, domain_tok, direction, default = children
        ports = tuple(S.Port(str(p), str(domain_tok), str(direction) if direction else None,
                             default, self._tok(p)) for p in port_toks)
        return ("ports", ports)

    @v_args(meta=True)
    def component(self, meta, children):
        name = children[0]
        ports: list[S.Port] = []
        body = []
        end_name = None
        for c in children[1:]:
            if isinstance(c, tuple) and c and c[0] == "ports":
                ports.extend(c[1])
            elif c is None:
                continue
            elif isinstance(c, Token) and c.type == "NAME":
                end_name = c
            else:
                body.append(c)
        if end_name is not None and str(end_name) != str(name):
            self._error(f"'.ends {end_name}' closes component '{name}'", self._tok(end_name),
                        f"write '.ends {name}' (or a bare '.ends')")
        return S.ComponentDef(str(name), tuple(ports), tuple(body), self._span(meta), "", self.file)

    @v_args(meta=True)
    def override(self, meta, children):
        return S.Override(str(children[0]), children[1], self._span(meta))

    @v_args(meta=True)
    def instance(self, meta, children):
        name, *rest = children
        toks = [c for c in rest if isinstance(c, Token)]
        overrides = tuple(c for c in rest if isinstance(c, S.Override))
        type_tok = toks[-1]
        if type_tok.type == "NUMBER":  # SPICE's 'R1 a b 1k': a value where the type goes
            self._error(*_spice_value_error(str(name), [str(t) for t in toks], self._tok(type_tok)))
        for t in toks[:-1]:
            if t.type == "NUMBER" and str(t) != GROUND_NODE:
                self._error(f"node '{t}': a node's name starts with a letter or '_'; the only "
                            f"number that is a node is {GROUND_NODE}, the ground", self._tok(t),
                            f"write n{t} (for instance) for SPICE's node {t}")
        nodes = tuple(S.NodeRef(str(t), self._tok(t)) for t in toks[:-1])
        return S.Instance(str(name), nodes, str(type_tok), self._tok(type_tok), overrides,
                          self._span(meta))

    @v_args(meta=True)
    def output(self, meta, children):
        return S.Output(str(children[0]), children[1], self._span(meta))

    @v_args(meta=True)
    def point(self, meta, children):
        return (children[0], children[1])

    @v_args(meta=True)
    def setting(self, meta, children):
        key, value = children
        if isinstance(value, Token):
            value = str(value)[1:-1]
        return S.Setting(str(key), value, self._span(meta))

    @v_args(meta=True)
    def table_points(self, meta, children):
        return S.TableDecl(str(children[0]), tuple(children[1:]), (), self._span(meta))

    @v_args(meta=True)
    def table_file(self, meta, children):
        return S.TableDecl(str(children[0]), (), tuple(children[1:]), self._span(meta))

    def tran_value(self, children):
        (tok,) = children
        return self.number([tok]) if tok.type == "NUMBER" else self.name([tok])

    @v_args(meta=True)
    def tran(self, meta, children):
        values = [c for c in children if not isinstance(c, S.Setting)]
        settings = [c for c in children if isinstance(c, S.Setting)]
        if values:
            settings = self._positional_tran(values, settings, self._span(meta)) + settings
        return S.Analysis("tran", tuple(settings), self._span(meta))

    def _positional_tran(self, values: list, named: list, span: Span) -> list:
        """SPICE's ``.tran TSTEP TSTOP [TSTART] [UIC]`` as named settings.  ``uic`` (use the
        initial conditions) is what every run does: it is accepted and changes nothing.  A fourth
        number is SPICE's TMAX, which a fixed-step solver reads otherwise: refused, with the named
        form that says what is meant."""
        if isinstance(values[-1], E.Sym) and values[-1].name.lower() == "uic":
            values = values[:-1]
        for v in values:
            if isinstance(v, E.Sym):  # values in order are numbers: a name is a setting's
                if v.name.lower() in ("step", "stop", "start", "interval"):
                    self._error(f"syntax error in '.tran': '{v.name}' without '='", v.span or span,
                                f"settings are written name=value, for instance {v.name}=10u")
                else:
                    self._error(f"'.tran': '{v.name}' where a number goes; values in order are "
                                "numbers (.tran 10u 5m)", v.span or span,
                                f"a parameter goes in a named setting: step={v.name}"
                                + (" ('uic' may only come last)" if v.name.lower() == "uic" else ""))
                return []
        if len(values) > 3:
            step, stop, start, tmax = (self._text(v) for v in values[:4])
            finer = (f".tran step={tmax} stop={stop} start={start} interval={step} (steps of "
                     "TMAX, a sample every TSTEP)")
            plain = f".tran {step} {stop} {start} (TMAX is not smaller than the step)"
            v4 = values[:4]
            if len(values) > 4:
                hint = "write .tran step=... stop=... start=... interval=..."
            elif all(isinstance(v, E.Num) for v in v4) and v4[3].value >= v4[0].value:
                hint = f"write {plain}"
            elif all(isinstance(v, E.Num) for v in v4):
                hint = f"write {finer}"
            else:
                hint = f"write {finer}, or {plain}"
            self._error("'.tran' takes at most three values in order (step stop start); a fourth "
                        "is SPICE's TMAX, the largest internal step, which this fixed-step solver "
                        "does not have", values[3].span or span, hint)
            values = values[:3]
        if len(values) < 2 and not any(st.name == "stop" for st in named):
            self._error("'.tran' with values in order needs the step and the stop time: "
                        ".tran step stop [start]", values[0].span if values else span,
                        f"for instance: .tran {self._text(values[0]) if values else '10u'} 5m, "
                        "or .tran step=10u stop=5m")
        keys = ("step", "stop", "start")
        return [S.Setting(k, v, v.span or span) for k, v in zip(keys, values)]

    @staticmethod
    def _text(e: E.Expr) -> str:
        """A positional value as it was written (its source text when it has one)."""
        sp = getattr(e, "span", None)
        if sp is not None and sp.line == sp.end_line:
            line = SourceRegistry.line(sp.file, sp.line)
            if line is not None and sp.end_col <= len(line) + 1:
                return line[sp.col - 1:sp.end_col - 1]
        return E.to_text(e)

    @v_args(meta=True)
    def options(self, meta, children):
        return S.Analysis("options", tuple(children), self._span(meta))

    def end(self, children):
        return None  # SPICE's '.end': nothing follows it (the grammar allows comments only)

    def start(self, children):
        return [c for c in children if c is not None]


def _token_words(tok: Token) -> str:
    """A token as a person would name it: "name 'x'", "number '1u'", "end of the line"."""
    kind = tok.type
    if kind == "$END":
        return "end of the file"
    if kind == "_NL":
        return "end of the line"
    text = _printable(str(tok))
    if kind == "NAME":
        return f"name '{text}'"
    if kind == "NUMBER":
        return f"number '{text}'"
    if kind == "STRING":
        return f"string {text}"
    if kind == "UNIT":
        return f"unit {text}"
    return f"'{text}'"


def _printable(text: str) -> str:
    return "".join(c if c.isprintable() else f"U+{ord(c):04X}" for c in text)


_COMPONENT_RE = re.compile(r"\s*\.component(?![A-Za-z0-9_])\s*([A-Za-z_][A-Za-z0-9_]*)?", re.I)
_ENDS_RE = re.compile(r"\s*\.ends(?![A-Za-z0-9_])", re.I)


def _open_components(lines: list[str], before: int) -> list[tuple[str, int]]:
    """The component definitions still open before line ``before`` (1-based): (name, line)."""
    stack: list[tuple[str, int]] = []
    for k in range(min(before - 1, len(lines))):
        ln = lines[k]
        m = _COMPONENT_RE.match(ln)
        if m:
            stack.append((m.group(1) or "?", k + 1))
        elif _ENDS_RE.match(ln) and stack:
            stack.pop()
    return stack


_END_RE = re.compile(r"\s*\.end(?![A-Za-z0-9_])", re.I)


def _end_before(lines: list[str], line: int) -> int | None:
    """The line of a top-level ``.end`` before line ``line`` (1-based), or None."""
    stack = 0
    for k in range(min(line - 1, len(lines))):
        ln = lines[k]
        if _COMPONENT_RE.match(ln):
            stack += 1
        elif _ENDS_RE.match(ln):
            stack = max(0, stack - 1)
        elif _END_RE.match(ln) and not stack:
            return k + 1
    return None


def _statement_start(lines: list[str], line: int) -> int:
    """The first physical line of the statement that holds ``line`` (``+`` continues a line)."""
    while line > 1 and line - 1 < len(lines) and lines[line - 1].lstrip().startswith("+"):
        line -= 1
    return line


def _statement_word(lines: list[str], line: int) -> str | None:
    """The directive that opens the statement holding ``line`` (``.param``), or None."""
    start = _statement_start(lines, line)
    if not 1 <= start <= len(lines):
        return None
    m = re.match(r"\s*(\.[A-Za-z]+)", lines[start - 1])
    return m.group(1).lower() if m and m.group(1).lower() in DIRECTIVES else None


def _syntax_error(exc: lark.exceptions.UnexpectedInput, file: str, lines: list[str],
                  shift: int = 1) -> tuple[Diagnostic, bool]:
    """A lark error as a diagnostic in words; the flag says whether recovery should stop."""
    def clamp(n) -> int:
        return n if isinstance(n, int) and n > 0 else 1

    line = clamp((exc.line or 0) - shift if isinstance(exc.line, int) else 1)
    col = clamp(exc.column)
    span = Span(file, line, col, line, col + 1)
    end_at = _end_before(lines, line)
    if end_at is not None:  # the parser took a top-level '.end': nothing but comments may follow
        text = lines[line - 1] if 1 <= line <= len(lines) else ""
        start = len(text) - len(text.lstrip()) + 1
        return Diagnostic(f"'.end' (line {end_at}) ends the file: this line after it would not be "
                          "read", Span(file, line, start, line, max(start + 1, len(text) + 1)),
                          "delete the '.end' (it is optional), or move this line before it; after "
                          "'.end' only comments may follow"), True
    where = _statement_word(lines, line)
    ctx = f" in '{where}'" if where else ""
    if isinstance(exc, lark.exceptions.UnexpectedCharacters):
        text = lines[line - 1] if 1 <= line <= len(lines) else ""
        rest = text[col - 1:]
        ch = exc.char if isinstance(exc.char, str) else rest[:1]
        if ch == '"':
            return Diagnostic("syntax error: string not closed: the closing '\"' is missing", span,
                              'a string ends on its own line: "like this"'), False
        if ch == "[":
            return Diagnostic("syntax error: unit not closed: the closing ']' is missing", span,
                              "a unit is written in brackets on one line: [V*s/rad]"), False
        m = re.match(r"\.[A-Za-z_][A-Za-z0-9_]*", rest)
        if m and (col == 1 or not text[:col - 1].strip()):
            word = m.group(0)
            span = Span(file, line, col, line, col + len(word))
            return Diagnostic(f"unknown directive '{word}'", span,
                              did_you_mean(word.lower(), DIRECTIVES)
                              or "directives: " + " ".join(DIRECTIVES)), False
        shown = _printable(ch) if ch not in ("\n", "") else "end of line"
        allowed = set(getattr(exc, "allowed", None) or ())
        if ch == "\r":
            hint = "a carriage return without a line feed: save the file with LF or CRLF line ends"
        elif ch.isalpha() and not ch.isascii():
            hint = "names are made of ASCII letters, digits, '_' and '.'"
        elif ch in "'`":
            hint = 'strings are written in double quotes: "like this"'
        elif allowed and len(allowed) <= 3:
            hint = f"expected {_expected_words(allowed)}"
        else:
            hint = None
        return Diagnostic(f"syntax error{ctx}: unexpected character '{shown}'", span, hint), False
    if isinstance(exc, lark.exceptions.UnexpectedToken):
        tok = exc.token
        expected = set(exc.expected or ())
        ip = getattr(exc, "interactive_parser", None)
        if ip is not None:
            # LALR merges look-ahead sets: ask the parser what it really accepts here
            try:
                expected = set(ip.accepts()) or expected
            except Exception:  # noqa: BLE001 - a better list is a nicety, never a new failure
                pass
        if tok.type == "$END":
            el, ec = getattr(tok, "end_line", None), getattr(tok, "end_column", None)
            if isinstance(el, int) and el - shift >= 1 and isinstance(ec, int) and ec > 0:
                line, col = el - shift, ec
            else:
                line = max(1, len(lines) - (1 if lines and not lines[-1] else 0))
                col = len(lines[line - 1]) + 1 if 1 <= line <= len(lines) else 1
            span = Span(file, line, col, line, col + 1)
            open_ = _open_components(lines, len(lines) + 1)
            if open_:
                name, at = open_[-1]
                head = lines[at - 1] if at <= len(lines) else ""
                start = len(head) - len(head.lstrip()) + 1
                return Diagnostic(f"component '{name}' is not closed: '.ends' is missing",
                                  Span(file, at, start, at, start + len(".component")),
                                  f"end the definition with '.ends {name}'",
                                  (f"the file ends at line {line}",)), True
        elif tok.type == "_NL":
            span = Span(file, line, col, line, col + 1)
        else:
            span = Span(file, line, col, line, col + max(1, len(str(tok).split("\n")[0])))
        if tok.type == "_KW_COMPONENT":
            open_ = _open_components(lines, line)
            if open_:
                name, at = open_[-1]
                return Diagnostic(f"'.component' inside the definition of '{name}' (line {at}): "
                                  "definitions do not nest", span,
                                  f"is '.ends' missing? close '{name}' with '.ends {name}' first"), True
        if tok.type == "_KW_END":
            open_ = _open_components(lines, line)
            if open_:
                name, at = open_[-1]
                return Diagnostic(f"'.end' inside the definition of '{name}' (line {at}): '.end' "
                                  "ends the file", span, f"a definition ends with '.ends {name}'"
                                  ), False
        if tok.type == "_KW_ENDS" and "_KW_ENDS" not in expected:
            if not _open_components(lines, line):
                return Diagnostic("'.ends' without a '.component' to close", span,
                                  "remove it, or open the definition with '.component NAME (ports)'"
                                  ), False
        msg = f"syntax error{ctx}: unexpected {_token_words(tok)}"
        hint = f"expected {_expected_words(expected)}" if expected else None
        prev = lines[line - 1][col - 2] if 1 <= line <= len(lines) and 2 <= col <= len(
            lines[line - 1]) + 1 else ""
        if tok.type == "STAR" and prev == "*":
            hint = "a power is written with '^': x^2"
        elif tok.type == "EQUAL" and prev and prev in "<>!=":
            hint = "comparisons are <, <=, >, >=, == and !=; they belong in conditions"
        elif where in (".tran", ".options", ".table") and expected == {"EQUAL"}:
            hint = "expected '=': settings are written name=value, for instance step=10u"
        elif where == ".include" and "STRING" in expected:
            hint = 'expected the file name in double quotes: .include "file.cir"'
        elif where == ".fire" and "WHEN" in expected:
            hint = f"expected {_expected_words(expected)}: .fire from -> to when condition"
        elif expected == {"EQUAL"} or expected == {"EQUAL", "_NL", "$END"}:
            pass
        return Diagnostic(msg, span, hint), False
    return Diagnostic(f"syntax error: {_printable(str(exc))}", span), False


def _blank_statement(lines: list[str], line: int) -> list[str]:
    """Lines with the statement holding ``line`` made harmless, so parsing can go on past it.

    Line numbers stay the same; a broken ``.component`` line becomes an empty definition's
    header and a broken ``.ends`` a bare ``.ends``, so that nesting is kept.
    """
    out = list(lines)
    start = _statement_start(out, line)
    end = min(line, len(out))
    while end < len(out) and out[end].lstrip().startswith("+"):
        end += 1
    if not 1 <= start <= len(out):
        return out
    first = out[start - 1]
    if _COMPONENT_RE.match(first):
        out[start - 1] = ".component _ ()"
    elif _ENDS_RE.match(first):
        out[start - 1] = ".ends"
    else:
        out[start - 1] = ""
    for k in range(start, end):
        out[k] = ""
    return out


_MAX_SYNTAX_ERRORS = 20
_RECOVERY_BUDGET = 4_000_000  # characters re-parsed to find further syntax errors


def _parse_tree(text: str, file: str):
    """Parse a whole file, collecting up to 20 syntax errors (one re-parse past each)."""
    lines = text.split("\n")
    lines = [ln[:-1] if ln.endswith("\r") else ln for ln in lines]
    work = text
    diags: list[Diagnostic] = []
    seen: set[int] = set()
    budget = _RECOVERY_BUDGET
    while True:
        try:
            tree = _lark().parse("\n" + work, start="start")
        except lark.exceptions.UnexpectedInput as exc:
            diag, stop = _syntax_error(exc, file, lines)
            diags.append(diag)
            line = diag.span.line if diag.span else 0
            budget -= len(work)
            if stop or line in seen or len(diags) >= _MAX_SYNTAX_ERRORS or budget <= 0:
                break
            seen.add(line)
            new_lines = _blank_statement(lines, line)
            if new_lines == lines:
                break
            lines = new_lines
            work = "\n".join(lines)
            continue
        if not diags:
            return tree
        break
    raise ModelError(diags)


def _transform(tree, file: str, shift: int):
    t = _ToAst(file, shift)
    try:
        out = t.transform(tree)
    except lark.exceptions.VisitError as exc:
        if isinstance(exc.orig_exc, ModelError):
            raise ModelError(t.diags + list(exc.orig_exc.diagnostics)) from None
        raise
    if t.diags:
        raise ModelError(t.diags)
    return out


# The statements of the library's files are also kept on disk (ELEVES_CACHE/parsed), so that a
# process does not parse them again (0.15 s for the whole library, 0.13 s of the paper EV's
# compile): keyed on the file's name and text, the grammar (its parser's key) and the source of
# the modules that make the statements; checksummed, written atomically; a missing, stale or
# damaged file is parsed again.  A user's own netlists are always parsed.
_STORE_MAGIC = b"eleves-cir statements 1\n"
_STORE_MAX_FILES = 256
_STATEMENT_MODULES = ("parser.py", "syntax.py", "expr.py", "units.py", "errors.py", "sources.py")


@functools.lru_cache(maxsize=1)
def _statements_key() -> str | None:
    """What parsed statements depend on besides the text: the grammar and the code."""
    import hashlib
    import sys
    h = hashlib.sha256(parser_cache_key(grammar_text()).encode())
    h.update(repr(sys.version_info[:2]).encode())
    here = Path(__file__).resolve().parent
    try:
        for name in _STATEMENT_MODULES:
            h.update(name.encode() + b"\0" + (here / name).read_bytes())
    except OSError:
        return None
    return h.hexdigest()


def _library_store(file: str, text: str) -> Path | None:
    """Where the statements of ``file`` are kept, if it is one of the library's files."""
    if len(text) > _PARSED_MAX_TEXT:
        return None
    try:
        lib = library_dir().resolve()
        if not (file.startswith("lib/") or Path(file).resolve().is_relative_to(lib)):
            return None
    except (OSError, ValueError, RuntimeError):
        return None
    code = _statements_key()
    d = cache_subdir("parsed") if code is not None else None
    if d is None:
        return None
    import hashlib
    digest = hashlib.sha256(f"{code}\0{file}\0".encode() + text.encode("utf-8", "surrogatepass"))
    return d / f"{digest.hexdigest()[:40]}.pickle"


def _load_statements(path: Path) -> list | None:
    import hashlib
    import pickle
    try:
        data = path.read_bytes()
    except (OSError, ValueError):
        return None
    if not data.startswith(_STORE_MAGIC):
        return None
    digest, _, payload = data[len(_STORE_MAGIC):].partition(b"\n")
    if digest != hashlib.sha256(payload).hexdigest().encode():
        return None
    try:
        out = pickle.loads(payload)
    except Exception:  # noqa: BLE001 - whatever a damaged pickle raises: parse instead
        return None
    return out if isinstance(out, list) else None


def _store_statements(path: Path, out: list) -> None:
    import hashlib
    import pickle
    import tempfile
    try:
        payload = pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, TypeError, RecursionError):
        return
    blob = _STORE_MAGIC + hashlib.sha256(payload).hexdigest().encode() + b"\n" + payload
    tmp = None
    try:
        old = sorted(path.parent.glob("*.pickle"), key=lambda p: p.stat().st_mtime)
        for p in old[: max(0, len(old) - _STORE_MAX_FILES + 1)]:  # the oldest go
            with contextlib.suppress(OSError):
                p.unlink()
        fd, tmp = tempfile.mkstemp(prefix=".statements.", dir=path.parent)
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)
        tmp = None
    except OSError:
        pass
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


_PARSED: dict[tuple[str, str], tuple] = {}  # (file, text) -> statements: the library is read often
_PARSED_MAX_TEXT = 256_000
_PARSED_MAX_ENTRIES = 64


def parse_text(text: str, file: str) -> list:
    """Parse one file's text into a list of statements (component definitions included).

    Parsing is a pure function of (file, text); the results for small texts are kept, so that
    compiling many systems (sweeps, tests) reads each library file once.
    """
    SourceRegistry.add(file, text)
    key = (file, text)
    cached = _PARSED.get(key)
    if cached is not None:
        return list(cached)
    stored = _library_store(file, text)
    out = _load_statements(stored) if stored is not None else None
    if out is None:
        tree = _parse_tree(text, file)
        stmts = _transform(tree, file, 1)
        lines = text.splitlines()
        out = []
        for s in stmts:
            if isinstance(s, S.ComponentDef):
                s = S.ComponentDef(s.name, s.ports, s.body, s.span, _doc_after(lines, s.span.line),
                                   s.file)
            out.append(s)
        if stored is not None:
            _store_statements(stored, out)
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
    try:
        tree = _lark().parse(text, start="expr")
    except lark.exceptions.UnexpectedInput as exc:
        lines = [ln.rstrip("\r") for ln in text.split("\n")]
        raise ModelError(_syntax_error(exc, file, lines, shift=0)[0]) from None
    return _transform(tree, file, 0)


def _doc_after(lines: list[str], header_line: int) -> str:
    """The ``*`` comment lines right after a ``.component`` line: the component's description."""
    doc = []
    for ln in lines[header_line:]:
        s = ln.strip()
        if not s.startswith("*"):
            break
        doc.append(s[1:].strip())
    return "\n".join(doc).strip()


# ---------------------------------------------------------------------------------------------
# loading a system with its includes

@dataclass(frozen=True)
class Program:
    """Everything a system needs: its definitions (by name) and its top-level statements."""

    root: str
    components: dict[str, S.ComponentDef]
    top: S.ComponentDef
    origin_names: dict[str, str]  # display path -> stable name used in the .net


def display_path(p: Path) -> str:
    try:
        return os.path.relpath(p)
    except ValueError:
        return str(p)


def default_search_path() -> list[Path]:
    """Extra include folders from ``$ELEVES_PATH``, then the installed library."""
    extra = [Path(x) for x in os.environ.get("ELEVES_PATH", "").split(os.pathsep) if x]
    return extra + [library_dir()]


def load_program(path: str | Path, search_path: list[Path] | None = None,
                 text: str | None = None) -> Program:
    """Parse ``path`` and everything it includes; collect every error before failing."""
    root = Path(path)
    search = list(search_path or []) + default_search_path()
    components: dict[str, S.ComponentDef] = {}
    origin_names: dict[str, str] = {}
    diags: list[Diagnostic] = []
    done: set[Path] = set()
    root_dir = root.resolve().parent
    lib = library_dir().resolve()

    def origin_of(p: Path) -> str:
        rp = p.resolve()
        try:
            return "lib/" + rp.relative_to(lib).as_posix()
        except ValueError:
            pass
        try:
            return rp.relative_to(root_dir).as_posix()
        except ValueError:
            return os.path.relpath(rp, root_dir).replace(os.sep, "/")

    def load(p: Path, chain: tuple[Path, ...], src_text: str | None = None) -> list:
        disp = display_path(p)
        origin_names[disp] = origin_of(p)
        from .sources import NotUTF8, normalize_source, read_source
        try:  # a byte-order mark and mixed line endings are dropped there, in one place
            body = normalize_source(src_text) if src_text is not None else read_source(p)
        except OSError as exc:
            raise ModelError(f"cannot read '{disp}': {exc.strerror}", Span(disp, 1, 1)) from None
        except NotUTF8 as exc:
            raise ModelError(f"'{disp}' is not UTF-8 text (byte {exc.byte})",
                             Span(disp, exc.line, exc.col), "save the file as UTF-8") from None
        stmts = parse_text(body, disp)
        top: list = []
        for s in stmts:
            if isinstance(s, S.ComponentDef):
                for inner in s.body:
                    if isinstance(inner, S.Include):
                        diags.append(Diagnostic(
                            f"'.include' belongs to the top level of a file, not inside component "
                            f"'{s.name}'", inner.span, "move it before the '.component' line"))
            if isinstance(s, S.Include):
                target = _resolve_include(s, p, search)
                if target is None:
                    dirs = [p.parent, *search]
                    diags.append(Diagnostic(f"include file '{s.path}' not found", s.span,
                                            _include_hint(s.path, dirs)))
                    continue
                rt = target.resolve()
                if rt in chain:
                    names = " -> ".join(display_path(c) for c in chain + (rt,))
                    diags.append(Diagnostic(f"include cycle: {names}", s.span))
                    continue
                if rt in done:
                    continue
                done.add(rt)
                try:
                    top.extend(load(target, chain + (rt,)))
                except ModelError as exc:
                    diags.extend(exc.diagnostics)
            elif isinstance(s, S.ComponentDef):
                prev = components.get(s.name)
                if prev is not None:
                    diags.append(Diagnostic(f"component '{s.name}' is defined twice", s.span,
                                            notes=(f"first defined at {prev.span}",)))
                    continue
                components[s.name] = s
            else:
                top.append(s)
        return top

    rroot = root.resolve()
    done.add(rroot)
    top_stmts = load(root, (rroot,), text)
    if diags:
        raise ModelError(diags)
    disp = display_path(root)
    top = S.ComponentDef("", (), tuple(top_stmts), Span(disp, 1, 1), "", disp)
    return Program(disp, components, top, origin_names)


def _resolve_include(inc: S.Include, including: Path, search: list[Path]) -> Path | None:
    for base in [including.parent, *search]:
        try:
            cand = base / inc.path
            if cand.is_file():
                return cand
        except (OSError, ValueError):  # a NUL in the name, a name too long
            return None
    return None


def _include_hint(name: str, dirs: list[Path]) -> str:
    """A "did you mean" among the .cir files of the searched folders, and where we looked."""
    files: set[str] = set()
    for d in dirs:
        try:
            files |= {f.name for f in d.glob("*.cir")}
        except OSError:
            pass
    close = difflib.get_close_matches(Path(name).name, sorted(files), n=2, cutoff=0.8) \
        if "\x00" not in name else []
    hint = "did you mean " + " or ".join(f"'{c}'" for c in close) + "?" if close else None
    where = "searched next to the including file, then: " + ", ".join(display_path(d)
                                                                         for d in dirs[1:])
    return f"{hint} ({where})" if hint else where
