"""wheel (netlists/lib/vehicles.cir): slip (eq. 11), tyre laws (eq. 12, spec A5) and dynamics.

- netlists/examples/validation/wheel_slip.cir imposes a slip (road at U = 10 m/s, wheel with a
  huge inertia spinning at w0) and reads Ft = Fz·μ:
  * the linear law with the slope c1·c2 - c3 and Burckhardt's law agree within 1 % for
    |s| < 5e-4, and are 3-10 % apart at s = 0.005 (their analytic gap there is 6.2 %);
  * each law equals an independent Python evaluation of its formula (1e-9), with and without
    sideslip (the combined-slip construction), and the hub force is +Ft on the body.
- netlists/examples/validation/wheel_spinup.cir: a wheel on a fixed road under a torque above
  the friction peak, J·w' = T - Rw·Fz·μ(s), against scipy's solve_ivp (Radau, rtol 1e-9):
  the speed within 0.5 % of its final value over the whole run.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate

from ..conftest import EXAMPLES

RW, FZ, J = 0.294, 3830.805, 1.434
C1, C2, C3 = 1.2801, 23.99, 0.52
B, C, D, E = 10.0, 1.9, 1.0, 0.97
U = 10.0


def mu_ref(s, alpha, law):
    """Independent evaluation of the three tyre laws."""
    if law == 0:
        return (C1 * C2 - C3) * s
    sr = math.sqrt(s * s + math.sin(abs(alpha)) ** 2)
    if sr < 1e-9:
        return (C1 * C2 - C3) * s if law == 1 else B * C * D * s
    if law == 1:
        mur = C1 * (1 - math.exp(-C2 * sr)) - C3 * sr
    else:
        mur = D * math.sin(C * math.atan(B * sr - E * (B * sr - math.atan(B * sr))))
    return mur * s / sr


@pytest.fixture(scope="module")
def slip_net():
    return compile_file(EXAMPLES / "validation" / "wheel_slip.cir").net


def force_at_slip(net, s, law, alpha=0.0):
    w0 = U / (1 - s) / RW if s >= 0 else U * (1 + s) / RW
    r = simulate(net, overrides={"W1.w0": w0, "W1.law": law, "alpha": alpha},
                 options=run_options(net, step=1e-3, stop=1e-3))
    assert r["s"][0] == pytest.approx(s, rel=1e-9, abs=1e-15)
    assert r["Fhub"][0] == pytest.approx(r["Ft"][0], rel=1e-12)
    return r["Ft"][0]


def test_wheel_linear_and_burckhardt_agree_at_small_slip(slip_net):
    for s in (1e-4, 3e-4, 4.9e-4, -2e-4, -4.9e-4):
        lin = force_at_slip(slip_net, s, 0)
        bur = force_at_slip(slip_net, s, 1)
        print(f"s = {s:+.1e}: linear {lin:9.3f} N, Burckhardt {bur:9.3f} N, "
              f"gap {100 * (lin / bur - 1):.3f} %")
        assert bur == pytest.approx(lin, rel=1e-2)
    lin = force_at_slip(slip_net, 0.005, 0)
    bur = force_at_slip(slip_net, 0.005, 1)
    gap = lin / bur - 1
    print(f"s = 0.005: linear {lin:.2f} N, Burckhardt {bur:.2f} N, gap {100 * gap:.2f} %")
    assert 0.03 < gap < 0.10


@pytest.mark.parametrize("law", [0, 1, 2])
def test_wheel_tyre_laws_match_their_formulas(slip_net, law):
    for s, alpha in ((0.0, 0.0), (0.02, 0.0), (0.17, 0.0), (-0.05, 0.0), (0.6, 0.0),
                     (0.05, 0.05), (-0.02, -0.1), (1e-6, 0.02)):
        got = force_at_slip(slip_net, s, law, alpha)
        want = FZ * (mu_ref(s, alpha, 0) if law == 0 else mu_ref(s, alpha, law))
        assert got == pytest.approx(want, rel=1e-9, abs=1e-9)
    if law == 1:  # the peak of mu(s, 0) is 1.17 near s = 0.17 (spec A5)
        s = np.linspace(0.05, 0.4, 351)
        mus = [mu_ref(x, 0.0, 1) for x in s]
        assert max(mus) == pytest.approx(1.17, abs=0.005)
        assert s[int(np.argmax(mus))] == pytest.approx(0.17, abs=0.01)


def test_wheel_spinup_matches_solve_ivp():
    net = compile_file(EXAMPLES / "validation" / "wheel_spinup.cir").net
    T = 1500.0
    r = simulate(net, options=run_options(net, step=1e-4, stop=0.5))

    def rhs(t, y):
        w = y[0]
        s = RW * w / max(abs(RW * w), 0.5)
        return [(T - RW * FZ * mu_ref(s, 0.0, 1)) / J]

    ref = solve_ivp(rhs, (0, 0.5), [0.0], method="Radau", rtol=1e-9, atol=1e-12,
                    t_eval=r["time"], max_step=1e-3)
    err = np.max(np.abs(r["w"] - ref.y[0])) / abs(ref.y[0][-1])
    print(f"spin-up: w(0.5 s) = {r['w'][-1]:.5f} rad/s (solve_ivp {ref.y[0][-1]:.5f}), "
          f"largest error {err:.2e} of the final speed")
    assert err < 5e-3
    assert r["s"][-1] == pytest.approx(1.0)  # spinning on a fixed road
