"""The parser's recovery after syntax errors, and its modules.

A file with several syntax errors is parsed once (``parser._parse_tree``): after each error the
parse goes on from the line end before the statement that holds it, as if that statement were
blank.  Its messages must be those of parsing the blanked text again from its start, the way the
errors were once found (one whole parse per error): :func:`_reparsed` below is that way, kept as
the reference.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import lark
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eleves_cir.errors import ModelError
from eleves_cir.language import parser as P
from eleves_cir.language.syntax_errors import blank_statement, syntax_error

ROOT = Path(__file__).resolve().parents[2]
CASES = ROOT / "tests" / "errors" / "cases"
EXAMPLES = ROOT / "netlists" / "examples"
SOURCES = [p.read_text(encoding="utf-8") for p in sorted(EXAMPLES.glob("*.cir"))]


def _reparsed(text: str, file: str) -> list:
    """The syntax errors of ``text`` found by parsing it again from its start after each error,
    with the statement holding the error blanked (the reference for the one-pass recovery)."""
    grammar = P._lark()
    lines = [ln[:-1] if ln.endswith("\r") else ln for ln in text.split("\n")]
    work, diags, seen, budget = text, [], set(), P._RECOVERY_BUDGET
    while True:
        try:
            grammar.parse("\n" + work, start="start")
        except lark.exceptions.UnexpectedInput as exc:
            diag, stop = syntax_error(exc, file, lines, grammar)
            diags.append(diag)
            line = diag.span.line if diag.span else 0
            budget -= len(work)
            if stop or line in seen or len(diags) >= P._MAX_SYNTAX_ERRORS or budget <= 0:
                break
            seen.add(line)
            new_lines = blank_statement(lines, line)
            if new_lines == lines:
                break
            lines = new_lines
            work = "\n".join(lines)
            continue
        break
    return diags


def _one_pass(text: str, file: str) -> list:
    try:
        P._parse_tree(text, file)
    except ModelError as err:
        return list(err.diagnostics)
    return []


def test_several_errors_in_one_pass(monkeypatch):
    """Case 023's three errors: every token of the file is read once (only the line end before
    each blanked statement again), where parsing again read the lines before each error."""
    text = (CASES / "023_several_syntax_errors.cir").read_text(encoding="utf-8")
    lexed: list[tuple] = []
    real = lark.lexer.LexerThread.lex

    def recording(self, parser_state):
        for tok in real(self, parser_state):
            lexed.append((tok.type, tok.line, tok.column))
            yield tok
    monkeypatch.setattr(lark.lexer.LexerThread, "lex", recording)
    passes: list[object] = []
    real_init = P._Pass.__init__

    def init(self, *a):
        passes.append(self)
        real_init(self, *a)
    monkeypatch.setattr(P._Pass, "__init__", init)
    diags = _one_pass(text, "023.cir")
    assert len(diags) == 3
    assert len(passes) == 1 and passes[0].reparses == 0
    again = {t for t in lexed if lexed.count(t) > 1}
    assert {t[0] for t in again} == {"_NL"}
    assert len(lexed) - len(set(lexed)) <= len(diags)
    assert [(d.message, d.span, d.hint) for d in diags] == [
        (d.message, d.span, d.hint) for d in _reparsed(text, "023.cir")]


@pytest.mark.parametrize("case", sorted(CASES.glob("[0-9][0-9][0-9]_*.cir")), ids=lambda p: p.stem)
def test_the_catalogue_errors_are_those_of_parsing_again(case):
    text = case.read_text(encoding="utf-8")
    assert _one_pass(text, case.name) == _reparsed(text, case.name)


_TOKEN = re.compile(r"\s+|[A-Za-z_][A-Za-z0-9_.]*|\d+\.?\d*(?:[eE][+-]?\d+)?[A-Za-z]*|\S")
_INSERTS = ["(", ")", "=", ",", "\n", "\n+", "+", "*", ".ends", ".component c (", ".end", '"',
            "[", "]", "->", "when", "1k", "\f", "\t", ";", "é"]


@st.composite
def _damaged(draw):
    """An example netlist with several of its lines damaged (so several errors, often)."""
    lines = draw(st.sampled_from(SOURCES)).split("\n")
    for _ in range(draw(st.integers(2, 8))):
        i = draw(st.integers(0, len(lines) - 1))
        toks = _TOKEN.findall(lines[i])
        j = draw(st.integers(0, len(toks)))
        op = draw(st.sampled_from(["delete", "insert", "duplicate", "line"]))
        if op == "delete" and j < len(toks):
            del toks[j]
        elif op == "duplicate" and j < len(toks):
            toks.insert(j, toks[j])
        elif op == "line":
            lines.insert(i, lines[i])
        else:
            toks.insert(j, draw(st.sampled_from(_INSERTS)))
        if op != "line":
            lines[i] = "".join(toks)
    return "\n".join(lines)


@settings(max_examples=300, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(_damaged())
def test_recovery_gives_the_errors_of_parsing_again(text):
    assert _one_pass(text, "damaged.cir") == _reparsed(text, "damaged.cir")


def test_the_modules_import_in_any_order():
    """includes imports the parser where it parses; the parser re-exports the loader's names."""
    code = ("import eleves_cir.language.includes as I, eleves_cir.language.parser as P; "
            "assert P.load_program is I.load_program and P.Program is I.Program; "
            "from eleves_cir.language.parser import GROUND_NODE, display_path, default_search_path")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
