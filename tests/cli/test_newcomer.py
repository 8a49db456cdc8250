"""What a newcomer tripped on (issue 13, part 5), through the command line (click's CliRunner).

compile of a .net, the library file a missing .include needs, one error for a missing table CSV,
warnings from check / compile / run (a node with one connection, no .tran), SPICE's habits
end to end, and what ``elevesc lib NAME`` tells about a component's variables.
"""

from __future__ import annotations

import re

import pytest
from click.testing import CliRunner

from eleves_cir.cli.main import main
from eleves_cir.compiler.library import describe, list_components
from eleves_cir.language import syntax as S
from eleves_cir.language.parser import display_path

from ..conftest import EXAMPLES


@pytest.fixture
def runner():
    return CliRunner()


def _write(tmp_path, text: str, name: str = "m.cir"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _at(p) -> str:
    """How diagnostics name the file ``p`` (relative to the current folder)."""
    return display_path(p)


def _diagnostic_lines(out: str, kind: str) -> list[str]:
    return [ln for ln in out.splitlines() if re.match(rf"\S+:\d+:\d+: {kind}: ", ln)]


# ---------------------------------------------------------------------------------------------
# compile of what is already compiled

def test_compile_of_a_net_says_run_it(runner, tmp_path):
    r = runner.invoke(main, ["compile", str(EXAMPLES / "rc_step.net")])
    assert r.exit_code == 2, r.output
    assert "is already compiled: run it with 'elevesc run " in r.output
    assert "syntax error" not in r.output and "Traceback" not in r.output
    assert len(r.output.strip().splitlines()) == 2  # the error and its hint


def test_compile_of_a_net_under_another_name(runner, tmp_path):
    p = _write(tmp_path, (EXAMPLES / "rc_step.net").read_text(encoding="utf-8"), "model.cir")
    r = runner.invoke(main, ["compile", str(p), "-o", str(tmp_path / "x.net")])
    assert r.exit_code == 2 and "is already compiled" in r.output, r.output
    assert not (tmp_path / "x.net").exists()


def test_a_net_still_checks_and_runs(runner, tmp_path):
    r = runner.invoke(main, ["check", str(EXAMPLES / "rc_step.net")])
    assert r.exit_code == 0, r.output


# ---------------------------------------------------------------------------------------------
# includes and tables

def test_a_missing_include_names_the_library_file(runner, tmp_path):
    p = _write(tmp_path, '.include "rotational.cir"\nM1 a b c shaft th pmsm_dq\n'
                         'J1 shaft inertia J=1\n')
    r = runner.invoke(main, ["check", str(p)])
    assert r.exit_code == 1
    assert f"{_at(p)}:2:19: error: unknown component 'pmsm_dq'" in r.output
    assert "hint: 'pmsm_dq' is in motors_ac.cir: add .include \"motors_ac.cir\"" in r.output
    # and the include it names is the one that works
    fixed = _write(tmp_path, '.include "motors_ac.cir"\n' + p.read_text(), "fixed.cir")
    r = runner.invoke(main, ["compile", str(fixed), "-o", "-"])
    assert "unknown component" not in r.output


def test_a_missing_table_csv_is_one_error_at_the_users_line(runner, tmp_path):
    p = _write(tmp_path, '.include "controls.cir"\n.include "mechanics.cir"\n'
                         '.include "vehicles.cir"\n'
                         '.table udds file="udds_missing.csv" x=time y=speed\n'
                         'D1 v F vref driver cycle=udds kp=1000\n'
                         'S1 body v velocity_sensor\nF1 body F force_signal\n'
                         'V1 body vehicle_longitudinal\n.tran step=1m stop=1\n')
    r = runner.invoke(main, ["check", str(p)])
    assert r.exit_code == 1
    errors = _diagnostic_lines(r.output, "error")
    assert errors == [f"{_at(p)}:4:13: error: table 'udds': cannot read CSV file 'udds_missing.csv'"]
    assert "lib" not in r.output.replace("udds", "")  # nothing inside the installed library


# ---------------------------------------------------------------------------------------------
# warnings

GND_TYPO = """\
.include "electrical.cir"
V1 a gnd vsource V=1
R0 a b resistor R=1k
C1 b gnd capacitor C=1u
R1 b GND resistor R=1k
G0 gnd ground
.output vc = b.v
.tran step=10u stop=1m
"""


@pytest.mark.parametrize("command", ["check", "compile", "run"])
def test_a_node_with_one_connection_is_a_warning(runner, tmp_path, command, monkeypatch):
    monkeypatch.chdir(tmp_path)
    p = _write(tmp_path, GND_TYPO)
    args = {"check": ["check", str(p)], "compile": ["compile", str(p)],
            "run": ["run", str(p), "-o", str(tmp_path / "r.csv"), "--backend", "numpy"]}[command]
    r = runner.invoke(main, args)
    assert r.exit_code == 0, r.output
    warn = f"{_at(p)}:5:6: warning: node 'GND' has only one connection, port R1.n: no current can " \
           "flow through it"
    assert warn in r.stderr
    lines = r.stderr.splitlines()
    k = lines.index(warn)
    assert lines[k + 1] == "    R1 b GND resistor R=1k"
    assert lines[k + 2] == "         ^~~"
    assert lines[k + 3] == "  hint: did you mean 'gnd'?"
    assert "error" not in r.stderr


NO_TRAN = '.include "electrical.cir"\nV1 a 0 vsource V=1\nR1 a 0 resistor R=1k\n' \
          '.output i = R1.p.i\n'


def test_check_warns_when_there_is_no_tran(runner, tmp_path):
    """A warning, exit 0: the netlist is right, and run can take --step and --stop."""
    p = _write(tmp_path, NO_TRAN)
    r = runner.invoke(main, ["check", str(p)])
    assert r.exit_code == 0, r.output
    assert f"{_at(p)}:4:1: warning: no '.tran' analysis in '{_at(p)}': 'elevesc run' will need --step " \
           "and --stop" in r.stderr
    assert "hint: add a line such as '.tran step=10u stop=5m'" in r.stderr
    r = runner.invoke(main, ["check", str(_write(tmp_path, NO_TRAN + ".tran 1u 1m\n", "ok.cir"))])
    assert r.exit_code == 0 and "warning" not in r.output, r.output


def test_run_without_tran(runner, tmp_path):
    p = _write(tmp_path, NO_TRAN)
    out = tmp_path / "r.csv"
    r = runner.invoke(main, ["run", str(p), "-o", str(out), "--backend", "numpy"])
    assert r.exit_code == 2 and "no step or stop time" in r.output
    assert "warning" not in r.output  # the error says it
    r = runner.invoke(main, ["run", str(p), "-o", str(out), "--backend", "numpy",
                             "--step", "1e-4", "--stop", "1e-3"])
    assert r.exit_code == 0, r.output
    assert "warning" not in r.output  # the command line gave the analysis


# ---------------------------------------------------------------------------------------------
# SPICE's habits, end to end

def test_a_spice_style_netlist_runs(runner, tmp_path):
    p = _write(tmp_path, '* RC, as SPICE users write it\n.include "electrical.cir"\n'
                         "V1 in 0 vstep V1=10\nR1 in out resistor R=1k\nC1 out 0 capacitor C=1u\n"
                         ".output vc = out.v\n.tran 1u 5m uic\n.end\n")
    out = tmp_path / "r.csv"
    r = runner.invoke(main, ["run", str(p), "-o", str(out), "--backend", "numpy"])
    assert r.exit_code == 0, r.output
    assert "warning" not in r.output
    last = out.read_text().strip().splitlines()[-1].split(",")
    assert float(last[0]) == pytest.approx(5e-3)
    assert float(last[1]) == pytest.approx(10 * (1 - 2.718281828459045 ** -5), rel=1e-5)


@pytest.mark.parametrize("text, message, at", [
    ("V1 a 0 vsource V=1\nR1 a b 1k\n", "write R1 a b resistor R=1k", "3:8"),
    ("V1 a 0 vsource V=1\nR1 a 2 resistor\n", "the only number that is a node is 0", "3:6"),
    ("V1 a 0 vsource V=1\n.end\nR1 a 0 resistor\n", "'.end' (line 3) ends the file", "4:1"),
    ("V1 a 0 vsource V=1\n.tran 1u 5m 0 0.1u\n", "step=0.1u stop=5m start=0 interval=1u",
     "3:15"),
])
def test_spice_habits_that_are_refused_say_what_to_write(runner, tmp_path, text, message, at):
    p = _write(tmp_path, '.include "electrical.cir"\n' + text)
    r = runner.invoke(main, ["check", str(p)])
    assert r.exit_code == 1
    assert r.output.startswith(f"{_at(p)}:{at}: error: "), r.output
    assert message in r.output and "Traceback" not in r.output


# ---------------------------------------------------------------------------------------------
# elevesc lib NAME

def test_lib_lists_the_internal_variables_with_units_and_docs(runner):
    r = runner.invoke(main, ["lib", "pmsm_dq"])
    assert r.exit_code == 0, r.output
    out = r.output
    assert "variables:" in out
    for name, unit, doc in (("vd", "V", "d-axis voltage"), ("vq", "V", "q-axis voltage"),
                            ("Tm", "N*m", "electromagnetic torque on the rotor")):
        assert re.search(rf"^  {name}\s+\[{re.escape(unit)}\]  {doc}$", out, re.M), out
    assert re.search(r"^  id\s+\(initial 0\) \[A\]  d-axis current$", out, re.M)
    assert "X1 a b c shaft theta pmsm_dq" in out
    assert "X1.Tm" in out and ".output Tm = X1.Tm" in out
    assert re.search(r"^  shaft\s+rotational\s+NODE\.w \[rad/s\], X1\.shaft\.tau \[N\*m\]", out,
                     re.M)


def test_lib_shows_every_declared_name_of_every_component():
    comps = list_components()
    for c in comps:
        text = describe(c.name, comps)
        d = c.definition
        assert " ".join(["X1", *(p.name for p in d.ports), c.name]) in text, c.name
        for decl in d.of_type(S.StateDecl) + d.of_type(S.VarDecl):
            assert re.search(rf"^  {re.escape(decl.name)}\s", text, re.M), (c.name, decl.name)
            assert f"X1.{decl.name}" in text
            if decl.unit:
                assert f"[{decl.unit}]" in text
            if decl.doc:
                assert decl.doc in text, (c.name, decl.name)


def test_what_lib_shows_is_what_an_output_reads(runner, tmp_path):
    """The instance line of lib binds the nodes in its order, and X1.Tm is an output."""
    p = _write(tmp_path, '.include "motors_ac.cir"\n.include "electrical.cir"\n'
                         '.include "rotational.cir"\n'
                         "X1 a b c shaft theta pmsm_dq\nVa a 0 vsource V=10\n"
                         "Vb b 0 vsource V=-5\nVc c 0 vsource V=-5\nJ1 shaft inertia J=0.1\n"
                         ".output Tm = X1.Tm\n.output vd = X1.vd\n.output ia = X1.a.i\n"
                         ".output w = shaft.w\n.output theta = theta\n.tran 10u 1m\n")
    r = runner.invoke(main, ["run", str(p), "-o", str(tmp_path / "r.csv"), "--backend", "numpy"])
    assert r.exit_code == 0, r.output
    head = (tmp_path / "r.csv").read_text().splitlines()[0]
    assert head == "time,Tm,vd,ia,w,theta"


@pytest.mark.parametrize("command", ["run", "check"])
def test_a_net_named_cir_is_told_apart(runner, tmp_path, command):
    p = _write(tmp_path, (EXAMPLES / "rc_step.net").read_text(encoding="utf-8"), "model.cir")
    r = runner.invoke(main, [command, str(p), "-o", str(tmp_path / "r.csv")] if command == "run"
                      else [command, str(p)])
    assert r.exit_code == 2, r.output
    assert "holds a compiled .net, not a netlist" in r.output and "syntax error" not in r.output
