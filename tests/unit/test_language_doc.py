"""docs/language.md is the language's reference: it must hold every directive and keyword of the
grammar, every function of the expression table, every setting, number suffix, unit word and
domain, each directive and function with an example; and every complete example in it (a block
marked ``cir``) must compile, without a warning.  The README links to it.

The lists come from the code (``grammar/cir.lark``, ``expr.FUNCTIONS``, ``units.PREFIXES``...),
so that a directive or a function added there and not documented here fails this test.
"""

from __future__ import annotations

import re

import pytest

from eleves_cir.compiler.passes import DOMAINS, TABLE_SETTINGS, compile_file
from eleves_cir.compiler.settings import SETTINGS
from eleves_cir.language import expr as E
from eleves_cir.language.units import PREFIXES, UNITS
from eleves_cir.paths import grammar_dir

from ..conftest import ROOT

DOC = ROOT / "docs" / "language.md"


def _doc() -> str:
    return DOC.read_text(encoding="utf-8")


def grammar_directives() -> list[str]:
    """The directives of the grammar: its keyword terminals (``_KW_PARAM: /\\.param.../i``)."""
    text = (grammar_dir() / "cir.lark").read_text(encoding="utf-8")
    return sorted(set(re.findall(r"^_KW_\w+:\s*/\\(\.[a-z]+)", text, re.M)))


def grammar_keywords() -> list[str]:
    """The words of the grammar's rules written as literals ("when"i)."""
    text = (grammar_dir() / "cir.lark").read_text(encoding="utf-8")
    rules = "\n".join(ln.split("//")[0] for ln in text.splitlines()
                      if not re.match(r"\s*[A-Z_]+(\.\d+)?\s*:", ln))  # rules, not terminals
    return sorted(set(re.findall(r'"([A-Za-z]+)"i?', rules)))


def _sections(doc: str) -> dict[str, str]:
    """``### `.name` `` heading -> the text of its section."""
    out: dict[str, str] = {}
    parts = re.split(r"^(#{2,3} .*)$", doc, flags=re.M)
    for head, body in zip(parts[1::2], parts[2::2]):
        if head.startswith("### "):
            for name in re.findall(r"`(\.[a-z]+)`", head):
                out[name] = body
    return out


def undocumented(doc: str) -> list[str]:
    """Everything of the language that ``doc`` does not show as it must."""
    missing: list[str] = []
    sections = _sections(doc)
    for d in grammar_directives():
        body = sections.get(d)
        if body is None:
            missing.append(f"directive {d}: no '### `{d}`' section")
        elif "```cir" not in body:
            missing.append(f"directive {d}: its section has no example")
    for kw in grammar_keywords():
        if not re.search(rf"`[^`]*\b{kw}\b[^`]*`", doc):
            missing.append(f"keyword {kw}")
    for fn in E.FUNCTIONS:
        row = re.search(rf"^\| `{re.escape(fn)}\(.*$", doc, re.M)
        cells = [c.strip() for c in row.group(0).strip("|").split("|")] if row else []
        if len(cells) < 3 or not cells[2].startswith("`") or f"{fn}(" not in cells[2]:
            missing.append(f"function {fn}: no table row '| `{fn}(...)` | value | `example` |'")
    for fn in E.REDUCTIONS:
        if not re.search(rf"^\| `{re.escape(fn)}\(.*\| `\.metric [^`]*{fn}\(", doc, re.M):
            missing.append(f"reduction {fn}: no table row '| `{fn}(...)` | value | "
                           "`.metric ...` |'")
    # inline code spans (the fenced blocks taken out first: their backticks do not pair)
    words = set(re.findall(r"`([^`\n]+)`", re.sub(r"^```.*?^```", "", doc, flags=re.M | re.S)))
    for name in (*E.CONSTANTS, E.TIME, *DOMAINS, "in", "out", *(st.name for st in SETTINGS),
                 *TABLE_SETTINGS, *PREFIXES, *UNITS, "uic", "0"):
        if name not in words:
            missing.append(f"name {name}: not shown as `{name}`")
    for op in ("+", "-", "*", "/", "^", "<", "<=", ">", ">=", "==", "!=", "->", ";", "+"):
        if f"`{op}`" not in doc:
            missing.append(f"operator {op}")
    return missing


def test_the_lists_come_from_the_code():
    """Not vacuous: the grammar's directives and keywords are found, all of them."""
    ds = grammar_directives()
    assert {".include", ".param", ".state", ".var", ".mode", ".fire", ".in", ".component",
            ".ends", ".output", ".table", ".tran", ".options", ".end"} <= set(ds)
    assert "when" in grammar_keywords()
    assert {"lookup_slope", "clamp", "if"} <= set(E.FUNCTIONS)


def test_everything_is_documented():
    assert undocumented(_doc()) == []


@pytest.mark.parametrize("cut", [
    ("| `lookup_slope(table, x)`", "function lookup_slope"),
    ("### `.fire`", "directive .fire"),
    ("`meg`", "name meg"),
    ("`max_firings`", "name max_firings"),
    ("| `time_to(x, level)`", "reduction time_to"),
])
def test_the_check_finds_what_is_missing(cut):
    text, what = cut
    doc = _doc()
    assert text in doc
    assert any(m.startswith(what) for m in undocumented(doc.replace(text, "removed")))


def _examples(doc: str) -> list[tuple[int, str]]:
    out = []
    for m in re.finditer(r"^```cir\n(.*?)^```", doc, re.M | re.S):
        out.append((doc[:m.start()].count("\n") + 1, m.group(1)))
    return out


EXAMPLES = _examples(_doc())


def test_there_are_examples():
    assert len(EXAMPLES) >= 20


@pytest.mark.parametrize("line, text", EXAMPLES, ids=[f"line{n}" for n, _ in EXAMPLES])
def test_every_example_compiles(tmp_path, line, text):
    p = tmp_path / "example.cir"
    p.write_text(text, encoding="utf-8")
    compiled = compile_file(p)
    assert list(compiled.warnings) + list(compiled.analysis_warnings) == []
    assert compiled.net.places


def test_the_readme_links_it():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "(docs/language.md)" in readme
