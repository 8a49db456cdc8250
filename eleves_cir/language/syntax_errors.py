"""Syntax errors in words: lark's parse errors as positioned messages that say what was expected
("an expression", "the end of the line"), name the statement they are in, and catch the usual
slips (an unknown directive, an unclosed string or unit, a '.component' not closed by '.ends',
text after '.end', '**' for a power, "did you mean").

Recovery (the parser's, see :func:`eleves_cir.language.parser._parse_tree`) goes on after an error as if
the statement holding it were blank: :func:`blank_statement` says which lines that is.
"""

from __future__ import annotations

import re

import lark
from lark import Token

from ..errors import Diagnostic, Span, did_you_mean

# terminal names as a person would say them
_WORDS = {
    "NAME": "a name", "NUMBER": "a number", "STRING": 'a quoted string ("...")',
    "UNIT": "a unit in brackets ([V])", "_NL": "the end of the line", "$END": "the end of the file",
    "COMPARE": "a comparison (<, <=, >, >=, ==, !=)", "WHEN": "'when'",
}
_OPERAND = {"NAME", "NUMBER", "LPAR"}
_OPERATORS = {"PLUS", "MINUS", "STAR", "SLASH", "CIRCUMFLEX", "COMPARE"}
DIRECTIVES = (".include", ".param", ".state", ".var", ".mode", ".fire", ".in", ".component", ".ends",
              ".output", ".table", ".tran", ".options", ".ac", ".end", ".metric")


def _terminal_word(name: str, grammar: lark.Lark) -> str:
    w = _WORDS.get(name)
    if w is not None:
        return w
    if name.startswith("_KW_"):
        return "'." + name[4:].lower() + "'"
    try:
        pat = grammar.get_terminal(name).pattern
    except KeyError:
        return name.lower()
    return "'" + pat.value + "'" if pat.type == "str" else name.lower()


def _join_or(words: list[str]) -> str:
    if len(words) <= 1:
        return "".join(words)
    return ", ".join(words[:-1]) + " or " + words[-1]


def _expected_words(expected, grammar: lark.Lark) -> str:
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
    for w in sorted(_terminal_word(n, grammar) for n in exp):
        if w not in words:
            words.append(w)
    if end:
        words.append("the end of the line")
    return _join_or(words)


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


def statement_start(lines: list[str], line: int) -> int:
    """The first physical line of the statement that holds ``line`` (``+`` continues a line)."""
    while line > 1 and line - 1 < len(lines) and lines[line - 1].lstrip().startswith("+"):
        line -= 1
    return line


def _statement_word(lines: list[str], line: int) -> str | None:
    """The directive that opens the statement holding ``line`` (``.param``), or None."""
    start = statement_start(lines, line)
    if not 1 <= start <= len(lines):
        return None
    m = re.match(r"\s*(\.[A-Za-z]+)", lines[start - 1])
    return m.group(1).lower() if m and m.group(1).lower() in DIRECTIVES else None



# SPICE's directives that this language writes otherwise: the hint says how (a "did you mean"
# offered '.mode' for '.model' and '.in' for '.ic' and '.print')
_OUTPUT_HINT = ("write '.output NAME = expression' for each column (a node's voltage a.v, a "
                "port's current R1.p.i); elevesc run -o FILE writes them, --plot DIR draws them")
SPICE_DIRECTIVES = {
    ".subckt": "SPICE's .subckt is '.component NAME (p n : electrical)' here, closed by '.ends'",
    ".model": "SPICE's .model: a component takes its parameters on the instance line (elevesc "
              "lib NAME lists them); a model of your own is a '.component'",
    ".ic": "SPICE's .ic: a state's initial value is a parameter of its instance (capacitor v0=, "
           "inductor i0=, inertia w0=); '.tran ... start=op' starts from the operating point",
    ".nodeset": "Newton's first guess of a '.var' is its '= guess'; every run starts from the "
                "declared initial values",
    ".print": _OUTPUT_HINT, ".plot": _OUTPUT_HINT, ".probe": _OUTPUT_HINT, ".save": _OUTPUT_HINT,
    ".op": "the operating point is a command: elevesc op FILE",
    ".dc": "a DC sweep is elevesc sweep FILE --grid NAME=LO:HI:N with a '.metric', or elevesc op "
           "--set NAME=VALUE for one point",
    ".meas": "SPICE's .meas is '.metric NAME = expression' here (final, max, mean, time_to, ...)",
    ".measure": "SPICE's .measure is '.metric NAME = expression' here (final, max, mean, "
                "time_to, ...)",
    ".lib": "write '.include \"file.cir\"'",
}

def syntax_error(exc: lark.exceptions.UnexpectedInput, file: str, lines: list[str],
                 grammar: lark.Lark, shift: int = 1) -> tuple[Diagnostic, bool]:
    """lark's error ``exc`` as a diagnostic in words; the flag says whether recovery should stop.

    ``lines``: the text as parsed (after the statements of earlier errors were blanked), without
    the newline the parser reads in front of it, which ``shift`` takes off the positions.
    ``grammar``: the parser, which names its anonymous terminals ('=', '(').
    """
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
                              SPICE_DIRECTIVES.get(word.lower())
                              or did_you_mean(word.lower(), DIRECTIVES)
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
            hint = f"expected {_expected_words(allowed, grammar)}"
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
        hint = f"expected {_expected_words(expected, grammar)}" if expected else None
        prev = lines[line - 1][col - 2] if 1 <= line <= len(lines) and 2 <= col <= len(
            lines[line - 1]) + 1 else ""
        if tok.type == "STAR" and prev == "*":
            hint = "a power is written with '^': x^2"
        elif tok.type == "EQUAL" and prev and prev in "<>!=":
            hint = "comparisons are <, <=, >, >=, == and !=; they belong in conditions"
        elif where in (".tran", ".options", ".ac", ".table") and expected == {"EQUAL"}:
            hint = "expected '=': settings are written name=value, for instance step=10u"
        elif where == ".include" and "STRING" in expected:
            hint = 'expected the file name in double quotes: .include "file.cir"'
        elif where == ".fire" and "WHEN" in expected:
            hint = f"expected {_expected_words(expected, grammar)}: .fire from -> to when condition"
        elif expected == {"EQUAL"} or expected == {"EQUAL", "_NL", "$END"}:
            pass
        return Diagnostic(msg, span, hint), False
    return Diagnostic(f"syntax error: {_printable(str(exc))}", span), False


def blank_statement(lines: list[str], line: int) -> list[str]:
    """Lines with the statement holding ``line`` made harmless, so parsing can go on past it.

    Line numbers stay the same; a broken ``.component`` line becomes an empty definition's
    header and a broken ``.ends`` a bare ``.ends``, so that nesting is kept.
    """
    out = list(lines)
    start = statement_start(out, line)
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
