"""Linearisation and frequency response (issue 18) against analytic results.

- DC motor (``dc_motor`` on an inertia and a damper, netlists/examples/dc_motor.cir): the speed
  over the supply voltage, w/V = K / ((L·s + R)(J·s + B) + K²); the poles are the roots of that
  denominator; the operating point is w = K·V/(R·B + K²).
- The linear bicycle model (``vehicle_planar``'s mass Mv, yaw inertia Jv, cornering stiffnesses
  Cf, Cr and axle distances lf, lr) at a constant forward speed V = 20 m/s, on a net that holds
  it (four force sources balance the drag and the rolling resistance at V): the steering to yaw
  rate transfer function and the eigenvalues of

      Mv·vy' = -(Cf + Cr)/V·vy + ((Cr·lr - Cf·lf)/V - Mv·V)·r + Cf·δ
      Jv·r'  = (Cr·lr - Cf·lf)/V·vy - (Cf·lf² + Cr·lr²)/V·r + Cf·lf·δ.

  The vehicle has no equilibrium (its position grows): the model is linearized at t = 0 of a
  transient (``at=0``), and its X, Y, ψ and vx modes are the rest of the spectrum.
- A PI current loop of ``pmsm_dq`` driven by ``inverter_foc`` with the rotor held at standstill
  (Ld = Lq = L): each axis is L·i' = v - Rs·i with v = kp·(i_ref - i) + x, x' = ki·(i_ref - i),
  closed-loop poles the roots of L·s² + (Rs + kp)·s + ki (twice), i/i_ref = (kp·s + ki) /
  (L·s² + (Rs + kp)·s + ki); the angle θ is free at standstill (held, a zero eigenvalue).  The
  same loop at 100 rad/s, linearized at 5 ms of a transient (no equilibrium: θ turns), has the
  same poles: the decoupling cancels the motional terms.

Measured (numpy backend): the transfer functions within 2.4e-16 (motor; 2.3e-16 from the
frequency response), 3.4e-16 (bicycle), 5.4e-16 (the loop at standstill) and 4.5e-16 (turning)
relative of the analytic ones at 0.1 Hz - 1 kHz; the parameter input's DC gain dw/dK within
8.6e-13 (central differences); the eigenvalues to the printed digits (-2.85957388 ± 3.42157554j
for the bicycle at 20 m/s, -364.92189406 and -685.07810594 for the loop).  The tests assert
1e-12 (1e-9 turning, 1e-6 for the difference quotient).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eleves_cir.analyses.ac import ac
from eleves_cir.analyses.linearize import linearize
from eleves_cir.analyses.op import operating_point
from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import RunError

from ..conftest import EXAMPLES

FREQS = np.array([0.1, 1.0, 3.0, 10.0, 30.0, 100.0, 1000.0])


def compile_text(tmp_path: Path, text: str):
    p = tmp_path / "c.cir"
    p.write_text(text, encoding="utf-8")
    return compile_file(p).net


def close(a, b, rtol):
    a, b = np.sort_complex(np.asarray(a, complex)), np.sort_complex(np.asarray(b, complex))
    return np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300)) < rtol


# ---------------------------------------------------------------------------------------------
# the DC motor

R, L, K, J, B, V = 0.5, 1.5e-3, 0.05, 2.5e-4, 1e-4, 12.0


def motor_tf(s):
    return K / ((L * s + R) * (J * s + B) + K ** 2)


def test_dc_motor_speed_over_voltage():
    net = compile_file(EXAMPLES / "dc_motor.cir").net
    op = operating_point(net)
    assert op["w"] == pytest.approx(K * V / (R * B + K ** 2), rel=1e-12)
    m = linearize(net, ["Vs"], ["w", "ia"])
    assert m.states and set(m.states) <= {"J1.w", "M1.ia", "M1.wr", "shaft.w"}
    s = 2j * np.pi * FREQS
    h = m.transfer(s)[:, 0, 0]
    assert np.max(np.abs(h / motor_tf(s) - 1)) < 1e-12
    poles = np.roots([L * J, L * B + R * J, R * B + K ** 2])
    assert close(m.eigenvalues, poles, 1e-9)
    # the frequency response (the descriptor system, no elimination) says the same
    r = ac(net, "Vs", ["w"], freq_hz=FREQS)
    assert np.max(np.abs(r.response[:, 0] / motor_tf(s) - 1)) < 1e-12
    # and the current: ia/V = (J·s + B) / ((L·s + R)(J·s + B) + K²)
    hi = m.transfer(s)[:, 1, 0]
    assert np.max(np.abs(hi / ((J * s + B) * motor_tf(s) / K) - 1)) < 1e-12


def test_dc_motor_parameter_input(tmp_path):
    """A parameter as the input: d(w)/d(K) at the operating point, from the model's D - C·A⁻¹·B
    (its DC gain), against the derivative of w = K·V/(R·B + K²)."""
    net = compile_file(EXAMPLES / "dc_motor.cir").net
    m = linearize(net, ["M1.K"], ["w"])
    dc = (m.D - m.C @ np.linalg.solve(m.A, m.B))[0, 0]
    exact = V * (R * B + K ** 2 - 2 * K ** 2) / (R * B + K ** 2) ** 2
    assert dc == pytest.approx(exact, rel=1e-6)  # central differences, step 1e-6·K


# ---------------------------------------------------------------------------------------------
# the bicycle model

BICYCLE = """
.include "vehicles.cir"
.include "mechanics.cir"
.include "signals.cir"
.param V = 20 [m/s]
.param Mv = 1562
.param rho = 1.2
.param Cpx = 0.25
.param Af = 2.04
.param Crr = 0.01
.param Fres = 0.5*rho*Cpx*Af*V*V + Crr*Mv*9.81*tanh(V/0.1)
BODY w1 w2 w3 w4 delta af ar vehicle_planar vx0=V Mv=Mv rho=rho Cpx=Cpx Af=Af Crr=Crr
F1 w1 force_source F=Fres/4
F2 w2 force_source F=Fres/4
F3 w3 force_source F=Fres/4
F4 w4 force_source F=Fres/4
SD delta signal_const value=0
.output r = BODY.r
.output vy = BODY.vy
.tran step=1m stop=1
"""
Mv, Jv, lf, lr, Cf, Cr, Vx = 1562.0, 2630.0, 1.104, 1.421, 37407.0, 51918.0, 20.0


def bicycle_matrices():
    A = np.array([[-(Cf + Cr) / (Mv * Vx), (Cr * lr - Cf * lf) / (Mv * Vx) - Vx],
                  [(Cr * lr - Cf * lf) / (Jv * Vx), -(Cf * lf ** 2 + Cr * lr ** 2) / (Jv * Vx)]])
    Bm = np.array([[Cf / Mv], [Cf * lf / Jv]])
    return A, Bm


def test_bicycle_model_steering_to_yaw_rate(tmp_path):
    net = compile_text(tmp_path, BICYCLE)
    # no equilibrium: X grows at 20 m/s
    with pytest.raises(RunError, match="'BODY.X', 'BODY.Y' only integrate") as exc:
        operating_point(net)
    assert "cannot settle" in exc.value.render()
    m = linearize(net, ["SD"], ["r", "vy"], at=0.0)
    A2, B2 = bicycle_matrices()
    s = 2j * np.pi * FREQS
    ref = np.array([(np.array([[0.0, 1.0]]) @ np.linalg.solve(z * np.eye(2) - A2, B2))[0, 0]
                    for z in s])
    h = m.transfer(s)[:, 0, 0]
    assert np.max(np.abs(h / ref - 1)) < 1e-12
    # the two eigenvalues of the bicycle model are among the model's; the others are those of
    # vx (drag: -dFres/dvx / Mv) and of the position and heading (zero)
    lam = np.linalg.eigvals(A2)
    for z in lam:
        assert np.min(np.abs(m.eigenvalues - z)) < 1e-9 * abs(z)
    dFres = 0.5 * 1.2 * 0.25 * 2.04 * 2 * Vx + 0.01 * Mv * 9.81 * (1 - np.tanh(Vx / 0.1) ** 2) / 0.1
    rest = [e for e in m.eigenvalues if np.min(np.abs(e - lam)) > 1e-6]
    assert len(rest) == 4
    assert np.min(np.abs(np.array(rest) + dFres / Mv)) < 1e-9
    assert sum(abs(e) < 1e-9 for e in rest) == 3
    # the yaw mode is damped: the model prints a damping ratio and a frequency for it
    k = int(np.argmin(np.abs(m.eigenvalues - lam[0])))
    assert 0 < m.damping[k] < 1 and m.frequencies_hz[k] > 0
    assert {"BODY.r", "BODY.vy"} >= {n for n, p in m.modes()[k]["states"]}


# ---------------------------------------------------------------------------------------------
# the PI current loop

FOC = """
.include "electrical.cir"
.include "signals.cir"
.include "rotational.cir"
.include "mechanics.cir"
.include "drivetrain.cir"
.include "motors_ac.cir"
.param L = 2m
.param Rs = 0.1
.param kp = 2
.param ki = 500
VB bus gnd vsource V=400
SD idr signal_const value=0
SQ iqr signal_const value=20
INV bus gnd a b c th wm idr iqr inverter_foc p=4 Ld=L Lq=L psim=0.1/4 kp=kp ki=ki
M1 a b c sh th pmsm_dq Ld=L Lq=L Rs=Rs K=0.1 p=4
W1 sh speed_source W={W}
WS sh wm speed_sensor
G0 gnd ground
.output iq = M1.iq
.output id = M1.id
.tran step=10u stop=10m
"""
Lm, Rsm, kp, ki = 2e-3, 0.1, 2.0, 500.0


def test_pmsm_pi_current_loop_closed_loop_poles(tmp_path):
    net = compile_text(tmp_path, FOC.format(W=0))
    op = operating_point(net)
    assert op["iq"] == pytest.approx(20.0, rel=1e-12) and abs(op["id"]) < 1e-9
    assert op.held == ("M1.th",)
    m = linearize(net, ["SQ", "SD"], ["iq", "id"])
    poles = np.roots([Lm, Rsm + kp, ki])
    nonzero = [e for e in m.eigenvalues if abs(e) > 1e-6]
    assert close(nonzero, np.concatenate([poles, poles]), 1e-9)
    assert sum(abs(e) <= 1e-6 for e in m.eigenvalues) == 1  # the angle
    s = 2j * np.pi * FREQS
    ref = (kp * s + ki) / (Lm * s ** 2 + (Rsm + kp) * s + ki)
    h = m.transfer(s)
    assert np.max(np.abs(h[:, 0, 0] / ref - 1)) < 1e-12
    assert np.max(np.abs(h[:, 1, 1] / ref - 1)) < 1e-12
    assert np.max(np.abs(h[:, 1, 0])) < 1e-12 * np.max(np.abs(ref))  # decoupled


def test_pmsm_pi_current_loop_turning(tmp_path):
    net = compile_text(tmp_path, FOC.format(W=100))
    with pytest.raises(RunError, match="M1.th' cannot settle"):
        operating_point(net)
    m = linearize(net, ["SQ"], ["iq"], at=5e-3)
    poles = np.roots([Lm, Rsm + kp, ki])
    nonzero = [e for e in m.eigenvalues if abs(e) > 1e-6]
    assert close(nonzero, np.concatenate([poles, poles]), 1e-9)
    s = 2j * np.pi * FREQS
    ref = (kp * s + ki) / (Lm * s ** 2 + (Rsm + kp) * s + ki)
    assert np.max(np.abs(m.transfer(s)[:, 0, 0] / ref - 1)) < 1e-9
