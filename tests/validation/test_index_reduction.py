"""Issue 14: structural index reduction, shown on the ordinary connections it must accept.

Each tied net (two states joined by an algebraic relation) is run beside its hand-reduced
equivalent, which runs without any reduction, and both against an analytic answer.  The number
of states after the reduction, ``build_system(net).layout.is_state.sum()``, is held to the hand-reduced
net's count.

Tolerances, and why:

- "rounding": the tied net and its hand-reduced net are the same equations once reduced, and so
  are two backends on one net: 1e-9 of the column's peak (1e-12 absolute for a column that is
  zero).  Every net runs on "numpy" and on "numba", each column of the two within that (and the
  same warnings).  The wheel nets are nonlinear: they run with Newton tolerances of 1e-12, so
  that Newton's stopping error stays below that too.
- "trapezoidal recursion": on a linear first-order step response, y' = (Y - y)/τ, the trapezoidal
  rule gives exactly y_n = Y·(1 - r^n), r = (1 - h/2τ)/(1 + h/2τ) (constant forcing): that
  closed form is held to rounding (1e-9 of the peak).  It differs from the continuous
  Y·(1 - exp(-t/τ)) by at most Y·h²/(12·τ²·e) to leading order (h/τ ≤ 2e-3 here, so the
  next order is below 1e-3 of that bound): the continuous solution is held to 1.01 times that.
- "trapezoidal derivative": the derivative of a state imposed as v = VA·sin(ωt) and carried by
  the trapezoidal rule, v'_(n+1) = (2/h)(v_(n+1) - v_n) - v'_n from the exact v'_0 = ω·VA, is
  ω·VA·(ρ·cos(ωt_n) + (1 - ρ)·(-1)^n) with ρ = tan(ωh/2)/(ωh/2): within 2(ρ - 1) ≈ (ωh)²/6 of
  the peak ω·VA (1.6e-6 at ωh = π·1e-3).  A reduction that differentiates the source
  symbolically gives ω·VA·cos(ωt) to rounding, inside the same bound.
- Constant accelerations (gears, inertia chains) are integrated exactly by the trapezoidal rule:
  rounding, 1e-9 of the peak.

The gear (netlists/lib/mechanics.cir), a the input, b the output:
    a.w = N·b.w,    b.tau = -N·a.tau·k,    k = eta if a.tau·a.w >= 0 else 1/eta,
torques positive into the element at its flange, and each node's torques sum to zero.

- Forward: a torque T on the input node with Ja; Jb on the output node.  Input node:
  -T + Ja·wa' + a.tau = 0, so a.tau = T - Ja·wa'.  Output node: Jb·wb' + b.tau = 0, wb' = wa'/N:
  -Jb·wa'/N = -N·k·(T - Ja·wa'), so wa'·(k·Ja + Jb/N²) = k·T and
      wa' = T/(Ja + Jb/(k·N²)).
  With T > 0 from rest, a.tau = T·(Jb/(k·N²))/(Ja + Jb/(k·N²)) > 0 and wa >= 0: power flows
  a -> b, k = eta:  wa' = T/(Ja + Jb/(eta·N²)).  Hand-reduced: the same gear with one inertia
  Jb + eta·N²·Ja on its output (then a.tau = T, k = eta, wb' = eta·N·T/(Jb + eta·N²·Ja)).
- Backward: a torque Tb on the output node; the input node carries Ja only.  Input node:
  Ja·wa' + a.tau = 0.  Output node: -Tb + Jb·wa'/N + b.tau = 0 with b.tau = N·k·Ja·wa':
  Tb - Jb·wa'/N = N·k·Ja·wa', so wa' = N·Tb/(Jb + k·N²·Ja).  With Tb > 0 and wa > 0,
  a.tau·a.w = -Ja·wa'·wa < 0: power flows b -> a, k = 1/eta:
      wa' = N·Tb/(Jb + N²·Ja/eta)
  (the input inertia looks 1/eta heavier from the output).  The run starts spinning (wa0 = N·wb0
  > 0, consistent), so that the branch is 1/eta from t = 0: at wa = 0 the relation's test
  a.tau·a.w >= 0 would pick eta for the first derivative.  Hand-reduced: one inertia
  Jb + N²·Ja/eta driven by Tb.
- Chain: T on n0, gear G1 (N1, eta1) to n1 with J1, gear G2 (N2, eta2) to n2 with J2, power
  forwards through both: by the forward case applied to G2 (no torque source on n1, but the
  torque N1·eta1·T that G1 applies), w1' = N1·eta1·T/(J1 + J2/(eta2·N2²)), w2 = w1/N2.

Initial values of tied states: the declared values are projected onto the constraints in the
metric of the derivative weights (C for capacitors, L for inductors, J for inertias), with a
warning in ``result.meta["warnings"]`` naming both states; equal values give no warning.
    parallel capacitors: v = (C1·v1 + C2·v2)/(C1 + C2)        (charge)
    series inductors:    i = (L1·i1 + L2·i2)/(L1 + L2)        (flux)
    inertias, one shaft: w = (J1·w1 + J2·w2)/(J1 + J2)        (angular momentum)
    gear, wa = N·wb:     wb = (N·Ja·wa0 + Jb·wb0)/(N²·Ja + Jb) (angular momentum through the ratio)
After t = 0 each run is its hand-reduced net started from the projected value (rounding).
"""

import math

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import build_system, run_options, simulate

ROUND = 1e-9  # same equations, rounding only (of the peak)
FLOOR = 1e-12  # absolute floor for a column that is zero
TIGHT = {"rtol": 1e-12, "atol": 1e-12}  # Newton tolerances for the nonlinear (wheel) nets

ELEC = '.include "electrical.cir"\n'
ROT = '.include "rotational.cir"\n.include "mechanics.cir"\n'

SPEED_SINE = """
.component speed_sine (flange : rotational)
* Imposed speed W0 + WA·sin(2π·f·t).
  .param W0 = 0 [rad/s] "offset"
  .param WA = 1 [rad/s] "amplitude"
  .param f = 1 [Hz] "frequency"
  flange.w = W0 + WA*sin(2*pi*f*time)
.ends
"""

VELOCITY_SINE = """
.component velocity_sine (port : translational)
* Imposed velocity V0 + VA·sin(2π·f·t).
  .param V0 = 0 [m/s] "offset"
  .param VA = 1 [m/s] "amplitude"
  .param f = 1 [Hz] "frequency"
  port.v = V0 + VA*sin(2*pi*f*time)
.ends
"""


def compile_text(tmp_path, name, text):
    p = tmp_path / f"{name}.cir"
    p.write_text(text, encoding="utf-8")
    return compile_file(p).net


def run(net, backend="numpy", **opts):
    return simulate(net, options=run_options(net, backend=backend, **opts))


def nstates(net):
    return int(build_system(net, backend="numpy").layout.is_state.sum())


def peak(x):
    return float(np.max(np.abs(x)))


def maxdiff(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))))


def assert_close(a, b, what, tol=ROUND):
    """|a - b| within tol of b's peak (FLOOR absolute for a zero column); prints the error."""
    err, ref = maxdiff(a, b), peak(b)
    print(f"{what}: max error {err:.3e} ({err / ref if ref else 0:.2e} of the peak {ref:.4g})")
    assert err <= tol * ref + FLOOR, f"{what}: {err:.3e} > {tol:.1e} of {ref:.4g}"


def assert_same_runs(a, b, what):
    """Every column of two runs within 1e-9 of its peak (same equations, rounding only)."""
    assert a.names == b.names and len(a["time"]) == len(b["time"])
    for k in a.names:
        assert_close(a[k], b[k], f"{what}, {k}")


def run_both(net, **opts):
    """The numpy run, after checking that the numba run gives it within 1e-9 of each peak."""
    a = run(net, "numpy", **opts)
    b = run(net, "numba", **opts)
    assert_same_runs(b, a, "numba against numpy")
    assert a.meta.get("warnings", []) == b.meta.get("warnings", [])
    return a


def step_response(Y, h, tau, n):
    """The trapezoidal rule's exact y_n = Y·(1 - r^n) on y' = (Y - y)/τ from y_0 = 0."""
    r = (1 - h / (2 * tau)) / (1 + h / (2 * tau))
    return Y * (1 - r ** np.arange(n))


def assert_step_response(y, Y, h, tau, t, what):
    """Against the trapezoidal recursion (rounding) and the continuous solution (its bound)."""
    assert_close(y, step_response(Y, h, tau, len(t)), f"{what}, trapezoidal recursion")
    bound = abs(Y) * h * h / (12 * tau * tau * math.e)
    err = maxdiff(y, Y * (1 - np.exp(-t / tau)))
    print(f"{what}: against the continuous solution {err:.3e} (trapezoidal bound {bound:.3e})")
    assert err <= 1.01 * bound


def sine_derivative_bound(w, h):
    """2(ρ - 1), ρ = tan(ωh/2)/(ωh/2): the trapezoidal derivative's error, of its peak."""
    x = w * h / 2
    return 2 * (math.tan(x) / x - 1)


# ---------------------------------------------------------------------------------------------
# electrical

def test_parallel_capacitors_equal_one_of_the_sum(tmp_path):
    """A 10 V step through 100 Ω into 470 µF beside 10 µF: one capacitor of 480 µF; each
    capacitor takes C_k/(C1 + C2) of the current (rounding)."""
    V, R, C1, C2, h = 10.0, 100.0, 470e-6, 10e-6, 1e-4
    tau = R * (C1 + C2)
    head = ELEC + f"V1 in gnd vstep V0=0 V1={V}\nR1 in a resistor R={R}\nG0 gnd ground\n"
    hand = compile_text(tmp_path, "hand", head + f"""C1 a gnd capacitor C={C1 + C2}
.output v = a.v
.output i = C1.p.i
""")
    tied = compile_text(tmp_path, "tied", head + f"""C1 a gnd capacitor C={C1}
C2 a gnd capacitor C={C2}
.output v = a.v
.output i = R1.p.i
.output i1 = C1.p.i
.output i2 = C2.p.i
""")
    opts = {"step": h, "stop": 0.2}
    rh = run_both(hand, **opts)
    t = rh["time"]
    assert_step_response(rh["v"], V, h, tau, t, "one capacitor, v")
    assert_close(rh["i"], (V - step_response(V, h, tau, len(t))) / R, "one capacitor, i")
    rt = run_both(tied, **opts)
    assert_close(rt["v"], rh["v"], "parallel capacitors against one, v")
    assert_close(rt["i"], rh["i"], "parallel capacitors against one, i")
    assert_close(rt["i1"], C1 / (C1 + C2) * rh["i"], "C1's current, C1/(C1 + C2) of the total")
    assert_close(rt["i2"], C2 / (C1 + C2) * rh["i"], "C2's current, C2/(C1 + C2) of the total")
    assert nstates(hand) == 1
    assert nstates(tied) == nstates(hand)


def test_series_inductors_equal_one_of_the_sum(tmp_path):
    """A 10 V step on 1 Ω and 20 mH in series with 30 mH: one inductor of 50 mH; the voltage
    across each is L_k/(L1 + L2) of the total (rounding)."""
    V, R, L1, L2, h = 10.0, 1.0, 20e-3, 30e-3, 1e-4
    tau = (L1 + L2) / R
    head = ELEC + f"V1 in gnd vstep V0=0 V1={V}\nR1 in a resistor R={R}\nG0 gnd ground\n"
    hand = compile_text(tmp_path, "hand", head + f"""L1 a gnd inductor L={L1 + L2}
.output i = L1.i
.output va = a.v
""")
    tied = compile_text(tmp_path, "tied", head + f"""L1 a b inductor L={L1}
L2 b gnd inductor L={L2}
.output i = L1.i
.output i2 = L2.i
.output va = a.v
.output vb = b.v
""")
    opts = {"step": h, "stop": 0.2}
    rh = run_both(hand, **opts)
    t = rh["time"]
    assert_step_response(rh["i"], V / R, h, tau, t, "one inductor, i")
    rt = run_both(tied, **opts)
    assert_close(rt["i"], rh["i"], "series inductors against one, i")
    assert_close(rt["i2"], rh["i"], "series inductors, L2's current")
    assert_close(rt["va"], rh["va"], "series inductors against one, voltage across both")
    assert_close(rt["va"] - rt["vb"], L1 / (L1 + L2) * rh["va"], "L1's voltage, L1/(L1 + L2)")
    assert_close(rt["vb"], L2 / (L1 + L2) * rh["va"], "L2's voltage, L2/(L1 + L2)")
    assert nstates(hand) == 1
    assert nstates(tied) == nstates(hand)


def test_capacitor_across_a_sine_source(tmp_path):
    """10 µF across 100 V, 50 Hz: i = C·VA·ω·cos(ωt), within the trapezoidal derivative's error
    (h = 10 µs, ωh = π·1e-3: 1.6e-6 of the peak); no state is left."""
    C, VA, f, h = 10e-6, 100.0, 50.0, 1e-5
    w = 2 * math.pi * f
    net = compile_text(tmp_path, "tied", ELEC + f"""V1 a gnd vsine VA={VA} f={f}
C1 a gnd capacitor C={C}
G0 gnd ground
.output i = C1.p.i
.output isrc = V1.p.i
.output v = C1.v
""")
    r = run_both(net, step=h, stop=0.04)
    t = r["time"]
    assert_close(r["v"], VA * np.sin(w * t), "the capacitor's voltage")
    assert_close(r["i"], C * VA * w * np.cos(w * t), "the capacitor's current, C·dv/dt",
                 tol=1.0001 * sine_derivative_bound(w, h) + ROUND)
    assert_close(r["isrc"], -r["i"], "the source's current")
    assert nstates(net) == 0


# ---------------------------------------------------------------------------------------------
# rotational and translational

def test_two_inertias_on_one_shaft(tmp_path):
    """T = 10 N·m on 0.5 and 1.5 kg·m² with a 0.2 N·m·s damper: one inertia of 2 kg·m²; the
    torque on each is J_k/(J1 + J2)·(T - B·w) (rounding)."""
    T, B, J1, J2, h = 10.0, 0.2, 0.5, 1.5, 1e-3
    tau = (J1 + J2) / B
    head = ROT + f"T1 s torque_source T={T}\nD1 s damper B={B}\n"
    hand = compile_text(tmp_path, "hand", head + f"J1 s inertia J={J1 + J2}\n.output w = s.w\n")
    tied = compile_text(tmp_path, "tied", head + f"""J1 s inertia J={J1}
J2 s inertia J={J2}
.output w = s.w
.output w2 = J2.w
.output tau1 = J1.flange.tau
.output tau2 = J2.flange.tau
""")
    opts = {"step": h, "stop": 1.0}
    rh = run_both(hand, **opts)
    assert_step_response(rh["w"], T / B, h, tau, rh["time"], "one inertia, w")
    rt = run_both(tied, **opts)
    assert_close(rt["w"], rh["w"], "two inertias against one, w")
    assert_close(rt["w2"], rh["w"], "two inertias, J2's speed")
    assert_close(rt["tau1"], J1 / (J1 + J2) * (T - B * rh["w"]), "torque on J1")
    assert_close(rt["tau2"], J2 / (J1 + J2) * (T - B * rh["w"]), "torque on J2")
    assert nstates(tied) == nstates(hand) == 1


GEAR = {"N": 5.0, "eta": 0.8, "Ja": 0.2, "Jb": 3.0}


def test_gear_with_inertias_power_forwards(tmp_path):
    """T = 4 N·m on the input: wa' = T/(Ja + Jb/(eta·N²)) (module docstring), from rest."""
    N, eta, Ja, Jb = GEAR.values()
    T, h = 4.0, 1e-3
    acc = T / (Ja + Jb / (eta * N * N))
    head = ROT + f"T1 a torque_source T={T}\nG1 a b gear N={N} eta={eta}\n"
    hand = compile_text(tmp_path, "hand", head + f"""J1 b inertia J={Jb + eta * N * N * Ja}
.output wa = a.w
.output wb = b.w
""")
    tied = compile_text(tmp_path, "tied", head + f"""JA a inertia J={Ja}
JB b inertia J={Jb}
.output wa = a.w
.output wb = b.w
.output tau_a = JA.flange.tau
.output tau_b = JB.flange.tau
""")
    opts = {"step": h, "stop": 0.5}
    rh = run_both(hand, **opts)
    t = rh["time"]
    assert_close(rh["wa"], acc * t, "hand-reduced gear, wa = wa'·t")
    rt = run_both(tied, **opts)
    assert_close(rt["wa"], acc * t, "gear with Ja and Jb, forwards, wa = wa'·t")
    assert_close(rt["wb"], acc * t / N, "gear with Ja and Jb, forwards, wb = wa/N")
    assert_close(np.diff(rt["wa"]) / h, np.full(len(t) - 1, acc), "forwards, wa'")
    assert_close(rt["tau_a"], np.full(len(t), Ja * acc), "torque on Ja, Ja·wa'")
    assert_close(rt["tau_b"], np.full(len(t), Jb * acc / N), "torque on Jb, Jb·wa'/N")
    assert nstates(tied) == nstates(hand) == 1


def test_gear_with_inertias_power_backwards(tmp_path):
    """Tb = 6 N·m on the output drives the input through the gear: wa' = N·Tb/(Jb + N²·Ja/eta)
    (module docstring), starting at wb0 = 2 rad/s, wa0 = N·wb0 (the 1/eta branch from t = 0)."""
    N, eta, Ja, Jb = GEAR.values()
    Tb, wb0, h = 6.0, 2.0, 1e-3
    acc = N * Tb / (Jb + N * N * Ja / eta)
    assert abs(acc / (N * Tb / (Jb + N * N * Ja * eta)) - 1) > 0.1  # the branches differ
    hand = compile_text(tmp_path, "hand", ROT + f"""T1 b torque_source T={Tb}
J1 b inertia J={Jb + N * N * Ja / eta} w0={wb0}
.output wb = b.w
""")
    tied = compile_text(tmp_path, "tied", ROT + f"""T1 b torque_source T={Tb}
G1 a b gear N={N} eta={eta}
JA a inertia J={Ja} w0={N * wb0}
JB b inertia J={Jb} w0={wb0}
.output wa = a.w
.output wb = b.w
""")
    opts = {"step": h, "stop": 0.5}
    rh = run_both(hand, **opts)
    t = rh["time"]
    assert_close(rh["wb"], wb0 + acc / N * t, "hand-reduced, wb")
    rt = run_both(tied, **opts)
    assert not rt.meta.get("warnings")  # consistent initial speeds
    assert_close(rt["wa"], N * wb0 + acc * t, "gear with Ja and Jb, backwards, wa")
    assert_close(rt["wb"], rh["wb"], "gear with Ja and Jb, backwards, wb against hand-reduced")
    assert_close(np.diff(rt["wa"]) / h, np.full(len(t) - 1, acc), "backwards, wa'")
    assert nstates(tied) == nstates(hand) == 1


def test_inertia_on_a_constant_speed_source(tmp_path):
    """An inertia held at 100 rad/s takes no torque (rounding); no state is left."""
    net = compile_text(tmp_path, "tied", ROT + """W1 s speed_source W=100
J1 s inertia J=2 w0=100
.output w = J1.w
.output tau = J1.flange.tau
.output tau_src = W1.flange.tau
""")
    r = run_both(net, step=1e-3, stop=0.1)
    assert_close(r["w"], np.full(len(r["time"]), 100.0), "held speed")
    assert peak(r["tau"]) <= FLOOR and peak(r["tau_src"]) <= FLOOR
    assert not r.meta.get("warnings")
    assert nstates(net) == 0


def test_inertia_on_a_sine_speed_source(tmp_path):
    """w = 100 + 10·sin(2π·5·t) imposed on 2 kg·m²: it takes J·w' = J·WA·ω·cos(ωt), within the
    trapezoidal derivative's error (h = 0.1 ms, ωh = π·1e-3: 1.6e-6 of the peak)."""
    J, W0, WA, f, h = 2.0, 100.0, 10.0, 5.0, 1e-4
    w = 2 * math.pi * f
    net = compile_text(tmp_path, "tied", ROT + SPEED_SINE + f"""W1 s speed_sine W0={W0} WA={WA} f={f}
J1 s inertia J={J} w0={W0}
.output w = J1.w
.output tau = J1.flange.tau
.output tau_src = W1.flange.tau
""")
    r = run_both(net, step=h, stop=0.4)
    t = r["time"]
    assert_close(r["w"], W0 + WA * np.sin(w * t), "imposed speed")
    assert_close(r["tau"], J * WA * w * np.cos(w * t), "torque taken by the inertia, J·w'",
                 tol=1.0001 * sine_derivative_bound(w, h) + ROUND)
    assert_close(r["tau_src"], -r["tau"], "torque on the source")
    assert nstates(net) == 0


def test_mass_held_by_a_velocity_source(tmp_path):
    """20 kg held at 7.5 m/s against a 100 N push: it takes no force, the source takes 100 N
    (rounding); held at 7.5 + 0.5·sin(2π·2·t), it takes M·VA·ω·cos(ωt) (trapezoidal derivative,
    h = 0.25 ms, ωh = π·1e-3: 1.6e-6 of the peak).  No state left, as in the hand-reduced net
    (the source and the push alone)."""
    M, V0, VA, f, F, h = 20.0, 7.5, 0.5, 2.0, 100.0, 2.5e-4
    w = 2 * math.pi * f
    hand = compile_text(tmp_path, "hand", ROT + f"""VS p velocity_source V={V0}
F1 p force_source F={F}
.output f_src = VS.port.f
""")
    held = compile_text(tmp_path, "held", ROT + f"""VS p velocity_source V={V0}
F1 p force_source F={F}
M1 p mass M={M} v0={V0}
.output v = M1.v
.output f_mass = M1.port.f
.output f_src = VS.port.f
""")
    sine = compile_text(tmp_path, "sine", ROT + VELOCITY_SINE + f"""VS p velocity_sine V0={V0} VA={VA} f={f}
F1 p force_source F={F}
M1 p mass M={M} v0={V0}
.output v = M1.v
.output f_mass = M1.port.f
.output f_src = VS.port.f
""")
    opts = {"step": h, "stop": 0.5}
    rh = run_both(hand, **opts)
    n = len(rh["time"])
    assert_close(rh["f_src"], np.full(n, F), "hand-reduced, force on the source")
    r = run_both(held, **opts)
    assert_close(r["v"], np.full(n, V0), "mass held at V, v")
    assert peak(r["f_mass"]) <= FLOOR
    assert_close(r["f_src"], rh["f_src"], "mass held at V, force on the source")
    assert nstates(held) == nstates(hand) == 0
    r = run_both(sine, **opts)
    t = r["time"]
    assert_close(r["v"], V0 + VA * np.sin(w * t), "mass on a sine velocity, v")
    assert_close(r["f_mass"], M * VA * w * np.cos(w * t), "force on the mass, M·v'",
                 tol=1.0001 * sine_derivative_bound(w, h) + ROUND)
    assert_close(r["f_src"], F - r["f_mass"], "force on the sine source, F - M·v'")
    assert nstates(sine) == 0


WHEELS = """T1 s torque_source T=400
W1 s r1 wheel J=1.0 Fz=3000
W2 s r2 wheel J=0.5 Fz=1500
"""
ONE_WHEEL = """T1 s torque_source T=400
W1 s r1 wheel J=1.5 Fz=4500
"""


def test_two_wheels_on_one_shaft_one_body(tmp_path):
    """A rigid axle: two wheels (1 and 0.5 kg·m², 3000 and 1500 N) on one shaft, one 500 kg
    mass, 400 N·m: one wheel of 1.5 kg·m² and 4500 N (the slip is the same, Ft is linear in Fz)
    (rounding, Newton at 1e-12); states: the axle's speed and the mass's."""
    inc = '.include "rotational.cir"\n.include "mechanics.cir"\n.include "vehicles.cir"\n'
    out = ".output w = s.w\n.output v = M1.v\n.output Ft = M1.port.f\n"
    hand = compile_text(tmp_path, "hand", inc + ONE_WHEEL + "M1 r1 mass M=500\n" + out)
    tied = compile_text(tmp_path, "tied", inc + WHEELS.replace(" r2 ", " r1 ") + "M1 r1 mass M=500\n"
                        + out + ".output w2 = W2.w\n.output Ft1 = W1.Ft\n.output Ft2 = W2.Ft\n")
    opts = {"step": 1e-3, "stop": 1.0, **TIGHT}
    rh = run_both(hand, **opts)
    assert rh["v"][-1] > 1.0 and rh["w"][-1] > rh["v"][-1] / 0.294  # it moves, with slip > 0
    rt = run_both(tied, **opts)
    for k in ("w", "v", "Ft"):
        assert_close(rt[k], rh[k], f"two wheels on one axle against one, {k}")
    assert_close(rt["w2"], rh["w"], "two wheels on one axle, W2's speed")
    assert_close(rt["Ft1"], 3000 / 4500 * rh["Ft"], "W1's force, Fz1/(Fz1 + Fz2) of the total")
    assert_close(rt["Ft2"], 1500 / 4500 * rh["Ft"], "W2's force, Fz2/(Fz1 + Fz2) of the total")
    assert nstates(tied) == nstates(hand) == 2


def test_two_wheels_on_one_shaft_own_bodies(tmp_path):
    """The same axle, each wheel on its own mass, 300 and 150 kg (in the ratio of the loads, so
    that both move alike): the hand-reduced net is one wheel on 450 kg (rounding, Newton at
    1e-12); states: the axle's speed and the two masses' (not tied), one more than by hand."""
    inc = '.include "rotational.cir"\n.include "mechanics.cir"\n.include "vehicles.cir"\n'
    hand = compile_text(tmp_path, "hand", inc + ONE_WHEEL + """M1 r1 mass M=450
.output w = s.w
.output v = M1.v
""")
    tied = compile_text(tmp_path, "tied", inc + WHEELS + """M1 r1 mass M=300
M2 r2 mass M=150
.output w = s.w
.output v = M1.v
.output v2 = M2.v
""")
    opts = {"step": 1e-3, "stop": 1.0, **TIGHT}
    rh = run_both(hand, **opts)
    rt = run_both(tied, **opts)
    for k in ("w", "v"):
        assert_close(rt[k], rh[k], f"two wheels on one axle, own bodies, against one, {k}")
    assert_close(rt["v2"], rh["v"], "two wheels on one axle, the second body")
    assert nstates(hand) == 2
    assert nstates(tied) == nstates(hand) + 1


def test_gear_inertia_gear_inertia_chain(tmp_path):
    """T = 20 N·m through G1 (N1 = 4, 0.95) to J1 = 0.3, then G2 (N2 = 3, 0.9) to J2 = 2:
    w1' = N1·eta1·T/(J1 + J2/(eta2·N2²)) (module docstring), from rest (rounding); the
    hand-reduced net is G1 with one inertia J1 + J2/(eta2·N2²); one state in each."""
    T, N1, e1, J1, N2, e2, J2, h = 20.0, 4.0, 0.95, 0.3, 3.0, 0.9, 2.0, 1e-3
    acc = N1 * e1 * T / (J1 + J2 / (e2 * N2 * N2))
    head = ROT + f"T1 n0 torque_source T={T}\nG1 n0 n1 gear N={N1} eta={e1}\n"
    hand = compile_text(tmp_path, "hand", head + f"J1 n1 inertia J={J1 + J2 / (e2 * N2 * N2)}\n"
                        ".output w1 = n1.w\n")
    tied = compile_text(tmp_path, "tied", head + f"""J1 n1 inertia J={J1}
G2 n1 n2 gear N={N2} eta={e2}
J2 n2 inertia J={J2}
.output w0 = n0.w
.output w1 = n1.w
.output w2 = n2.w
.output tau2 = J2.flange.tau
""")
    opts = {"step": h, "stop": 0.5}
    rh = run_both(hand, **opts)
    t = rh["time"]
    assert_close(rh["w1"], acc * t, "hand-reduced chain, w1")
    rt = run_both(tied, **opts)
    assert_close(rt["w1"], rh["w1"], "chain against hand-reduced, w1")
    assert_close(rt["w0"], N1 * acc * t, "chain, input speed N1·w1")
    assert_close(rt["w2"], acc * t / N2, "chain, output speed w1/N2")
    assert_close(rt["tau2"], np.full(len(t), J2 * acc / N2), "torque on J2, J2·w1'/N2")
    assert nstates(tied) == nstates(hand) == 1


# ---------------------------------------------------------------------------------------------
# initial values of tied states

def test_parallel_capacitors_initial_charge_redistribution(tmp_path):
    """C1 = 1 mF at 0 V beside C2 = 3 mF at 5 V, discharged by 10 Ω: at t = 0 they share
    (1m·0 + 3m·5)/4m = 3.75 V, a warning names C1.v and C2.v, and the run is one 4 mF capacitor
    from 3.75 V (rounding), and the warning gives the lines of C1 and C2; both at 5 V: no
    warning, 5 V."""
    def tied(v1, v2):
        return compile_text(tmp_path, f"tied{v1}_{v2}", ELEC + f"""R1 a gnd resistor R=10
C1 a gnd capacitor C=1m v0={v1}
C2 a gnd capacitor C=3m v0={v2}
G0 gnd ground
.output v1 = C1.v
.output v2 = C2.v
""")
    hand = compile_text(tmp_path, "hand", ELEC + """R1 a gnd resistor R=10
C1 a gnd capacitor C=4m v0=3.75
G0 gnd ground
.output v = C1.v
""")
    opts = {"step": 1e-4, "stop": 0.1}
    rh = run_both(hand, **opts)
    r = run_both(tied(0, 5), **opts)
    assert r["v1"][0] == pytest.approx(3.75, rel=ROUND)
    assert r["v2"][0] == pytest.approx(3.75, rel=ROUND)
    assert_close(r["v1"], rh["v"], "redistributed capacitors against one from 3.75 V")
    assert_close(r["v2"], rh["v"], "redistributed capacitors, C2")
    warns = [str(w) for w in r.meta.get("warnings", [])]
    print("warnings:", warns)
    assert any("C1.v" in w and "C2.v" in w for w in warns)
    # and the lines that declared them (issue 14): C1 and C2 are lines 3 and 4 of the tied net
    assert any("tied0_5.cir:3" in w and "tied0_5.cir:4" in w for w in warns)
    r = run_both(tied(5, 5), **opts)
    assert not r.meta.get("warnings")
    assert r["v1"][0] == r["v2"][0] == 5.0


PROJECTIONS = {
    # tied net, its hand-reduced net from the projected value, the two states, (output, value at 0)
    "series inductors, flux": (
        ELEC + """V1 in gnd vsource V=10
R1 in a resistor R=1
L1 a b inductor L=20m i0=0
L2 b gnd inductor L=30m i0=2
G0 gnd ground
.output x = L1.i
""",
        ELEC + """V1 in gnd vsource V=10
R1 in a resistor R=1
L1 a gnd inductor L=50m i0=1.2
G0 gnd ground
.output x = L1.i
""", ("L1.i", "L2.i"), 20e-3 * 0 / 50e-3 + 30e-3 * 2 / 50e-3),
    "inertias on one shaft, angular momentum": (
        ROT + """D1 s damper B=0.2
J1 s inertia J=0.5 w0=10
J2 s inertia J=1.5 w0=0
.output x = s.w
""",
        ROT + """D1 s damper B=0.2
J1 s inertia J=2 w0=2.5
.output x = s.w
""", ("J1.w", "J2.w"), (0.5 * 10 + 1.5 * 0) / 2.0),
    "inertias across a gear, angular momentum through the ratio": (
        ROT + """D1 b damper B=0.5
G1 a b gear N=5 eta=1
JA a inertia J=0.2 w0=0
JB b inertia J=3 w0=10
.output x = b.w
""",
        ROT + """D1 b damper B=0.5
JB b inertia J=8 w0=3.75
.output x = b.w
""", ("JA.w", "JB.w"), (5 * 0.2 * 0 + 3 * 10) / (25 * 0.2 + 3)),
}


@pytest.mark.parametrize("case", list(PROJECTIONS))
def test_tied_initial_values_projected(tmp_path, case):
    """The projection rule (module docstring) on series inductors (20 mH at 0 A, 30 mH at 2 A:
    1.2 A), inertias on a shaft (0.5 at 10, 1.5 at 0: 2.5 rad/s) and across an ideal gear
    (N = 5, Ja = 0.2 at 0, Jb = 3 at 10: wb = 3.75 rad/s; hand-reduced Jb + N²·Ja = 8): the value
    at t = 0, a warning naming both states, then the hand-reduced run (rounding)."""
    tied_text, hand_text, states, x0 = PROJECTIONS[case]
    tied = compile_text(tmp_path, "tied", tied_text)
    hand = compile_text(tmp_path, "hand", hand_text)
    opts = {"step": 1e-3, "stop": 0.2}
    rh = run_both(hand, **opts)
    assert rh["x"][0] == pytest.approx(x0, rel=ROUND)
    r = run_both(tied, **opts)
    assert r["x"][0] == pytest.approx(x0, rel=ROUND)
    assert_close(r["x"], rh["x"], f"{case}: against the hand-reduced net")
    warns = [str(w) for w in r.meta.get("warnings", [])]
    print("warnings:", warns)
    assert any(states[0] in w and states[1] in w for w in warns)
