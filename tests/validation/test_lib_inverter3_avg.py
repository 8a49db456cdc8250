"""inverter3_avg and abc_reference (netlists/lib/converters.cir, controls.cir) with pmsm_abc.

netlists/examples/validation/motor_avg.cir: one paper motor on the averaged inverter (spec A9,
Kc = 20 V/A) with the self-synchronous references (A7, Iref = 100 A), 540 V bus, shaft held at
the speed W.  Checked against:
- the spec's table of the mean torque at constant speed for the averaged level (0.5 % each);
- the analytic steady state of the averaged loop, phase current (K·ω - Kc·Iref)/(Rs + Kc + j·ωe·Ls)
  in the sine reference, torque -1.5·K·|I|·cos(arg I) (0.1 %);
- the power balance of the inverter: the power drawn from the bus equals Σ uk·Ik (1e-9), and
  equals the motor's copper losses plus its mechanical power Tm·ω (0.1 %);
- the references themselves: ia_ref = -Iref·sin θe.
"""

import math

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate

from ..conftest import EXAMPLES

LS, RS, K, P, KC, IREF = 10.4e-3, 0.15, 5.318, 16, 20.0, 100.0
SPEC_AVG = {0.5: 790.7, 2.0: 787.3, 5.0: 779.9, 10.0: 765.5}


@pytest.fixture(scope="module")
def net():
    return compile_file(EXAMPLES / "validation" / "motor_avg.cir").net


def mean_torque(net, W, stop=0.05, step=1e-4):
    r = simulate(net, overrides={"W": W}, options=run_options(net, step=step, stop=stop))
    settled = r["time"] >= 0.02  # the current loop settles in Ls/(Rs + Kc) = 0.5 ms
    return r, float(r["Tm"][settled].mean())


@pytest.mark.parametrize("W", sorted(SPEC_AVG))
def test_inverter3_avg_mean_torque_matches_spec_table(net, W):
    r, tm = mean_torque(net, W)
    I = (K * W - KC * IREF) / (RS + KC + 1j * P * W * LS)
    t_analytic = -1.5 * K * abs(I) * math.cos(np.angle(I))
    print(f"W = {W:4}: averaged inverter mean torque {tm:.2f} N·m (spec {SPEC_AVG[W]}, "
          f"analytic {t_analytic:.2f})")
    assert tm == pytest.approx(SPEC_AVG[W], rel=5e-3)
    assert tm == pytest.approx(t_analytic, rel=1e-3)


def test_inverter3_avg_power_balance_and_references(net):
    W = 5.0
    r, tm = mean_torque(net, W)
    settled = r["time"] >= 0.02
    # the bus delivers exactly the power of the legs, sum of uk·Ik
    assert np.allclose(r["Pdc"], r["P"], rtol=1e-9, atol=1e-6)
    # in steady state that is the copper losses plus the mechanical power
    losses = RS * (r["ia"] ** 2 + r["ib"] ** 2 + r["ic"] ** 2)
    mech = r["Tm"] * W
    assert np.mean(r["P"][settled]) == pytest.approx(np.mean(losses[settled] + mech[settled]),
                                                     rel=1e-3)
    # isolated star: the phase currents sum to zero
    assert np.max(np.abs(r["ia"] + r["ib"] + r["ic"])) < 1e-9
    # the reference of phase a is -Iref·sin(θe), θe = p·W·t
    assert np.allclose(r["ia_ref"], -IREF * np.sin(P * W * r["time"]), atol=1e-6)
