"""The error catalogue: each bad netlist in ``cases/`` must fail with the message it declares.

A case is ``cases/NNN_short_name.cir``; its first lines are comments read by this test::

    * expect: <a substring of the rendered error>     (one or more lines)
    * at: <line>  or  * at: <file>:<line>             (where the first error must point)

The rendered error must start with ``path:line:col:`` of that line, quote the source line and put a
caret under it; every diagnostic must carry a position.  See README.md.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import ModelError, SourceRegistry
from eleves_cir.language.parser import display_path

CASES = Path(__file__).resolve().parent / "cases"
ALL = sorted(CASES.glob("[0-9][0-9][0-9]_*.cir"))


def _header(path: Path) -> tuple[list[str], Path, int]:
    expects: list[str] = []
    at: tuple[Path, int] | None = None
    for line in path.read_text(encoding="utf-8").splitlines():
        m = re.match(r"\*\s*expect:\s?(.*)$", line)
        if m:
            expects.append(m.group(1).rstrip())
            continue
        m = re.match(r"\*\s*at:\s*(?:(\S+):)?(\d+)\s*$", line)
        if m:
            at = ((path.parent / m.group(1)) if m.group(1) else path, int(m.group(2)))
            continue
        break
    assert expects and at is not None, f"{path.name}: needs '* expect:' and '* at:' header lines"
    return expects, at[0], at[1]


def test_catalogue_is_large_enough():
    assert len(ALL) >= 45
    numbers = [p.name[:3] for p in ALL]
    assert len(numbers) == len(set(numbers)), "case numbers must be unique"


@pytest.mark.parametrize("case", ALL, ids=[p.stem for p in ALL])
def test_case(case: Path):
    expects, where, line = _header(case)
    with pytest.raises(ModelError) as info:
        compile_file(case)
    err = info.value
    text = err.render()
    for e in expects:
        assert e in text, f"expected {e!r} in:\n{text}"
    head = f"{display_path(where)}:{line}:"
    assert text.startswith(head), f"expected the error to start with {head!r}:\n{text}"
    assert "Traceback" not in text
    for d in err.diagnostics:
        assert d.span is not None, f"a diagnostic without a position: {d.message}"
        assert d.span.line >= 1 and d.span.col >= 1
    # the first diagnostic quotes its source line and puts a caret under the column
    first = err.diagnostics[0]
    lines = text.splitlines()
    src = SourceRegistry.line(first.span.file, first.span.line)
    assert src is not None
    assert lines[1] == "    " + src.replace("\t", " ")
    assert lines[2].startswith("    " + " " * (first.span.col - 1) + "^")


def test_independent_errors_are_all_reported_in_source_order():
    """One run reports every independent problem (PyBaMM / Yosys ``check`` style), in order."""
    for name, count in (("023_several_syntax_errors.cir", 3), ("109_many_independent_errors.cir", 5)):
        with pytest.raises(ModelError) as info:
            compile_file(CASES / name)
        diags = info.value.diagnostics
        assert len(diags) == count, info.value.render()
        lines = [d.span.line for d in diags]
        assert lines == sorted(lines) and len(set(lines)) == count
        assert info.value.render().endswith(f"{count} errors")
