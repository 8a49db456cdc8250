"""What an outside check of the command line found: each case once failed with a traceback or
with a message that sent the user the wrong way."""

from __future__ import annotations

from click.testing import CliRunner

from eleves_cir.cli import main as cli

RC = """.include "electrical.cir"
V1 in 0 vsource V=0
R1 in out resistor R=1k
C1 out 0 capacitor C=1u
.output vc = out.v
.ac dec 5 10 10k in=V1 out=vc
.tran step=1u stop=1m
"""


def test_plotting_an_ac_table_says_what_it_is(tmp_path):
    """``elevesc plot`` on the CSV that ``elevesc ac -o`` wrote: it said the sidecar was not the
    metadata of a result and to delete it; it now names the file as the frequency response and
    points to ``elevesc ac --plot``."""
    cir = tmp_path / "rc.cir"
    cir.write_text(RC, encoding="utf-8")
    table = tmp_path / "ac.csv"
    r = CliRunner().invoke(cli.main, ["ac", str(cir), "-o", str(table)])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(cli.main, ["plot", str(table), "-o", str(tmp_path / "figs")])
    assert r.exit_code == 2
    assert "frequency response that 'elevesc ac' wrote" in r.output
    assert "--plot DIR" in r.output
    assert "delete it" not in r.output and "Traceback" not in r.output


def test_der_in_an_output_is_refused_before_the_run(tmp_path):
    """``.output dv = der(C1.v)`` compiled, and ``run`` stopped on "CodegenError: no code for
    der()" with a traceback; now an error at its position, exit status 1."""
    cir = tmp_path / "dv.cir"
    cir.write_text(RC.replace(".output vc = out.v", ".output dv = der(C1.v)"), encoding="utf-8")
    r = CliRunner().invoke(cli.main, ["run", str(cir), "-o", str(tmp_path / "r.csv")])
    assert r.exit_code == 1
    assert "output 'dv': der() is not available here" in r.output
    assert "Traceback" not in r.output and "CodegenError" not in r.output
    assert not (tmp_path / "r.csv").exists()
