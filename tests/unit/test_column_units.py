"""The result's metadata carries the unit of each column the net knows, and plots use it."""

from __future__ import annotations

from eleves_cir.compiler.passes import compile_file
from eleves_cir.results.plot import _label
from eleves_cir.stepping.solver import run_options, simulate
from tests.conftest import EXAMPLES


def test_units_of_the_columns_and_the_plot_labels():
    net = compile_file(EXAMPLES / "dc_motor.cir").net
    r = simulate(net, options=run_options(net, backend="numpy", stop=0.01))
    assert r.meta["units"] == {"time": "s", "ia": "A", "w": "rad/s"}
    assert _label(r, "w") == "w [rad/s]"
    assert _label(r, "nothing") == "nothing"


def test_an_expression_output_has_no_unit_here(tmp_path):
    p = tmp_path / "e.cir"
    p.write_text('.include "electrical.cir"\nV1 a gnd vstep V1=1\nR1 a gnd resistor R=2\n'
                 'G0 gnd ground\n.output p = a.v*R1.p.i\n.output v = a.v\n'
                 '.tran step=1m stop=0.01\n', encoding="utf-8")
    net = compile_file(p).net
    r = simulate(net, options=run_options(net, backend="numpy"))
    assert r.meta["units"] == {"time": "s", "v": "V"}
