"""What a SPICE user types, accepted where it is unambiguous (issue 13, part 5).

- node ``0`` is the ground: its voltage is 0, as if a ``ground`` element were on it, wherever it
  is written (inside a component too: one global node, ``_0`` in the .net);
- ``.end`` ends the file (only comments may follow: see the error catalogue for what is refused);
- ``.tran TSTEP TSTOP [TSTART] [UIC]`` in order, and then named settings.

What is refused (a fourth ``.tran`` value, a numbered node but 0, a value where the type goes,
a statement after ``.end``, a rotational port on 0) is in ``tests/errors/cases/13x``.
"""

from __future__ import annotations

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import ModelError
from eleves_cir.net import read_net, write_net
from eleves_cir.stepping.solver import run_options, simulate

HEADER = '.include "electrical.cir"\n'

WITH_GROUND = HEADER + """\
V1 in gnd vstep V1=10
R1 in out resistor R=1k
C1 out gnd capacitor C=1u
L1 out gnd inductor L=10m
G0 gnd ground
.output vc = out.v
.output i = R1.p.i
.tran step=1u stop=2m
"""


def _compile(tmp_path, text: str, name: str = "m.cir"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return compile_file(p)


def _run(net):
    res = simulate(net, options=run_options(net, backend="numpy"))
    return {n: np.asarray(res[n]) for n in res.names}


def _same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


SPICE_GROUND = HEADER + """\
V1 in 0 vstep V1=10
R1 in out resistor R=1k
C1 out 0 capacitor C=1u
L1 out 0 inductor L=10m
.output vc = out.v
.output i = R1.p.i
.tran step=1u stop=2m
"""


def test_node_0_is_the_ground(tmp_path):
    ref = _run(_compile(tmp_path, WITH_GROUND, "a.cir").net)
    net = _compile(tmp_path, SPICE_GROUND, "b.cir").net
    places = {p.name for p in net.places}
    assert "_0.v" in places and "0.v" not in places
    assert "_0.ground" in {t.name for t in net.transitions}
    assert "_0.kcl" not in {t.name for t in net.transitions}
    got = _run(net)
    _same(got, ref)
    assert abs(got["i"]).max() > 1e-3  # the current does flow through the ground


def test_node_0_with_a_ground_element_on_it_too(tmp_path):
    """README's habit (G0 ... ground) on SPICE's node: one reference, not two."""
    text = SPICE_GROUND.replace(".output vc", "G0 0 ground\n.output vc")
    net = _compile(tmp_path, text).net
    names = {t.name for t in net.transitions}
    assert "_0.kcl" in names and "_0.ground" not in names
    _same(_run(net), _run(_compile(tmp_path, WITH_GROUND, "a.cir").net))


def test_node_0_inside_a_component_is_the_global_ground(tmp_path):
    cell = HEADER + """\
.component rc (a b : electrical)
  R1 a b resistor R=1k
  C1 b 0 capacitor C=1u
.ends
V1 in 0 vstep V1=10
X1 in out rc
L1 out 0 inductor L=10m
.output vc = out.v
.output i = X1.R1.p.i
.tran step=1u stop=2m
"""
    net = _compile(tmp_path, cell).net
    places = {p.name for p in net.places}
    assert "_0.v" in places and not any(p.startswith("X1._0") or p.startswith("X1.0")
                                        for p in places)
    ref = _run(_compile(tmp_path, WITH_GROUND, "a.cir").net)
    got = _run(net)  # other names, another order of the places: equal to rounding
    np.testing.assert_allclose(got["vc"], ref["vc"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(got["i"], ref["i"], rtol=1e-10, atol=1e-15)


def test_the_net_of_node_0_reads_back(tmp_path):
    net = _compile(tmp_path, SPICE_GROUND).net
    text = write_net(net)
    assert write_net(read_net(text)) == text


def test_end_ends_the_file(tmp_path):
    plain = _compile(tmp_path, WITH_GROUND, "a.cir").net
    for tail in (".end\n", ".END\n", ".end", ".end\n* notes after the end\n\n  * more\n",
                 ".end ; the end\n"):
        net = _compile(tmp_path, WITH_GROUND + tail, "a.cir").net
        assert write_net(net) == write_net(plain), tail


def test_end_in_an_included_file_ends_that_file(tmp_path):
    (tmp_path / "parts.cir").write_text(".component leak (p n : electrical)\n"
                                        "  p.i = (p.v - n.v)/1e6\n  n.i = -p.i\n.ends\n.end\n"
                                        "* the rest of this file is notes\n", encoding="utf-8")
    text = WITH_GROUND.replace(".output vc", '.include "parts.cir"\nX9 out gnd leak\n.output vc')
    net = _compile(tmp_path, text).net
    assert "X9.p.i" in {p.name for p in net.places}


@pytest.mark.parametrize("line, want", [
    (".tran 1u 2m", {"step": 1e-6, "stop": 2e-3}),
    (".tran 1u 2m uic", {"step": 1e-6, "stop": 2e-3}),
    (".TRAN 1u 2m UIC", {"step": 1e-6, "stop": 2e-3}),
    (".tran 1u 2m 1m", {"step": 1e-6, "stop": 2e-3, "start": 1e-3}),
    (".tran 1u 2m 0 uic", {"step": 1e-6, "stop": 2e-3, "start": 0.0}),
    (".tran 1u 2m interval=10u", {"step": 1e-6, "stop": 2e-3, "interval": 1e-5}),
    (".tran 1u stop=2m", {"step": 1e-6, "stop": 2e-3}),
    (".tran step=1u stop=2m", {"step": 1e-6, "stop": 2e-3}),
    (".tran 1e-6 0.002", {"step": 1e-6, "stop": 2e-3}),
])
def test_tran_values_in_order(tmp_path, line, want):
    net = _compile(tmp_path, WITH_GROUND.replace(".tran step=1u stop=2m", line)).net
    assert net.analysis_dict == pytest.approx(want)


@pytest.mark.parametrize("line, message", [
    (".tran 1u 2m 0 0.5u", "a fourth is SPICE's TMAX"),
    (".tran 1u 2m 0 5u", "write .tran 1u 2m 0 (TMAX is not smaller than the step)"),
    (".tran 1u 2m 0 0.5u 9", "at most three values"),
    (".tran tstep 2m", "'.tran': 'tstep' where a number goes"),
    (".tran uic 1u 2m", "('uic' may only come last)"),
    (".tran stop 2m", "'stop' without '='"),
    (".tran 1u 2m stop=3m", "'.tran stop' is given twice"),
])
def test_tran_values_in_order_refused(tmp_path, line, message):
    with pytest.raises(ModelError) as info:
        _compile(tmp_path, WITH_GROUND.replace(".tran step=1u stop=2m", line))
    assert message in info.value.render()
    assert info.value.diagnostics[0].span.line == 9


def test_numbers_in_expressions_are_still_numbers(tmp_path):
    """A node may be 0; a 0 anywhere else is the number (an equation, an output, a default)."""
    text = WITH_GROUND + ".var z [V]\nz = 0\n.output zero = 0\n.output z = z\n"
    net = _compile(tmp_path, text).net
    assert {o.name for o in net.outputs} == {"vc", "i", "zero", "z"}


def test_a_composite_port_on_node_0(tmp_path):
    """The ground bound to a port of a composite: inside, the port is the same global node."""
    cell = HEADER + """\
.component rc (a b g : electrical)
  R1 a b resistor R=1k
  C1 b g capacitor C=1u
.ends
V1 in 0 vstep V1=10
X1 in out 0 rc
L1 out 0 inductor L=10m
.output vc = out.v
.output i = X1.R1.p.i
.tran step=1u stop=2m
"""
    got = _run(_compile(tmp_path, cell).net)
    ref = _run(_compile(tmp_path, WITH_GROUND, "a.cir").net)
    np.testing.assert_allclose(got["vc"], ref["vc"], rtol=1e-10, atol=1e-12)


def test_the_operating_point_report_shows_node_0_as_0(tmp_path):
    """elevesc op's report names SPICE's node 0 as '0.v' (0 V), not the net's internal '_0.v'."""
    from eleves_cir.analyses.op import operating_point
    net = _compile(tmp_path, SPICE_GROUND, "b.cir").net
    text = operating_point(net).text()
    lines = [ln.split() for ln in text.splitlines()]
    assert ["0.v", "0", "V"] in lines, text
    assert "_0" not in text
