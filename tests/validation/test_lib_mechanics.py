"""The elements of netlists/lib/mechanics.cir: gear, brake, speed_sensor, velocity_sensor,
force_source, force_signal, velocity_source, mass.

- gear, power forwards: a torque T on the input accelerates an inertia on the output,
  J·wb' = eta·N·T, and the input turns N times faster (1e-9);
- gear, power backwards: a spinning output inertia drives a damper on the input; the losses
  make the damper look 1/eta heavier, w(t) = w0·exp(-N²·B·t/(eta·J)) (1e-6 of w0);
- brake: a spinning inertia stopped by the commanded Coulomb torque Tmax·cmd: w = w0 - T·t/J
  down to 1 rad/s (1e-6 of w0), then held at standstill (|w| < 1e-6 after 0.5 s more);
- mass with force_signal and force_source: v(t) = ∫(F(t) - F0)/M (1e-9), read through
  velocity_sensor; velocity_source holds its speed whatever the force.
"""


import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate


def run(tmp_path, text, **opts):
    p = tmp_path / "sys.cir"
    p.write_text(text, encoding="utf-8")
    net = compile_file(p).net
    return simulate(net, options=run_options(net, **opts))


def test_gear_forward_power(tmp_path):
    r = run(tmp_path, """
.include "mechanics.cir"
.include "rotational.cir"
T1 in torque_source T=10
G1 in out gear N=8 eta=0.9
J1 out inertia J=2
S1 in w_in speed_sensor
.output wb = J1.w
.output wa = w_in
.output tau_b = G1.b.tau
""", step=1e-3, stop=1.0)
    t = r["time"]
    assert np.allclose(r["wb"], 0.9 * 8 * 10 * t / 2, rtol=1e-9, atol=1e-12)
    assert np.allclose(r["wa"], 8 * r["wb"], rtol=1e-12, atol=1e-12)
    assert r["tau_b"][-1] == pytest.approx(-0.9 * 8 * 10, rel=1e-12)


def test_gear_backward_power(tmp_path):
    N, B, eta, J, w0 = 5.0, 0.02, 0.8, 3.0, 100.0
    r = run(tmp_path, f"""
.include "mechanics.cir"
.include "rotational.cir"
D1 in damper B={B}
G1 in out gear N={N} eta={eta}
J1 out inertia J={J} w0={w0}
.output w = J1.w
""", step=1e-3, stop=2.0)
    t = r["time"]
    w = w0 * np.exp(-N * N * B * t / (eta * J))
    print(f"gear, power backwards: w(2 s) = {r['w'][-1]:.6f} rad/s (exact {w[-1]:.6f})")
    assert np.max(np.abs(r["w"] - w)) < 1e-6 * w0


def test_brake_stops_an_inertia(tmp_path):
    J, w0, Tmax, cmd = 1.5, 50.0, 100.0, 0.6
    r = run(tmp_path, f"""
.include "mechanics.cir"
.include "rotational.cir"
.include "signals.cir"
C1 cmd signal_const value={cmd}
B1 shaft cmd brake Tmax={Tmax}
J1 shaft inertia J={J} w0={w0}
.output w = J1.w
.output T = B1.T
""", step=1e-3, stop=2.0)
    t = r["time"]
    w = w0 - Tmax * cmd * t / J
    moving = w > 1.0
    print(f"brake: stops at {w0 * J / (Tmax * cmd):.4f} s; w(2 s) = {r['w'][-1]:.2e} rad/s")
    assert np.max(np.abs(r["w"][moving] - w[moving])) < 1e-6 * w0
    assert np.allclose(r["T"][moving], Tmax * cmd, rtol=1e-6)
    assert np.max(np.abs(r["w"][t > w0 * J / (Tmax * cmd) + 0.5])) < 1e-6


def test_mass_force_sources_and_sensors(tmp_path):
    r = run(tmp_path, """
.include "mechanics.cir"
.include "controls.cir"
R1 F signal_ramp y0=0 y1=300 t0=0 t1=2
FS1 body F force_signal
FS2 body force_source F=-50
M1 body mass M=20 v0=1
VS body v velocity_sensor
VS2 road velocity_source V=7.5
FS3 road force_source F=1e4
VR road vr velocity_sensor
.output v = v
.output vr = vr
""", step=1e-3, stop=3.0)
    t = r["time"]
    # F(t) = 150·t up to 2 s, then 300; minus 50 N
    dv = np.where(t < 2, 75 * t ** 2, 300 + 300 * (t - 2)) / 20 - 50 * t / 20
    assert np.allclose(r["v"], 1 + dv, rtol=1e-9, atol=1e-9)
    assert np.allclose(r["vr"], 7.5, rtol=1e-12)
