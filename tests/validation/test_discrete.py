"""The discrete net (issue 3): the elements of netlists/lib/switching.cir against analytic results,
the switched buck and its averaged twin, hysteresis current control, a fault on a DC motor with the
damped steps after a firing, chattering, and the factorisation cache.

Semantics used throughout (eleves_cir/stepping/solver.py): the guards are evaluated on the point of each
accepted step, the enabled transitions fire, the algebraic places are re-solved with the states
held, and the recorded sample at that time holds the values after the firings; the new marking
holds from the next step.  So for a purely algebraic circuit the recorded sample n is the circuit
in the mode that the guards choose at t(n): the sample-wise comparisons below are exact.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import RunError
from eleves_cir.stepping.solver import build_system, run_options, simulate

from ..conftest import EXAMPLES, ROOT


def _compile(tmp_path, name: str, text: str):
    path = tmp_path / f"{name}.cir"
    path.write_text(text, encoding="utf-8")
    return compile_file(path)


def _run(c, **kw):
    return simulate(c.net, options=run_options(c.net, **kw))


# ---------------------------------------------------------------------------------------------
# the library elements, one by one


def test_switch_follows_its_control_signal(tmp_path):
    """A 10 V source on R = 10 Ω through a switch driven by ctrl = sin(2π·1 kHz·t):
    i(t_n) = V/(R + Ron) where ctrl(t_n) > 0.5, V/(R + Roff) elsewhere (relative 1e-9)."""
    c = _compile(tmp_path, "sw", """
.include "electrical.cir"
.include "signals.cir"
.include "switching.cir"
V1 in gnd vsource V=10
CTL ctrl signal_sine amp=1 f=1k
S1 in out ctrl switch Ron=0.1 Roff=100k
R1 out gnd resistor R=10
G0 gnd ground
.output i = R1.p.i
.tran step=1u stop=3m
""")
    r = _run(c)
    t, i = r["time"], r["i"]
    ctrl = np.sin(2 * math.pi * 1e3 * t)
    expected = np.where(ctrl > 0.5, 10 / (10 + 0.1), 10 / (10 + 100e3))
    keep = np.abs(ctrl - 0.5) > 1e-9
    assert np.allclose(i[keep], expected[keep], rtol=1e-9, atol=0)
    # closed a third of the time (sin > 1/2 on (π/6, 5π/6)), to one step a period
    assert abs(np.mean(ctrl > 0.5) - 1 / 3) < 3 * 1e-3
    assert r.meta["firings"] == 6  # three periods, closes and opens once in each


def test_diode_half_wave_rectifier(tmp_path):
    """A 10 V, 50 Hz sine on R = 10 Ω through a diode with Vf = 0.7 V:
    i(t_n) = (v - Vf)/(R + Ron) where v(t_n) > Vf (conducting), v/(R + Roff) elsewhere (1e-9)."""
    c = _compile(tmp_path, "rect", """
.include "electrical.cir"
.include "switching.cir"
V1 in gnd vsine VA=10 f=50
D1 in out diode Vf=0.7 Ron=10m Roff=1meg
R1 out gnd resistor R=10
G0 gnd ground
.output i = R1.p.i
.output vd = in.v - out.v
.tran step=10u stop=40m
""")
    r = _run(c)
    t, i = r["time"], r["i"]
    v = 10 * np.sin(2 * math.pi * 50 * t)
    on = v > 0.7
    expected = np.where(on, (v - 0.7) / (10 + 10e-3), v / (10 + 1e6))
    keep = np.abs(v - 0.7) > 1e-4  # the two guards differ by V·R/Roff = 1e-4 V at the threshold
    assert np.allclose(i[keep], expected[keep], rtol=1e-9, atol=1e-15)
    # blocking: the reverse voltage is the whole source voltage
    assert np.allclose(r["vd"][v < -1], v[v < -1], rtol=2e-5)
    assert r.meta["firings"] == 4  # conducts once in each of the two periods


def test_hysteresis_relay_on_a_sine(tmp_path):
    """u = sin(2π·1 kHz·t) into a relay with ref = 0.2, band = 0.6 (thresholds 0.5 and -0.1),
    output ±1: starting low with u = 0 inside the band, y = +1 exactly where the phase
    φ = 2π·f·t mod 2π is in (π/6, π + asin(0.1)], -1 elsewhere."""
    c = _compile(tmp_path, "hyst", """
.include "signals.cir"
.include "switching.cir"
U u signal_sine amp=1 f=1k
H1 u y hysteresis ref=0.2 band=0.6 ylow=-1 yhigh=1
.output u = u
.output y = y
.tran step=1u stop=3m
""")
    r = _run(c)
    t, y = r["time"], r["y"]
    phi = np.mod(2 * math.pi * 1e3 * t, 2 * math.pi)
    lo, hi = math.pi / 6, math.pi + math.asin(0.1)
    expected = np.where((phi > lo) & (phi <= hi), 1.0, -1.0)
    keep = (np.abs(phi - lo) > 1e-9) & (np.abs(phi - hi) > 1e-9)
    assert np.array_equal(y[keep], expected[keep])
    assert set(np.unique(y)) == {-1.0, 1.0}
    # inside the band the relay keeps its mode: both outputs occur at u = 0.2
    near = np.abs(r["u"] - 0.2) < 0.01
    assert set(np.unique(y[near])) == {-1.0, 1.0}


def test_pwm_duty_and_edges(tmp_path):
    """PWM at 1 kHz with duty 0.3, step 1 µs (1000 steps a period): y(t_n) = 1 exactly where
    n mod 1000 < 300, so the mean over whole periods is the duty exactly; duty 0 and 1 give a
    constant output."""
    c = _compile(tmp_path, "pwm", """
.include "signals.cir"
.include "switching.cir"
.param D = 0.3
DUTY d signal_const value=D
P1 d y pwm f=1k
.output y = y
.tran step=1u stop=5m
""")
    r = _run(c)
    n = np.arange(len(r["time"]))
    expected = np.where(n % 1000 < 300, 1.0, 0.0)
    assert np.array_equal(r["y"], expected)
    assert r["y"][:-1].mean() == pytest.approx(0.3, abs=1e-12)
    for d, level in ((0.0, 0.0), (1.0, 1.0)):
        rr = simulate(c.net, overrides={"D": d}, options=run_options(c.net, stop=2e-3))
        assert np.all(rr["y"] == level)


def test_fault_degraded_connection(tmp_path):
    """A 10 V source on R = 5 Ω through a connection that degrades at 1.0005 ms from
    Rh = 1 mΩ to Rf = 5 Ω: i = V/(R + Rh) before, V/(R + Rf) = 1 A after (relative 1e-12)."""
    c = _compile(tmp_path, "fault", """
.include "electrical.cir"
.include "switching.cir"
V1 in gnd vsource V=10
F1 in out fault Rh=1m Rf=5 t_fault=1.0005m
R1 out gnd resistor R=5
G0 gnd ground
.output i = R1.p.i
.tran step=1u stop=2m
""")
    r = _run(c)
    t, i = r["time"], r["i"]
    expected = np.where(t < 1.0005e-3, 10 / (5 + 1e-3), 10 / (5 + 5))
    assert np.allclose(i, expected, rtol=1e-12, atol=0)
    assert r.meta["firings"] == 1


def test_fault_short_discharges_a_capacitor(tmp_path):
    """V = 10 V charges C = 10 µF through R = 1 kΩ; at 10.001 ms a short (Ron = 10 Ω) appears
    across C.  Before: v = v∞·(1 - exp(-t/τ0)), v∞ = V·Roff/(R + Roff), τ0 = C·(R‖Roff).
    After (from the firing sample t1): v = v1∞ + (v(t1) - v1∞)·exp(-(t - t1)/τ1),
    v1∞ = V·Ron/(R + Ron), τ1 = C·(R‖Ron) = 99 µs.  Tolerance: 1e-6 of V before, 1e-3 of the
    jump after (the two backward-Euler steps after the firing are first order, h/τ1 = 0.02)."""
    c = _compile(tmp_path, "short", """
.include "electrical.cir"
.include "switching.cir"
V1 in gnd vsource V=10
R1 in out resistor R=1k
C1 out gnd capacitor C=10u
F1 out gnd fault_short Ron=10 Roff=1meg t_fault=10.001m
G0 gnd ground
.output v = C1.v
.tran step=2u stop=11m
""")
    r = _run(c)
    t, v = r["time"], r["v"]
    V, R, C, Ron, Roff = 10.0, 1e3, 10e-6, 10.0, 1e6
    before = t < 10.001e-3
    vinf0, tau0 = V * Roff / (R + Roff), C * R * Roff / (R + Roff)
    assert np.max(np.abs(v[before] - vinf0 * (1 - np.exp(-t[before] / tau0)))) < 1e-6 * V
    k1 = int(np.argmax(~before))
    t1, v1 = t[k1], v[k1]
    vinf1, tau1 = V * Ron / (R + Ron), C * R * Ron / (R + Ron)
    va = vinf1 + (v1 - vinf1) * np.exp(-(t[k1:] - t1) / tau1)
    assert np.max(np.abs(v[k1:] - va)) < 1e-3 * abs(v1 - vinf1)
    assert abs(v[-1] - vinf1) < 1e-3 * abs(v1 - vinf1)  # 1 ms = 10·τ1 later: discharged


# ---------------------------------------------------------------------------------------------
# the switched buck and its averaged twin

BUCK = dict(Vin=48.0, D=0.5, L=100e-6, C=100e-6, R=2.0, fs=20e3)


@pytest.fixture(scope="module")
def buck():
    """The switched buck, every step recorded, with the state before and after each firing."""
    c = compile_file(EXAMPLES / "buck_switched.cir")
    sysm = build_system(c.net)
    fired = []
    r = simulate(c.net, options=run_options(c.net), system=sysm,
                 on_fire=lambda t, names, xb, xa: fired.append((t, names, xb, xa)))
    return c, sysm, r, fired


def _window(r, periods=100):
    """The last ``periods`` switching periods (settled: 20 ms is 50 time constants 2·R·C)."""
    t = r["time"]
    T = 1 / BUCK["fs"]
    return t >= t[-1] - periods * T - 1e-12, periods * T


def test_buck_switched_mean_output_voltage(buck):
    """Mean output over the last 100 periods within 1 % of D·Vin = 24 V."""
    _, _, r, _ = buck
    m, span = _window(r)
    mean_v = np.trapezoid(r["vout"][m], r["time"][m]) / span
    assert mean_v == pytest.approx(BUCK["D"] * BUCK["Vin"], rel=0.01)
    mean_i = np.trapezoid(r["il"][m], r["time"][m]) / span
    assert mean_i == pytest.approx(mean_v / BUCK["R"], rel=0.01)


def test_buck_switched_inductor_ripple(buck):
    """Peak-to-peak inductor ripple, each of the last 100 periods, within 5 % of
    (Vin - Vo)·D/(L·fs) = 6 A (Vo the mean output voltage)."""
    _, _, r, _ = buck
    m, span = _window(r)
    vo = np.trapezoid(r["vout"][m], r["time"][m]) / span
    formula = (BUCK["Vin"] - vo) * BUCK["D"] / (BUCK["L"] * BUCK["fs"])
    il = r["il"][m][:-1].reshape(100, -1)  # one row a period (100 steps each)
    ripple = il.max(axis=1) - il.min(axis=1)
    assert np.all(np.abs(ripple - formula) < 0.05 * formula)


def test_buck_avg_step_response(tmp_path):
    """The averaged buck (buck_avg cell, constant duty) is a second-order filter driven by D·Vin:
    v(t) = D·Vin·(1 - exp(-αt)·(cos ωd·t + α/ωd·sin ωd·t)), α = 1/(2RC), ω0² = 1/(LC),
    ωd² = ω0² - α²; il = C·dv/dt + v/R.  Within 2e-3 of the final values."""
    c = compile_file(EXAMPLES / "buck_avg.cir")
    r = _run(c)
    t = r["time"]
    Vs = BUCK["D"] * BUCK["Vin"]
    L, C, R = BUCK["L"], BUCK["C"], BUCK["R"]
    a, w0 = 1 / (2 * R * C), 1 / math.sqrt(L * C)
    wd = math.sqrt(w0**2 - a**2)
    va = Vs * (1 - np.exp(-a * t) * (np.cos(wd * t) + a / wd * np.sin(wd * t)))
    ila = C * Vs * np.exp(-a * t) * (w0**2 / wd) * np.sin(wd * t) + va / R
    assert np.max(np.abs(r["vout"] - va)) < 2e-3 * Vs
    assert np.max(np.abs(r["il"] - ila)) < 2e-3 * Vs / R


def test_buck_avg_agrees_with_the_switched_mean(buck):
    """The averaged twin's output agrees with the switched buck's mean within 1 %."""
    _, _, r, _ = buck
    m, span = _window(r)
    mean_v = np.trapezoid(r["vout"][m], r["time"][m]) / span
    ca = compile_file(EXAMPLES / "buck_avg.cir")
    ra = _run(ca)
    ma = ra["time"] >= ra["time"][-1] - span - 1e-12
    assert np.mean(ra["vout"][ma]) == pytest.approx(mean_v, rel=0.01)


def test_a_firing_loses_nothing(buck):
    """Across every firing of the buck (switch, diode, PWM: 400 periods) the states (inductor
    current, capacitor voltage) are equal before and after to the bit, while the algebraic
    places do change (the switch node jumps by Vin or more), and the recorded sample at a firing
    time is the state after it."""
    _, sysm, r, fired = buck
    assert len(fired) >= 800
    st = sysm.layout.is_state
    assert {sysm.layout.names[j] for j in np.flatnonzero(st)} == {"L1.i", "C1.v"}
    jumps = []
    for _t, _names, xb, xa in fired:
        assert np.array_equal(xb[st], xa[st])
        jumps.append(np.max(np.abs(xa[~st] - xb[~st])))
    assert np.median(jumps) > 0.9 * BUCK["Vin"]
    h = r.meta["step"]
    jl = sysm.layout.index["L1.i"]
    for t, _names, _xb, xa in fired[1:50]:
        k = int(round(t / h))
        assert r["time"][k] == pytest.approx(t, abs=1e-15)
        assert r["il"][k] == xa[jl]
    names = {n for _t, ns, _xb, _xa in fired for n in ns}
    assert {"S1.f1", "S1.f2", "D1.f1", "D1.f2", "PWM1.f1", "PWM1.f2"} <= names


def test_one_factorisation_per_marking_met(buck):
    """The cache keeps one factorisation per (kind, marking): at most three kinds (consistent
    initialisation, trapezoidal step, backward-Euler step) per marking met, and the same number
    after 2 ms (40 periods) as after 20 ms (400): it does not grow with the steps."""
    c, _, r, _ = buck
    meta = r.meta
    assert 2 <= meta["markings"] <= 8  # three two-mode elements: at most 2³ markings
    assert meta["factorisations"] <= 3 * meta["markings"]
    short = _run(c, stop=2e-3)
    assert short.meta["markings"] == meta["markings"]
    assert short.meta["factorisations"] == meta["factorisations"]
    assert meta["steps"] == 10 * short.meta["steps"]


# ---------------------------------------------------------------------------------------------
# hysteresis current control

HYST = dict(Vdc=100.0, R=1.0, L=10e-3, Ipk=10.0, f=50.0, dI=0.5, stop=40e-3)


@pytest.fixture(scope="module")
def hysteresis_rl():
    c = compile_file(EXAMPLES / "hysteresis_rl.cir")
    return _run(c)


def _back_voltage_amplitude():
    """e(t) = R·iref + L·diref/dt = Ipk·(R·sin ωt + ωL·cos ωt): amplitude Ipk·√(R² + (ωL)²)."""
    w = 2 * math.pi * HYST["f"]
    return HYST["Ipk"] * math.hypot(HYST["R"], w * HYST["L"])


def test_hysteresis_current_stays_in_the_band(hysteresis_rl):
    """After the first 2 ms, |i - iref| <= ΔI + h·s_max, s_max = (Vdc + E + R·2ΔI)/L the largest
    slope of the error: the guard sees the band crossed at the end of a step and the new voltage
    acts from the next one."""
    r = hysteresis_rl
    t = r["time"]
    m = t >= 2e-3
    err = np.abs(r["i"] - r["iref"])[m]
    h = r.meta["step"]
    slope = (HYST["Vdc"] + _back_voltage_amplitude() + HYST["R"] * 2 * HYST["dI"]) / HYST["L"]
    assert err.max() <= HYST["dI"] + h * slope
    assert err.max() >= HYST["dI"]  # the band is reached: the controller switches
    assert np.allclose(r["iref"], HYST["Ipk"] * np.sin(2 * math.pi * HYST["f"] * t), atol=1e-12)


def test_hysteresis_switching_count(hysteresis_rl):
    """The number of switchings against the analytic count.

    Derivation: with s = ±1 the bridge state, the load obeys s·Vdc = R·i + L·di/dt.  With
    δ = i - iref and e(t) = R·iref + L·diref/dt (the voltage the load needs to follow iref exactly),
    L·dδ/dt = s·Vdc - e(t) - R·δ.  Neglecting R·δ (<= 0.5 V against 100 V) and the change of e over
    one switching period (about 0.2 ms against 20 ms), δ rises from -ΔI to +ΔI in
    2ΔI·L/(Vdc - e) and falls back in 2ΔI·L/(Vdc + e): the switching period is
    T_sw = 4·ΔI·L·Vdc/(Vdc² - e²), so f_sw(t) = (Vdc² - e(t)²)/(4·ΔI·L·Vdc), with two switchings
    (comparator firings) a period:  N = ∫ 2·f_sw dt = ∫ (Vdc² - e²)/(2·ΔI·L·Vdc) dt.
    e = E·sin(ωt + φ), E = Ipk·√(R² + (ωL)²) = 32.97 V; over whole periods of the reference
    the mean of e² is E²/2, so N = T·(Vdc² - E²/2)/(2·ΔI·L·Vdc) = 378.3 for T = 40 ms.
    The issue asks 10 %; we hold 3 %: the only expected difference is the discrete-time overshoot
    of the band (about one step's slope, 1.3 % of the band)."""
    r = hysteresis_rl
    E = _back_voltage_amplitude()
    Vdc, dI, L = HYST["Vdc"], HYST["dI"], HYST["L"]
    n_formula = HYST["stop"] * (Vdc**2 - E**2 / 2) / (2 * dI * L * Vdc)
    # the same count by integrating f_sw(t) numerically on the run's time grid
    t = r["time"]
    w = 2 * math.pi * HYST["f"]
    e = HYST["Ipk"] * (HYST["R"] * np.sin(w * t) + w * L * np.cos(w * t))
    n_integral = np.trapezoid(2 * (Vdc**2 - e**2) / (4 * dI * L * Vdc), t)
    assert n_integral == pytest.approx(n_formula, rel=1e-6)
    assert r.meta["firings"] == pytest.approx(n_formula, rel=0.03)


# ---------------------------------------------------------------------------------------------
# a fault on the DC motor: damped steps after a firing

MOTOR = dict(R=0.5, L=1.5e-3, K=0.05, J=2.5e-4, B=1e-4, Roff=1e3, t_fault=0.3)


@pytest.fixture(scope="module")
def motor_fault():
    c = compile_file(EXAMPLES / "dc_motor_fault.cir")
    h = 10e-6
    damped = _run(c, interval=h)
    ringing = _run(c, interval=h, stop=0.302, damp_steps=0)
    return damped, ringing


def _after_fault(r):
    return int(np.searchsorted(r["time"], MOTOR["t_fault"] - 1e-12))


def test_fault_open_dc_motor_quasi_static_current(motor_fault):
    """From t1 = 0.301 s on the armature current is quasi-static, ia = -K·w/(R + Roff): |ia|
    equals K·|w|/(R + Roff) within 1e-3 relative, with no sign alternation from step to step (ia
    keeps its sign and |ia| decreases at every step, following w)."""
    r, _ = motor_fault
    m = r["time"] >= 0.301 - 1e-12
    ia, w = r["ia"][m], r["w"][m]
    qs = MOTOR["K"] * np.abs(w) / (MOTOR["R"] + MOTOR["Roff"])
    assert np.max(np.abs(np.abs(ia) - qs) / qs) < 1e-3
    assert np.all(ia < 0)
    assert np.all(np.diff(ia) > 0)


def test_fault_open_dc_motor_speed_decay(motor_fault):
    """w(t) = w(t1)·exp(-(B + K²/(R + Roff))·(t - t1)/J) from t1 = 0.301 s, within 1e-3 relative."""
    r, _ = motor_fault
    m = r["time"] >= 0.301 - 1e-12
    t, w = r["time"][m], r["w"][m]
    K, R, Roff, B, J = (MOTOR[k] for k in ("K", "R", "Roff", "B", "J"))
    wa = w[0] * np.exp(-(B + K**2 / (R + Roff)) * (t - t[0]) / J)
    assert np.max(np.abs(w - wa) / wa) < 1e-3
    assert w[0] > 200  # the motor ran at speed before the fault (final speed K·V/(R·B + K²))


def _deviation(r):
    """Armature current minus its quasi-static value -K·w/(R + Roff), from the firing sample on."""
    k = _after_fault(r)
    ia, w = r["ia"][k:], r["w"][k:]
    return ia + MOTOR["K"] * w / (MOTOR["R"] + MOTOR["Roff"])


def test_fault_open_damped_steps_are_backward_euler(motor_fault):
    """After the firing the armature mode has τ = L/(R + Roff) = 1.5 µs against h = 10 µs.  Per
    step backward Euler multiplies its deviation by 1/(1 + h/τ) = 0.130, the trapezoidal rule by
    (1 - h/2τ)/(1 + h/2τ) = -0.539.  With damp_steps = 2: two backward-Euler ratios, then
    trapezoidal ones; the current itself changes sign once only (the physical decay through 0).
    With damp_steps = 0: trapezoidal from the firing on, and the current alternates in sign from
    step to step: the damping is what removes the ringing.  Ratios within 1e-3."""
    damped, ringing = motor_fault
    h = damped.meta["step"]
    tau = MOTOR["L"] / (MOTOR["R"] + MOTOR["Roff"])
    be, trap = 1 / (1 + h / tau), (1 - h / (2 * tau)) / (1 + h / (2 * tau))
    d = _deviation(damped)
    ratios = d[1:5] / d[:4]
    assert ratios == pytest.approx([be, be, trap, trap], rel=1e-3)
    k = _after_fault(damped)
    ia = damped["ia"][k:k + 12]
    assert np.count_nonzero(np.diff(np.sign(ia))) <= 1

    d0 = _deviation(ringing)
    assert d0[1:5] / d0[:4] == pytest.approx([trap] * 4, rel=1e-3)
    k0 = _after_fault(ringing)
    ia0 = ringing["ia"][k0:k0 + 8]
    flips = np.count_nonzero(np.sign(ia0[1:]) != np.sign(ia0[:-1]))
    assert flips >= 5  # 0.47, -0.27, 0.13, -0.09, 0.03, -0.03, ...


# ---------------------------------------------------------------------------------------------
# chattering


def test_chattering_net_names_both_events():
    """Two transitions that re-enable each other stop the run with a RunError naming both."""
    c = compile_file(ROOT / "tests" / "data" / "chatter.cir")
    with pytest.raises(RunError) as info:
        _run(c)
    msg = str(info.value)
    assert "chattering" in msg
    assert "FF.f1" in msg and "FF.f2" in msg
    assert "3e-06" in msg  # the time it happened
    partial = info.value.partial
    assert partial is not None and not partial.meta["complete"]
