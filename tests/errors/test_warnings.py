"""The warning catalogue: netlists that compile but are likely wrong, and what they must say.

``warnings/NNN_short_name.cir`` compiles (no error) and gives warnings; its first lines say which,
in the format of the error catalogue (``cases/``, see README.md)::

    * warn: <a substring of the rendered warnings>     (one or more lines)
    * at: <line>                                       (where the first warning must point)
    * count: <number of warnings>

The warnings are the compiler's (``Compiled.warnings``, then ``Compiled.analysis_warnings``, in
the order ``elevesc check`` prints them).  Each is ``path:line:col: warning: message`` with the
source line and a caret, like an error.  The other tests hold the warnings to what they must not
say: the project's own netlists give none, and a free mechanical end is not one.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import SourceRegistry
from eleves_cir.language.parser import display_path

from ..conftest import NETLISTS

HERE = Path(__file__).resolve().parent / "warnings"
ALL = sorted(HERE.glob("[0-9][0-9][0-9]_*.cir"))


def _header(path: Path) -> tuple[list[str], int, int]:
    warns: list[str] = []
    at = count = None
    for line in path.read_text(encoding="utf-8").splitlines():
        m = re.match(r"\*\s*warn:\s?(.*)$", line)
        if m:
            warns.append(m.group(1).rstrip())
            continue
        m = re.match(r"\*\s*(at|count):\s*(\d+)\s*$", line)
        if m:
            if m.group(1) == "at":
                at = int(m.group(2))
            else:
                count = int(m.group(2))
            continue
        break
    assert warns and at is not None and count is not None, \
        f"{path.name}: needs '* warn:', '* at:' and '* count:' header lines"
    return warns, at, count


def _warnings(path: Path):
    c = compile_file(path)
    return list(c.warnings) + list(c.analysis_warnings)


def test_the_catalogue_has_cases():
    assert len(ALL) >= 7
    numbers = [p.name[:3] for p in ALL]
    assert len(numbers) == len(set(numbers))


@pytest.mark.parametrize("case", ALL, ids=[p.stem for p in ALL])
def test_case(case: Path):
    expects, line, count = _header(case)
    ws = _warnings(case)
    text = "\n".join(w.render() for w in ws)
    assert len(ws) == count, text
    for e in expects:
        assert e in text, f"expected {e!r} in:\n{text}"
    head = f"{display_path(case)}:{line}:"
    assert text.startswith(head), f"expected the warnings to start with {head!r}:\n{text}"
    for w in ws:
        assert w.severity == "warning"
        assert w.span is not None and w.span.line >= 1 and w.span.col >= 1
        r = w.render().splitlines()
        assert r[0].startswith(f"{w.span}: warning: ") and ": error:" not in r[0]
        src = SourceRegistry.line(w.span.file, w.span.line)
        assert src is not None
        assert r[1] == "    " + src.replace("\t", " ")
        assert r[2].startswith("    " + " " * (w.span.col - 1) + "^")


SHIPPED = sorted(p for p in NETLISTS.rglob("*.cir")
                 if "lib" not in p.relative_to(NETLISTS).parts and p.with_suffix(".net").exists())


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_the_projects_netlists_give_no_warning(path):
    """Among them, the free wheels of the traction and propulsion EVs (a shaft one port
    touches, read by an .output) and netlists written with node 0."""
    assert _warnings(path) == []


def _write(tmp_path, body: str) -> Path:
    p = tmp_path / "m.cir"
    p.write_text('.include "electrical.cir"\n.include "rotational.cir"\n' + body
                 + ".tran step=1m stop=1\n", encoding="utf-8")
    return p


@pytest.mark.parametrize("body", [
    # a free mechanical end: an inertia on a shaft nothing else touches (no case twin)
    "T1 s torque_source T=1\nJ1 s inertia J=1\nJ2 free inertia J=1\n",
    # an open terminal whose voltage an .output reads: meant (an open-circuit voltage)
    "V1 a 0 vsource V=1\nR1 a tip resistor R=1k\n.output v = tip.v\n",
    # node 0 with one port: it is the ground, not a cut
    "V1 a 0 vsource V=1\nR1 a gnd resistor R=1k\nG0 gnd ground\n",
    # a port left open with its declared default
    "V1 a 0 vsource V=1\nR1 a 0 resistor R=1k\n",
])
def test_what_is_not_a_warning(tmp_path, body):
    assert _warnings(_write(tmp_path, body)) == []


def test_a_one_port_node_is_warned_when_its_output_is_elsewhere(tmp_path):
    """The exemption reads the node's own variable: an output of another place is no excuse."""
    ws = _warnings(_write(tmp_path, "V1 a 0 vsource V=1\nR1 a tip resistor R=1k\n"
                                    ".output i = R1.p.i\n"))
    assert [w.message for w in ws] == [
        "node 'tip' has only one connection, port R1.n: no current can flow through it"]


@pytest.mark.parametrize("name", ["140_csv_missing_fed_to_a_library_component.cir",
                                  "141_table_parameter_names_no_table.cir",
                                  "143_unknown_component_no_cascade.cir"])
def test_a_users_mistake_is_reported_once_at_the_users_line(name):
    """No cascade: not the library's uses of a table that failed, not the missing driver or
    ground of an instance whose component is unknown (one error per mistake, in the user's
    file)."""
    from eleves_cir.errors import ModelError
    case = HERE.parent / "cases" / name
    with pytest.raises(ModelError) as info:
        compile_file(case)
    diags = info.value.diagnostics
    mistakes = {"140": 1, "141": 1, "143": 2}[name[:3]]  # 143: signal_sine, and 'grund'
    assert len(diags) == mistakes, info.value.render()
    assert all(d.span.file == display_path(case) for d in diags)
