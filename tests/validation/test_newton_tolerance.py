"""The compiled kernel's chord Newton honours the tolerance on a stiff nonlinear net.

A full-wave bridge of exponential-law diodes (``i = Is·(exp(vd/Vt) - 1)``, Is = 1e-14 A) into
100 uF beside 100 ohm, fed by 20 V at 50 Hz, its ground side through 1 Mohm: while every diode
is off, the bridge's nodes are held only by the diodes' leakage and that 1 Mohm, so a current
error of 1e-8 A (the tolerance) moves them by 1e-2 V.  The numpy reference takes a fresh
Jacobian at every iteration (full Newton); the kernel reuses factors across steps and stops on
an estimate of the error left.  Its first update used to be accepted on a contraction rate
believed from the factors' past (the floor 1e-4 let an update of up to 100 tolerances through),
and the bridge's far node came out 2.66 V off the reference, the capacitor 1.9e-5 V, and the
accuracy check of explicit formulas (stepping/accuracy.py) had to run it again with every
place solved.  Measured with the rate measured within the step: 1.5e-7 V and 5.4e-8 V, for
14,077 Newton iterations against 9,255 (8,000 steps); the paper EV's iterations +0.14 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import build_system, run_options, simulate

BRIDGE = """* full-wave bridge of exponential-law diodes into an RC load
.include "electrical.cir"
.component dexp (p n : electrical)
  .param Is = 1e-14 [A]
  .param Vt = 0.025852 [V]
  .param Rs = 0.01 [ohm]
  .var vd [V]
  p.v - n.v = vd + Rs*p.i
  p.i = Is*(exp(vd/Vt) - 1)
  n.i = -p.i
.ends
V1 a b vsine VA=20 f=50
D1 a p dexp
D2 b p dexp
D3 gnd a dexp
D4 gnd b dexp
C1 p gnd capacitor C=100u
R1 p gnd resistor R=100
RB b gnd resistor R=1meg
G0 gnd ground
.tran step=5u stop=40m interval=50u
"""


@pytest.fixture(scope="module")
def bridge(tmp_path_factory):
    path = tmp_path_factory.mktemp("bridge") / "bridge.cir"
    path.write_text(BRIDGE, encoding="utf-8")
    return compile_file(path).net


def _run(net, backend, explicit):
    return simulate(net, options=run_options(net, backend=backend),
                    system=build_system(net, {}, backend, explicit=explicit))


def test_kernel_agrees_with_full_newton_to_the_tolerance(bridge):
    """Every place solved, both backends: the capacitor within 1e-6 V of the reference
    (measured 5.4e-8; 1.9e-5 before), the far diode's voltage within 1e-5 V (1.5e-7; 2.66 V
    before), the diode current within 1e-6 A (1.1e-7; 1.0e-5 before)."""
    ref = _run(bridge, "numpy", explicit=False)
    got = _run(bridge, "numba", explicit=False)
    assert np.max(np.abs(got["C1.v"] - ref["C1.v"])) < 1e-6
    assert np.max(np.abs(got["D1.vd"] - ref["D1.vd"])) < 1e-5
    assert np.max(np.abs(got["D2.p.i"] - ref["D2.p.i"])) < 1e-6
    assert np.max(np.abs(ref["C1.v"])) > 15.0  # the bridge charged the capacitor


def test_explicit_formulas_pass_the_accuracy_check(bridge):
    """With the explicit formulas (the default build), the accepted points satisfy every
    relation to the check's bound: no second run with every place solved."""
    r = simulate(bridge, options=run_options(bridge, backend="numba"))
    assert "explicit_elimination" not in r.meta or "abandoned" not in str(
        r.meta["explicit_elimination"])
