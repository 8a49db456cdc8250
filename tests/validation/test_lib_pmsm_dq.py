"""pmsm_dq (netlists/lib/motors_ac.cir), the PMSM in the rotor frame.

Fed by three balanced sine sources synchronous with the rotor (Vk = V·sin(θe + φ - k·2π/3)) at a
constant speed, so that vd = V·sin φ and vq = -V·cos φ are constant:
- non-salient (Ld = Lq = Ls): the phase currents equal the exact solution used for pmsm_abc
  (test_lib_pmsm_abc.py), forced phasor plus the natural mode, within 0.1 % of their peak;
  the torque is 1.5·K·iq;
- salient (Ld = 8 mH, Lq = 14 mH): id, iq against solve_ivp of the dq equations (1e-4 of the
  peak) and the torque 1.5·p·(ψm·iq + (Ld - Lq)·id·iq) against the steady state of the dq
  equations solved as a 2x2 linear system (after 0.6 s, 0.2 %).
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate

from .test_lib_pmsm_abc import SHIFTS, analytic

RS, K, P, V, PHI, W = 0.15, 5.318, 16, 100.0, 1.2, 10.0
SYSTEM = """
.include "motors_ac.cir"
.include "basic.cir"
.param W = 10 [rad/s]
.param V = 100 [V]
.param phi = 1.2 [rad]
.param fe = 16*W/(2*pi) [Hz]
VA a gnd vsine VA=V f=fe phase=phi
VB b gnd vsine VA=V f=fe phase=phi-2*pi/3
VC c gnd vsine VA=V f=fe phase=phi-4*pi/3
G0 gnd ground
M1 a b c shaft theta pmsm_dq Ld={Ld} Lq={Lq}
S1 shaft speed_source W=W
.output ia = a.i
.output ib = b.i
.output ic = c.i
.output id = M1.id
.output iq = M1.iq
.output Tm = M1.Tm
"""


def build(tmp_path, Ld, Lq):
    p = tmp_path / "dq.cir"
    p.write_text(SYSTEM.replace("{Ld}", str(Ld)).replace("{Lq}", str(Lq))
                 .replace("a.i", "-VA.p.i").replace("b.i", "-VB.p.i").replace("c.i", "-VC.p.i"),
                 encoding="utf-8")
    return compile_file(p).net


def test_pmsm_dq_non_salient_equals_phase_model(tmp_path):
    net = build(tmp_path, 10.4e-3, 10.4e-3)
    r = simulate(net, options=run_options(net, step=1e-4, stop=0.25))
    t = r["time"]
    I, cur, tm = analytic(t, W)
    for name in SHIFTS:
        err = np.max(np.abs(r[name] - cur[name])) / np.max(np.abs(cur[name]))
        print(f"pmsm_dq, Ld = Lq: {name} waveform error {err:.1e} of peak")
        assert err < 1e-3
    assert np.max(np.abs(r["Tm"] - tm)) < 1e-3 * np.max(np.abs(tm))
    assert np.allclose(r["Tm"], 1.5 * K * r["iq"], rtol=1e-12)


def test_pmsm_dq_salient_against_solve_ivp_and_steady_state(tmp_path):
    Ld, Lq = 8e-3, 14e-3
    net = build(tmp_path, Ld, Lq)
    r = simulate(net, options=run_options(net, step=1e-4, stop=0.6))
    we, psim = P * W, K / P
    vd, vq = V * math.sin(PHI), -V * math.cos(PHI)

    def rhs(t, y):
        i_d, i_q = y
        return [(vd - RS * i_d + we * Lq * i_q) / Ld, (vq - RS * i_q - we * (Ld * i_d + psim)) / Lq]

    ref = solve_ivp(rhs, (0, 0.6), [0.0, 0.0], method="Radau", rtol=1e-10, atol=1e-10,
                    t_eval=r["time"])
    for k, name in enumerate(("id", "iq")):
        err = np.max(np.abs(r[name] - ref.y[k])) / np.max(np.abs(ref.y[k]))
        print(f"pmsm_dq, salient: {name} error {err:.1e} of peak against solve_ivp")
        assert err < 1e-4
    A = np.array([[RS, -we * Lq], [we * Ld, RS]])
    i_d, i_q = np.linalg.solve(A, [vd, vq - we * psim])
    t_ss = 1.5 * P * (psim * i_q + (Ld - Lq) * i_d * i_q)
    print(f"pmsm_dq, salient: torque at 0.6 s {r['Tm'][-1]:.3f} N·m, steady state {t_ss:.3f}")
    assert r["Tm"][-1] == pytest.approx(t_ss, rel=2e-3)
    # no zero-sequence current: the star point is isolated
    assert np.max(np.abs(r["ia"] + r["ib"] + r["ic"])) < 1e-9
