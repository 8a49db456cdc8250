"""Compiler passes on small systems: hierarchy, time tables, unit words, port defaults, junctions."""

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.language import expr as E
from eleves_cir.net import write_net
from eleves_cir.stepping.solver import run_options, simulate

HEADER = '.include "electrical.cir"\n'


def compile_text(tmp_path, text, name="m.cir"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return compile_file(p)


def params(net):
    return {p.name: p.expr for p in net.params}


def test_hierarchy_flattens_to_the_same_behaviour_as_the_flat_circuit(tmp_path):
    composite = HEADER + """
.component rc_cell (a b g : electrical)
* one R-C section of a ladder
  .param R = 1k [ohm]
  .param C = 1u [F]
  R1 a b resistor R=R
  C1 b g capacitor C=C
.ends
V1 in gnd vstep V1=1
X1 in m1 gnd rc_cell R=1k
X2 m1 out gnd rc_cell R=2k C=0.5u
G0 gnd ground
.output v = out.v
.tran step=10u stop=5m
"""
    flat = HEADER + """
V1 in gnd vstep V1=1
R1 in m1 resistor R=1k
C1 m1 gnd capacitor C=1u
R2 m1 out resistor R=2k
C2 out gnd capacitor C=0.5u
G0 gnd ground
.output v = out.v
.tran step=10u stop=5m
"""
    a = compile_text(tmp_path, composite, "a.cir").net
    b = compile_text(tmp_path, flat, "b.cir").net
    names = {p.name for p in a.places}
    assert {"X1.C1.v", "X2.R1.p.i", "m1.v", "out.v"} <= names
    assert params(a)["X2.R1.R"] == E.Sym("X2.R")
    ra, rb = simulate(a), simulate(b)
    assert np.max(np.abs(ra["v"] - rb["v"])) < 1e-12


def test_inline_and_csv_time_tables(tmp_path):
    (tmp_path / "prof.csv").write_text("time_s,volts,other\n0,0,9\n1e-3,2,9\n2e-3,2,9\n3e-3,-1,9\n")
    text = HEADER + """
.table inl (0, 0) (1m, 2) (2m, 2) (3m, -1)
.table csvt file="prof.csv" x=time_s y=volts
V1 a gnd vpwl table=inl
V2 b gnd vpwl table=csvt scale=2
R1 a gnd resistor
R2 b gnd resistor
G0 gnd ground
.output va = a.v
.output vb = b.v
.tran step=0.1m stop=4m
"""
    c = compile_text(tmp_path, text)
    tables = {t.name: t for t in c.net.tables}
    assert tables["inl"].xs == tables["csvt"].xs == (0.0, 1e-3, 2e-3, 3e-3)
    assert "csvt | 0.003 | -1" in write_net(c.net), "CSV data are copied into the .net"
    r = simulate(c.net)
    t = r["time"]
    expect = np.interp(t, [0, 1e-3, 2e-3, 3e-3], [0, 2, 2, -1])
    assert np.max(np.abs(r["va"] - expect)) < 1e-12
    assert np.max(np.abs(r["vb"] - 2 * expect)) < 1e-12


def test_unit_words_are_converted_to_the_declared_unit(tmp_path):
    text = HEADER + """
.param delta = 7deg [rad]
L1 a gnd inductor L=10mH
V1 a gnd vsource V=500mV
G0 gnd ground
.tran step=1u stop=10u
"""
    p = params(compile_text(tmp_path, text).net)
    assert p["L1.L"] == E.Num(pytest.approx(0.01))
    assert p["V1.V"] == E.Num(pytest.approx(0.5))
    assert p["delta"].value == pytest.approx(7 * np.pi / 180)


def test_open_port_with_a_default_takes_its_value(tmp_path):
    text = HEADER + """
.component src (p n : electrical, u : signal in = 3)
  p.v - n.v = 2*u
  n.i = -p.i
.ends
S1 a gnd src
R1 a gnd resistor R=1
G0 gnd ground
.output v = a.v
.tran step=1m stop=2m
"""
    r = simulate(compile_text(tmp_path, text).net)
    assert np.allclose(r["v"], 6.0)


def test_junction_relations_sum_through_variables(tmp_path):
    text = HEADER + """
V1 a gnd vsource V=1
R1 a gnd resistor R=1
R2 a gnd resistor R=2
R3 a gnd resistor R=4
G0 gnd ground
.output i = -V1.p.i
.tran step=1m stop=1m
"""
    net = compile_text(tmp_path, text).net
    kcl = [a for a in net.arcs if a.transition == "a.kcl"]
    assert sorted(a.place for a in kcl) == ["R1.p.i", "R2.p.i", "R3.p.i", "V1.p.i"]
    assert all(a.kind == "lin" and a.weight == E.ONE for a in kcl)
    assert simulate(net)["i"][-1] == pytest.approx(1 + 0.5 + 0.25)


def test_stats_count_flow_lines(tmp_path):
    text = HEADER + """
V1 a gnd vsource V=1
R1 a gnd resistor
G0 gnd ground
.tran step=1m stop=1m
"""
    c = compile_text(tmp_path, text)
    assert [(i.path, i.type_name, i.flow_lines) for i in c.instances] == [
        ("G0", "ground", 1), ("R1", "resistor", 2), ("V1", "vsource", 2)]


def test_run_is_a_pure_function_of_net_and_overrides(tmp_path):
    text = HEADER + """
.param V = 1 [V]
V1 a gnd vstep V1=V
R1 a b resistor R=1k
C1 b gnd capacitor C=1u
G0 gnd ground
.output v = b.v
.tran step=10u stop=2m
"""
    net = compile_text(tmp_path, text).net
    r1 = simulate(net, {"V": 2.0})
    r2 = simulate(net, {"V": 2.0})
    r0 = simulate(net)
    assert np.array_equal(r1["v"], r2["v"])
    assert np.allclose(r1["v"], 2 * r0["v"], rtol=1e-12, atol=1e-15)
    o = run_options(net, stop=1e-3)
    assert simulate(net, options=o)["time"][-1] == pytest.approx(1e-3)


def test_a_ports_across_variable_reads_its_node_from_outside(tmp_path):
    """``R1.p.v`` at the top level (Modelica's spelling) is the voltage of the node port p of
    R1 is on, bit for bit the node's own ``b.v``; through a composite's port (``X1.a.v``) and on
    the ground (``R2.n.v``, 0) as well; a signal port (``S1.y``) reads its net.  A net that reads
    no such name gets no extra place (the golden .net files stay as they are)."""
    text = HEADER + """
.include "signals.cir"
.component divider (a g : electrical)
  R1 a m resistor R=1k
  R2 m g resistor R=3k
.ends
V1 in gnd vsine VA=10 f=50
R1 in b resistor R=1k
C1 b gnd capacitor C=1u
X1 b gnd divider
R2 b gnd resistor R=10k
S1 k signal_sine amp=2 f=10
G0 gnd ground
.output vb = b.v
.output vb_port = R1.n.v
.output vb_comp = X1.a.v
.output vgnd = R2.n.v
.output s = S1.y
.output k = k
.tran step=10u stop=20m interval=1m
"""
    net = compile_text(tmp_path, text).net
    r = simulate(net, options=run_options(net, backend="numpy"))
    np.testing.assert_array_equal(r["vb_port"], r["vb"])
    np.testing.assert_array_equal(r["vb_comp"], r["vb"])
    np.testing.assert_array_equal(r["vgnd"], np.zeros_like(r["vb"]))
    np.testing.assert_array_equal(r["s"], r["k"])
    assert np.max(np.abs(r["vb"])) > 1.0
    plain = compile_text(tmp_path, text.replace(".output vb_port = R1.n.v\n", "")
                         .replace(".output vb_comp = X1.a.v\n", "")
                         .replace(".output vgnd = R2.n.v\n", "").replace(".output s = S1.y\n", ""),
                         name="plain.cir").net
    assert not [p.name for p in plain.places if p.name.endswith((".n.v", ".a.v", ".y"))]
