"""The signal blocks of netlists/lib/controls.cir: abc_reference, signal_step, signal_ramp,
signal_pwl, gain, sum, limiter, lookup1d, pi and driver.

- a chain of the stateless blocks against numpy at every sample (1e-12);
- abc_reference against its formula, with and without the scale input (1e-12);
- pi with output limits, a step of its input: the piecewise closed-form solution (rise, saturation
  with back-calculation, recovery, saturation again), 1e-3 of the peak; without anti-windup
  (kaw = 0) the integrator winds up as the plain integral;
- driver following a speed table with vehicle_longitudinal (force output, feed-forward, PI,
  limits): the speed (1e-3 of the peak) and the integrator (1e-2 of its peak: the table's slope
  jumps at its corners, so does the feed-forward force, and the trapezoidal rule makes an error
  of order h at each jump) against solve_ivp of the same closed loop; tracking within 0.1 m/s.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate


def run(tmp_path, text, overrides=None, **opts):
    p = tmp_path / "sys.cir"
    p.write_text(text, encoding="utf-8")
    net = compile_file(p).net
    return simulate(net, overrides=overrides, options=run_options(net, **opts))


def test_gain_sum_limiter_lookup1d_signal_sources(tmp_path):
    r = run(tmp_path, """
.include "controls.cir"
.table curve (-1, 2) (0, 0) (1, 1) (2, 5)
.table prof (0, 0) (1, 3) (2, -1)
R1 ramp signal_ramp y0=-2 y1=4 t0=0.5 t1=2.5
S1 stp signal_step y0=0.5 y1=-1.5 t0=1.25
P1 prof_y signal_pwl table=prof scale=2
K1 ramp g gain k=0.75
L1 g lim limiter lo=-1 hi=2.2
T1 lim look lookup1d table=curve scale=0.5
A1 look stp y sum k1=2 k2=-1
A2 y prof_y y3 sum k1=1 k2=0.5 k3=4
.output ramp = ramp
.output y = y
.output y3 = y3
.output prof = prof_y
""", step=0.01, stop=3)
    t = r["time"]
    ramp = -2 + 6 * np.clip((t - 0.5) / 2, 0, 1)
    stp = np.where(t >= 1.25, -1.5, 0.5)
    lim = np.clip(0.75 * ramp, -1, 2.2)
    look = 0.5 * np.interp(lim, [-1, 0, 1, 2], [2, 0, 1, 5])
    y = 2 * look - stp
    prof = 2 * np.interp(t, [0, 1, 2], [0, 3, -1])
    assert np.allclose(r["ramp"], ramp, atol=1e-12)
    assert np.allclose(r["y"], y, atol=1e-12)
    assert np.allclose(r["prof"], prof, atol=1e-12)
    assert np.allclose(r["y3"], y + 0.5 * prof + 4 * 0, atol=1e-12)  # u3 open: 0


def test_abc_reference(tmp_path):
    text = """
.include "controls.cir"
R1 th signal_ramp y0=0 y1=20 t0=0 t1=1
REF th a b c abc_reference Iref=80
R2 th a2 b2 c2 sc abc_reference Iref=80
K1 th sc gain k=0.1
.output th = th
.output a = a
.output b = b
.output c = c
.output a2 = a2
.output c2 = c2
"""
    r = run(tmp_path, text, step=0.01, stop=1)
    th = r["th"]
    assert np.allclose(r["a"], -80 * np.sin(th), atol=1e-12)
    assert np.allclose(r["b"], -80 * np.sin(th - 2 * math.pi / 3), atol=1e-12)
    assert np.allclose(r["c"], -80 * np.sin(th - 4 * math.pi / 3), atol=1e-12)
    assert np.allclose(r["a"] + r["b"] + r["c"], 0, atol=1e-9)
    assert np.allclose(r["a2"], -80 * 0.1 * th * np.sin(th), atol=1e-12)
    assert np.allclose(r["c2"], -80 * 0.1 * th * np.sin(th - 4 * math.pi / 3), atol=1e-12)


PI_SYSTEM = """
.include "controls.cir"
U1 u signal_step y0=1 y1=-1 t0=0.5
C1 u y pi kp=2 ki=10 ymin=-5 ymax=5 kaw=20
.output y = y
.output xi = C1.xi
"""


def pi_exact(t):
    """Closed form for kp = 2, ki = 10, limits ±5, kaw = 20, u = +1 then -1 from 0.5 s."""
    xi = np.empty_like(t)
    x05 = 3.5 - 0.5 * math.exp(-20 * 0.2)
    t_sat = 0.5 + (x05 + 3) / 10  # v = -2 + xi reaches -5
    for k, tk in enumerate(t):
        if tk < 0.3:
            xi[k] = 10 * tk
        elif tk < 0.5:
            xi[k] = 3.5 - 0.5 * math.exp(-20 * (tk - 0.3))
        elif tk < t_sat:
            xi[k] = x05 - 10 * (tk - 0.5)
        else:
            xi[k] = -3.5 + 0.5 * math.exp(-20 * (tk - t_sat))
    u = np.where(t >= 0.5, -1.0, 1.0)
    return xi, np.clip(2 * u + xi, -5, 5)


def test_pi_anti_windup_closed_form(tmp_path):
    r = run(tmp_path, PI_SYSTEM, step=1e-4, stop=1.5)
    xi, y = pi_exact(r["time"])
    e_xi = np.max(np.abs(r["xi"] - xi)) / 5
    e_y = np.max(np.abs(r["y"] - y)) / 5
    print(f"pi: largest error xi {e_xi:.1e}, y {e_y:.1e} of the limit")
    assert e_xi < 1e-3 and e_y < 1e-3


def test_pi_without_anti_windup_winds_up(tmp_path):
    r = run(tmp_path, PI_SYSTEM.replace("kaw=20", "kaw=0"), step=1e-3, stop=1.0)
    t = r["time"]
    xi = np.where(t < 0.5, 10 * t, 5 - 10 * (t - 0.5))
    # the trapezoidal step across the input's jump averages the two slopes: an offset of ki·h
    assert np.max(np.abs(r["xi"] - xi)) < 1.01e-2
    assert r["y"][np.searchsorted(t, 0.3)] == pytest.approx(5, abs=1e-9)


DRIVER = """
.include "controls.cir"
.include "vehicles.cir"
.include "mechanics.cir"
.table cycle (0, 0) (10, 10) (20, 10) (30, 0) (40, 0)
DRV v F vref driver cycle=cycle kp=2000 ki=200 kff=1562 ymin=-6000 ymax=2500 kaw=2
FS body F force_signal
VEH body vehicle_longitudinal M=1562
VS body v velocity_sensor
.output v = v
.output vref = vref
.output F = F
.output xi = DRV.xi
"""


def test_driver_follows_speed_table_with_vehicle_longitudinal(tmp_path):
    r = run(tmp_path, DRIVER, step=0.01, stop=40)
    t = r["time"]
    M, g, rho, cd, A, crr = 1562.0, 9.81, 1.2, 0.25, 2.04, 0.01
    tx, vx = [0, 10, 20, 30, 40], [0, 10, 10, 0, 0]

    def vref(t):
        return np.interp(t, tx, vx)

    def slope(t):
        if t <= tx[0] or t >= tx[-1]:
            return 0.0
        k = np.searchsorted(tx, t, side="right") - 1
        return (vx[k + 1] - vx[k]) / (tx[k + 1] - tx[k])

    def rhs(t, y):
        v, xi = y
        e = vref(t) - v
        yu = 1562 * slope(t) + 2000 * e + xi
        F = min(max(yu, -6000), 2500)
        res = 0.5 * rho * cd * A * v * abs(v) + crr * M * g * math.tanh(v / 0.1)
        return [(F - res) / M, 200 * e + 2 * (F - yu)]

    ref = solve_ivp(rhs, (0, 40), [0.0, 0.0], method="LSODA", rtol=1e-10, atol=1e-10,
                    t_eval=t, max_step=0.005)
    e_v = np.max(np.abs(r["v"] - ref.y[0])) / 10
    e_xi = np.max(np.abs(r["xi"] - ref.y[1])) / np.max(np.abs(ref.y[1]))
    track = np.max(np.abs(r["v"] - r["vref"]))
    print(f"driver: speed error {e_v:.1e} of the peak, integrator {e_xi:.1e}; tracking within "
          f"{track:.4f} m/s; force range {r['F'].min():.0f} .. {r['F'].max():.0f} N")
    assert e_v < 1e-3 and e_xi < 1e-2
    assert track < 0.1
    assert np.allclose(r["vref"], vref(t), atol=1e-12)
