"""vehicle_planar (netlists/lib/vehicles.cir, paper eq. 2, 8, 9, 10, 16) against independent
integrations of the same equations with scipy's solve_ivp (Radau, rtol 1e-10) and the linear
bicycle model.

- vehicle_coast.cir: coasting from 20 m/s, steering 0, no tractive force: vx(t) and X(t) within
  1e-4 of their peak over 20 s; vy, r, Y stay 0; Nf, Nr (eq. 16) from vx' at every sample (1e-9);
- vehicle_coast_wheels.cir: the same body on four free Burckhardt wheels (wheel numbering A2):
  vx and w1 within 1e-4 of their peak over 5 s against a solve_ivp of the body + wheel ODE;
- vehicle_turn.cir: constant steering 0.01 rad at 15 m/s without resistances: the yaw rate after
  4 s within 0.5 % of the bicycle formula r = vx·δ/(L + Ku·vx²) at the current vx, and the
  whole state (vx, vy, r, X, Y, psi) within 1e-4 of its peak against solve_ivp of eq. 2 and 8;
  the hub speeds follow eq. 10 and the sideslip angles eq. 7 (1e-9).
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate

from ..conftest import EXAMPLES

MV, JV, LF, LR = 1562.0, 2630.0, 1.104, 1.421
CF, CR, HCG, D = 37407.0, 51918.0, 0.5, 0.75
AF, RHO, CPX, CRR, G = 2.04, 1.2, 0.25, 0.01, 9.81
RW, JW = 0.294, 1.434
C1, C2, C3 = 1.2801, 23.99, 0.52
FZ = MV * G / 4
L = LF + LR


def body_rhs(vx, vy, r, psi, delta, ftot, fyaw, rho=RHO, crr=CRR):
    """Eq. 8, 9 and 2 with A4: returns vx', vy', r', X', Y', psi'."""
    vxs = max(vx, 1.0)
    fres = 0.5 * rho * CPX * AF * math.hypot(vx, vy) * vx + crr * MV * G * math.tanh(vx / 0.1)
    dvx = vy * r + (ftot - fres) / MV + CF * delta / MV * ((vy + r * LF) / vxs - delta)
    dvy = (-(CR + CF) / (MV * vxs) * vy + ((CR * LR - CF * LF) / (MV * vxs) - vx) * r
           + CF / MV * delta)
    dr = ((CR * LR - CF * LF) / (JV * vxs) * vy - (CR * LR ** 2 + CF * LF ** 2) / (JV * vxs) * r
          + CF * LF / JV * delta + D / JV * fyaw)
    return [dvx, dvy, dr, vx * math.cos(psi) - vy * math.sin(psi),
            vx * math.sin(psi) + vy * math.cos(psi), r]


def mu_burckhardt(s):
    sr = abs(s)
    if sr < 1e-9:
        return (C1 * C2 - C3) * s
    return (C1 * (1 - math.exp(-C2 * sr)) - C3 * sr) * s / sr


def max_err(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


def test_vehicle_planar_coasting_matches_solve_ivp():
    net = compile_file(EXAMPLES / "validation" / "vehicle_coast.cir").net
    r = simulate(net, options=run_options(net, step=1e-2, stop=20))
    t = r["time"]
    ref = solve_ivp(lambda t, y: body_rhs(y[0], 0, 0, 0, 0, 0, 0)[:1] + [y[0]], (0, 20),
                    [20.0, 0.0], method="Radau", rtol=1e-10, atol=1e-10, t_eval=t)
    e_vx, e_x = max_err(r["vx"], ref.y[0]), max_err(r["X"], ref.y[1])
    print(f"coasting: vx(20 s) = {r['vx'][-1]:.5f} m/s (solve_ivp {ref.y[0][-1]:.5f}), "
          f"X = {r['X'][-1]:.3f} m ({ref.y[1][-1]:.3f}); errors {e_vx:.1e}, {e_x:.1e} of peak")
    assert e_vx < 1e-4 and e_x < 1e-4
    for name in ("vy", "r", "Y", "alpha_f"):
        assert np.max(np.abs(r[name])) < 1e-12
    ax = r["ax"]
    dvx = np.array([body_rhs(v, 0, 0, 0, 0, 0, 0)[0] for v in r["vx"]])
    assert np.allclose(ax, dvx, rtol=1e-6, atol=1e-9)
    assert np.allclose(r["Nf"], MV / 2 * (G * LR - HCG * ax) / L, rtol=1e-9)
    assert np.allclose(r["Nr"], MV / 2 * (G * LF + HCG * ax) / L, rtol=1e-9)
    assert np.allclose(2 * (r["Nf"] + r["Nr"]), MV * G, rtol=1e-12)


def test_vehicle_planar_coasting_on_wheels_matches_solve_ivp():
    net = compile_file(EXAMPLES / "validation" / "vehicle_coast_wheels.cir").net
    r = simulate(net, options=run_options(net, step=1e-3, stop=5))
    t = r["time"]

    def rhs(t, y):
        vx, w = y
        s = (RW * w - vx) / max(abs(RW * w), abs(vx), 0.5)
        ft = FZ * mu_burckhardt(s)
        return [body_rhs(vx, 0, 0, 0, 0, 4 * ft, 0)[0], -RW * ft / JW]

    ref = solve_ivp(rhs, (0, 5), [20.0, 20.0 / RW], method="Radau", rtol=1e-10, atol=1e-10,
                    t_eval=t)
    e_vx, e_w = max_err(r["vx"], ref.y[0]), max_err(r["w1"], ref.y[1])
    print(f"coasting on wheels: vx(5 s) = {r['vx'][-1]:.5f} m/s (solve_ivp {ref.y[0][-1]:.5f}), "
          f"w1 = {r['w1'][-1]:.5f} rad/s ({ref.y[1][-1]:.5f}); errors {e_vx:.1e}, {e_w:.1e}")
    assert e_vx < 1e-4 and e_w < 1e-4
    assert np.allclose(r["w1"], r["w4"], rtol=1e-12)
    assert np.max(np.abs(r["r"])) < 1e-12


def test_vehicle_planar_steady_turn_matches_bicycle_model():
    net = compile_file(EXAMPLES / "validation" / "vehicle_turn.cir").net
    delta = 0.01
    r = simulate(net, options=run_options(net, step=1e-3, stop=4))
    t = r["time"]
    ku = MV * (CR * LR - CF * LF) / (L * CF * CR)
    vx = r["vx"][-1]
    r_bicycle = vx * delta / (L + ku * vx ** 2)
    print(f"steady turn: r(4 s) = {r['r'][-1]:.6f} rad/s at vx = {vx:.4f} m/s, bicycle model "
          f"{r_bicycle:.6f} rad/s (gap {100 * (r['r'][-1] / r_bicycle - 1):+.3f} %)")
    assert r["r"][-1] == pytest.approx(r_bicycle, rel=5e-3)
    ref = solve_ivp(lambda t, y: body_rhs(y[0], y[1], y[2], y[5], delta, 0, 0, rho=0, crr=0),
                    (0, 4), [15.0, 0, 0, 0, 0, 0], method="Radau", rtol=1e-10, atol=1e-12,
                    t_eval=t)
    for k, name in enumerate(("vx", "vy", "r", "X", "Y", "psi")):
        e = max_err(r[name], ref.y[k])
        print(f"   {name}: error {e:.1e} of peak")
        assert e < 1e-4
    vxs, vys, rs = r["vx"], r["vy"], r["r"]
    assert np.allclose(r["u1"], (vxs + D * rs) * math.cos(delta) + (vys + LF * rs) * math.sin(delta),
                       rtol=1e-9)
    assert np.allclose(r["u3"], (vxs - D * rs) * math.cos(delta) + (vys + LF * rs) * math.sin(delta),
                       rtol=1e-9)
    assert np.allclose(r["alpha_f"], (vys + LF * rs) / np.maximum(vxs, 1) - delta, atol=1e-12)
    assert np.allclose(r["alpha_r"], (vys - LR * rs) / np.maximum(vxs, 1), atol=1e-12)
