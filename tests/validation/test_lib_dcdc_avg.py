"""dcdc_avg (netlists/lib/converters.cir): buck, boost and buck-boost, averaged.

A 48 V source feeds the converter; its output drives C = 100 µF in parallel with R = 1 Ω; the
duty cycle is a constant signal.  With the conversion factors (a, b) = (D, 1), (1, 1 - D),
(D, 1 - D) the averaged circuit is
    L·i' = a·V1 - b·v2 - RL·i,   C·v2' = b·i - v2/R
Checked for each topology: the whole transient (6 ms) against solve_ivp of that ODE (1e-4 of
the peak); the final output voltage against the steady state v2 = a·V1/(b + RL/(R·b)) (1e-4);
the input power a·V1·i equals the output power b·v2·i plus RL·i² in steady state (1e-4).
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate

V1, L, RL, C, R = 48.0, 100e-6, 10e-3, 100e-6, 1.0


@pytest.mark.parametrize("topology,D", [(0, 0.4), (1, 0.5), (2, 0.6)])
def test_dcdc_avg_against_averaged_ode(tmp_path, topology, D):
    p = tmp_path / "dcdc.cir"
    p.write_text(f"""
.include "converters.cir"
.include "electrical.cir"
.include "signals.cir"
V1 in gnd vsource V={V1}
D1 duty signal_const value={D}
X1 in gnd out gnd duty dcdc_avg topology={topology} L={L} RL={RL}
C1 out gnd capacitor C={C}
R1 out gnd resistor R={R}
G0 gnd ground
.output i = X1.i
.output v2 = out.v
.output iin = -V1.p.i
.output iout = -X1.p2.i
""", encoding="utf-8")
    net = compile_file(p).net
    r = simulate(net, options=run_options(net, step=2e-6, stop=6e-3))
    a, b = [(D, 1.0), (1.0, 1 - D), (D, 1 - D)][topology]

    def rhs(t, y):
        i, v2 = y
        return [(a * V1 - b * v2 - RL * i) / L, (b * i - v2 / R) / C]

    ref = solve_ivp(rhs, (0, 6e-3), [0.0, 0.0], method="Radau", rtol=1e-10, atol=1e-10,
                    t_eval=r["time"])
    for k, name in enumerate(("i", "v2")):
        err = np.max(np.abs(r[name] - ref.y[k])) / np.max(np.abs(ref.y[k]))
        assert err < 1e-4, (name, err)
    v2 = a * V1 / (b + RL / (R * b))
    i = r["i"][-1]
    print(f"topology {topology}, D = {D}: v2 = {r['v2'][-1]:.5f} V (steady state {v2:.5f}), "
          f"input current {r['iin'][-1]:.4f} A, output current {r['iout'][-1]:.4f} A")
    assert r["v2"][-1] == pytest.approx(v2, rel=1e-4)
    assert r["iin"][-1] == pytest.approx(a * i, rel=1e-12)
    assert r["iout"][-1] == pytest.approx(b * i, rel=1e-12)
    assert V1 * r["iin"][-1] == pytest.approx(r["v2"][-1] * r["iout"][-1] + RL * i * i, rel=1e-4)
