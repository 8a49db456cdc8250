"""vehicle_longitudinal (netlists/lib/vehicles.cir): mass, aerodynamic drag, rolling resistance
and grade.

- coast-down from 30 m/s on a flat road: M·v' = -a·v² - b (a = ½·ρ·Cd·A, b = Crr·M·g while
  v >> vrr) has the closed form v(t) = √(b/a)·tan(atan(v0·√(a/b)) - √(a·b)·t/M); the speed and
  the distance (its integral, (M/a)·ln(cos(φ0 - k·t)/cos φ0)) within 1e-5 of their peak;
- a constant force up a 3 % grade from 5 m/s: the speed against solve_ivp (1e-6 of the peak),
  heading to the steady speed √((F - Crr·M·g·cos θ - M·g·sin θ)/a).
"""

import math

import numpy as np
from scipy.integrate import solve_ivp

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate

M, CD, A, RHO, CRR, G = 1562.0, 0.25, 2.04, 1.2, 0.01, 9.81
AERO = 0.5 * RHO * CD * A


def run(tmp_path, text, **opts):
    p = tmp_path / "sys.cir"
    p.write_text(text, encoding="utf-8")
    net = compile_file(p).net
    return simulate(net, options=run_options(net, **opts))


def test_vehicle_longitudinal_coast_down_closed_form(tmp_path):
    r = run(tmp_path, """
.include "vehicles.cir"
.include "mechanics.cir"
F1 body force_source F=0
VEH body vehicle_longitudinal v0=30
.output v = VEH.v
.output x = VEH.x
""", step=0.05, stop=60)
    t = r["time"]
    b = CRR * M * G
    k = math.sqrt(AERO * b) / M
    phi0 = math.atan(30 * math.sqrt(AERO / b))
    v = math.sqrt(b / AERO) * np.tan(phi0 - k * t)
    x = M / AERO * np.log(np.cos(phi0 - k * t) / math.cos(phi0))
    e_v = np.max(np.abs(r["v"] - v)) / 30
    e_x = np.max(np.abs(r["x"] - x)) / abs(x[-1])
    print(f"coast-down: v(60 s) = {r['v'][-1]:.6f} m/s (closed form {v[-1]:.6f}), "
          f"x = {r['x'][-1]:.3f} m ({x[-1]:.3f}); errors {e_v:.1e}, {e_x:.1e}")
    assert e_v < 1e-5 and e_x < 1e-5


def test_vehicle_longitudinal_force_on_a_grade(tmp_path):
    F, th = 1500.0, 0.03
    r = run(tmp_path, f"""
.include "vehicles.cir"
.include "mechanics.cir"
F1 body force_source F={F}
VEH body vehicle_longitudinal v0=5 grade={th}
.output v = VEH.v
.output Fg = VEH.Fg
""", step=0.05, stop=120)
    t = r["time"]

    def rhs(t, y):
        v = y[0]
        return [(F - AERO * v * abs(v) - CRR * M * G * math.cos(th) * math.tanh(v / 0.1)
                 - M * G * math.sin(th)) / M]

    ref = solve_ivp(rhs, (0, 120), [5.0], method="Radau", rtol=1e-11, atol=1e-11, t_eval=t)
    v_inf = math.sqrt((F - CRR * M * G * math.cos(th) - M * G * math.sin(th)) / AERO)
    err = np.max(np.abs(r["v"] - ref.y[0])) / np.max(ref.y[0])
    print(f"grade: v(120 s) = {r['v'][-1]:.5f} m/s (solve_ivp {ref.y[0][-1]:.5f}), steady "
          f"{v_inf:.5f}; error {err:.1e}")
    assert err < 1e-6
    assert r["v"][-1] < v_inf and np.all(np.diff(r["v"]) > 0)
    assert np.allclose(r["Fg"], M * G * math.sin(th))
