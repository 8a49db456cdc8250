"""Netlist texts that more than one test module uses; each module adds its own lines."""

from __future__ import annotations

# An RC step with two parameters to sweep (V, tau) and a metric: tests/cli/test_sweep.py and
# tests/validation/test_sweep_durable.py add a title, their metrics and their .tran.
RC_SWEPT = """.include "electrical.cir"
.param V = 10 [V] "step height"
.param tau = 1m [s] "time constant"
V1 in gnd vstep V1=V
R1 in out resistor R=1k
C1 out gnd capacitor C=tau/1k
G0 gnd ground
.output vc = out.v
.output i = R1.p.i
.metric v_end = final(vc)
"""

# L1 - (R || C) - L2 driven by a 1 V, 2 kHz sine: no relation says L1.i = L2.i, the two junction
# laws do together (the numeric part of the index reduction finds it: its weights come from
# values).  ``{inductors}`` is where L1 (n1-n2) and L2 (n3-gnd) stand: HIDDEN_INDUCTORS, or a
# hand-reduced twin.  Without the .include lines.
HIDDEN_CONSTRAINT = """V1 top gnd vsine VA=1 f=2k
R0 top n1 resistor R=10
{inductors}
R2 n2 n3 resistor R=4.7
C1 n2 n3 capacitor C=10u
G0 gnd ground
.output i = V1.p.i
.output vc = C1.v
.tran step=1u stop=2m
"""
HIDDEN_INDUCTORS = "L1 n1 n2 inductor L=1m\nL2 n3 gnd inductor L=0.22m"

# An RC step whose outputs are declared out of alphabetical order (a result keeps that order):
# tests/cli/test_plot.py and tests/unit/test_results_formats.py add their own outputs and .tran.
RC_ORDERED = """* rc with outputs in a chosen order
.include "electrical.cir"
V1 in gnd vstep V1=10
R1 in out resistor R=1k
C1 out gnd capacitor C=1u
G0 gnd ground
.output vc = out.v
.output i = R1.p.i
.output a_sum = out.v + 1000*R1.p.i
"""

# An exponential-law diode written as a component, and a half-wave rectifier of it into an RC
# load (without its .include lines, outputs beyond vk and .tran): tests/cli/test_newton_singular.py
# and tests/validation/test_outside_circuits.py.
DEXP = """.component dexp (p n : electrical)
* exponential-law diode, i = Is*(exp(v/Vt) - 1)
  .param Is = 1e-14 [A]
  .param Vt = 25m [V]
  p.i = Is*(exp((p.v - n.v)/Vt) - 1)
  n.i = -p.i
.ends
"""
HALFWAVE_DEXP = """V1 s 0 vsine VA=10 f=50
Rs s a resistor R=1
D1 a k dexp
RL k 0 resistor R=1k
CL k 0 capacitor C=100u
.output vk = k.v
"""

# Two capacitors in parallel fed by a current source: the index reduction differentiates (one
# state is made algebraic); without the .include line: tests/unit/test_index.py and
# tests/cli/test_compile_cache_cli.py.
PARALLEL_CAPACITORS = """
I1 gnd a isource I=1
C1 a gnd capacitor C=470u
C2 a gnd capacitor C=10u
G0 gnd ground
.output v = a.v
.tran step=1u stop=1m
"""
