"""inverter3_hysteresis (netlists/lib/converters.cir) with pmsm_abc, against the averaged level.

netlists/examples/validation/motor_hysteresis.cir: the motor of motor_avg.cir on the switching
inverter with hysteresis current control (spec A10, band 2 A), step 1e-5 s, damp_steps=0, shaft
held at the speed W; mean torque over 0.01-0.04 s.  Checked:
- at W = 2 rad/s, the mean torque within 2 % of the averaged inverter's (the spec: 796.7 vs
  787.3 N·m, -1.2 %), and within 0.5 % of the spec's hysteresis figure 796.7 N·m;
- the phase currents stay within twice the band plus one step of current slope (5 A): with an
  isolated star a switching leg moves the star point and so the other phases' currents (the known
  interaction of independent hysteresis controllers), so one band is not a bound;
- the bus delivers exactly Σ uk·Ik (charge and power conserved by the switch states).
The test prints both levels' mean torques at 0, 0.5, 2, 5, 10 and 15 rad/s (pytest -s).
"""

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate

from ..conftest import EXAMPLES

SPEC = {  # spec table: averaged, hysteresis (N·m)
    0.5: (790.7, 797.3), 2.0: (787.3, 796.7), 5.0: (779.9, 796.5), 10.0: (765.5, 796.5),
    15.0: (748.7, 796.3),
}


@pytest.fixture(scope="module")
def nets():
    v = EXAMPLES / "validation"
    return compile_file(v / "motor_avg.cir").net, compile_file(v / "motor_hysteresis.cir").net


def run(net, W, step):
    r = simulate(net, overrides={"W": W}, options=run_options(net, step=step, stop=0.04))
    return r, float(r["Tm"][r["time"] >= 0.01].mean())


def test_inverter3_hysteresis_torque_against_averaged(nets):
    avg, hyst = nets
    rows = []
    for W in (0.0, 0.5, 2.0, 5.0, 10.0, 15.0):
        _, ta = run(avg, W, 1e-4)
        rh, th = run(hyst, W, 1e-5)
        rows.append((W, ta, th))
        if W == 2.0:
            r2, th2, ta2 = rh, th, ta
    print("\n   W [rad/s]   averaged [N·m]   hysteresis [N·m]   avg vs hyst   (spec avg, hyst)")
    for W, ta, th in rows:
        spec = SPEC.get(W, ("-", "-"))
        print(f"   {W:9.1f}   {ta:14.2f}   {th:16.2f}   {100 * (ta / th - 1):+10.2f} %   {spec}")
    assert th2 == pytest.approx(ta2, rel=0.02)
    assert th2 == pytest.approx(SPEC[2.0][1], rel=5e-3)
    assert th2 > ta2  # the band tracks the reference more tightly than the P controller

    settled = r2["time"] >= 0.01
    err = np.abs(r2["ia"] - r2["ia_ref"])[settled]
    print(f"   W = 2: largest |ia - ia*| after 10 ms: {err.max():.2f} A")
    assert err.max() < 5.0
    assert np.allclose(r2["Pdc"], r2["P"], rtol=1e-9, atol=1e-6)
