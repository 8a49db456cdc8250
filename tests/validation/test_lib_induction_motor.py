"""induction_motor (netlists/lib/motors_ac.cir) against its per-phase equivalent circuit.

The default machine (Krause's 3 hp, 4 poles) on a balanced 60 Hz supply of 179.6 V phase peak
(220 V line rms), the shaft held at the speed (1 - s)·ω/p.  In steady state
    Is = V/(Zs + Zm||Zr),  Ir = Is·Zm/(Zm + Zr),  Te = 1.5·|Ir|²·(Rr/s)·p/ω
with Zs = Rs + jωLls, Zm = jωLm, Zr = Rr/s + jωLlr (peak phasors).  Tolerances: the mean torque
over the last period within 1 % of Te, the stator current amplitude within 1 % of |Is|, at
slips 0.02 (step 5e-5 s: the trapezoidal rule shifts the slip frequency by ω³h²/12, see the
component's note), 0.05, 0.2 and -0.05 (generating) (step 1e-4 s).
"""

import math

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate

RS, RR, LLS, LLR, LM, P = 0.435, 0.816, 2e-3, 2e-3, 69.31e-3, 2
V, F = 179.63, 60.0
SYSTEM = """
.include "motors_ac.cir"
.include "basic.cir"
.param W = 179 [rad/s]
.param V = 179.63 [V]
VA a gnd vsine VA=V f=60
VB b gnd vsine VA=V f=60 phase=-2*pi/3
VC c gnd vsine VA=V f=60 phase=-4*pi/3
G0 gnd ground
M1 a b c shaft induction_motor
S1 shaft speed_source W=W
.output Tm = M1.Tm
.output ia = -VA.p.i
"""


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    p = tmp_path_factory.mktemp("im") / "im.cir"
    p.write_text(SYSTEM, encoding="utf-8")
    return compile_file(p).net


@pytest.mark.parametrize("s,step", [(0.02, 5e-5), (0.05, 1e-4), (0.2, 1e-4), (-0.05, 1e-4)])
def test_induction_motor_torque_slip_matches_equivalent_circuit(net, s, step):
    w = 2 * math.pi * F
    r = simulate(net, overrides={"W": (1 - s) * w / P}, options=run_options(net, step=step, stop=0.3))
    zs, zm, zr = RS + 1j * w * LLS, 1j * w * LM, RR / s + 1j * w * LLR
    Is = V / (zs + zm * zr / (zm + zr))
    Ir = Is * zm / (zm + zr)
    te = 1.5 * abs(Ir) ** 2 * RR / s * P / w
    last = r["time"] > 0.3 - 1 / F
    tm = r["Tm"][last].mean()
    ia = np.max(np.abs(r["ia"][last]))
    print(f"s = {s:+.2f}: torque {tm:8.4f} N·m (equivalent circuit {te:8.4f}, "
          f"{100 * (tm / te - 1):+.2f} %), |Is| {ia:.3f} A ({abs(Is):.3f})")
    assert tm == pytest.approx(te, rel=1e-2)
    assert ia == pytest.approx(abs(Is), rel=1e-2)
