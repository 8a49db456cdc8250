"""The DC sources of netlists/lib/supplies.cir: battery, battery_rint, ultracapacitor, fuel_cell.

- battery: on a resistor R, the current is E/R and the power E²/R (1e-12);
- battery_rint: a constant-current discharge, soc(t) = soc0 - I·t/(3600·Q) and
  v = ns·OCV(soc) - R0·I with the OCV table interpolated by numpy (1e-9), and a discharge into a
  resistor against solve_ivp (1e-6 of the peak);
- ultracapacitor: discharge into a resistor R from v0, vc = v0·exp(-t/τ) with
  1/τ = (1/(R + Rs) + 1/Rleak)/C, terminal v = vc·R/(R + Rs) (1e-6 of v0);
- fuel_cell: the operating point on a resistor load, found independently with scipy's brentq
  on N·v_cell(I) = R·I (1e-9), for loads from 0.2 ohm to 50 kohm (down to twice the exchange
  current, where Tafel's law clamped at i0 had its corner); the curve is smooth and falls from
  the open-circuit voltage; a bus above the open-circuit voltage pushes only the blocking current
  (v - Voc)/Roff back into the stack; a load dump behind an L-C filter (the stack's current falls
  to zero, as in `elevesc new --supply fuel_cell` when the car stops accelerating) runs, never
  reverses the current, and settles where the bleed resistor meets the curve.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate


def run(tmp_path, text, name="sys.cir", overrides=None, **opts):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    net = compile_file(p).net
    return simulate(net, overrides=overrides, options=run_options(net, **opts))


def test_battery_on_a_resistor(tmp_path):
    r = run(tmp_path, """
.include "supplies.cir"
.include "electrical.cir"
B1 p gnd battery E=540
R1 p gnd resistor R=2.7
G0 gnd ground
.output v = p.v
.output i = -B1.p.i
.output P = -B1.p.i*B1.E
""", step=1e-3, stop=2e-3)
    assert r["v"][-1] == pytest.approx(540, rel=1e-12)
    assert r["i"][-1] == pytest.approx(200, rel=1e-12)
    assert r["P"][-1] == pytest.approx(540 ** 2 / 2.7, rel=1e-12)


OCV_X = [0.0, 0.1, 0.5, 0.9, 1.0]
OCV_Y = [3.0, 3.4, 3.65, 4.0, 4.2]
RINT = """
.include "supplies.cir"
.include "electrical.cir"
.table ocv (0, 3.0) (0.1, 3.4) (0.5, 3.65) (0.9, 4.0) (1, 4.2)
B1 p gnd battery_rint ocv=ocv ns=96 R0=0.08 Q=40 soc0=0.95
G0 gnd ground
.output soc = B1.soc
.output v = p.v
.output i = B1.I
"""


def test_battery_rint_constant_current_discharge(tmp_path):
    I, Q, soc0, ns, R0 = 80.0, 40.0, 0.95, 96, 0.08
    r = run(tmp_path, RINT + "L1 p gnd isource I=80\n", step=1.0, stop=900)
    t = r["time"]
    soc = soc0 - I * t / (3600 * Q)
    v = ns * np.interp(soc, OCV_X, OCV_Y) - R0 * I
    print(f"battery_rint: soc(900 s) = {r['soc'][-1]:.6f} ({soc[-1]:.6f}), "
          f"v = {r['v'][-1]:.4f} V ({v[-1]:.4f})")
    assert np.allclose(r["soc"], soc, rtol=1e-9, atol=1e-12)
    assert np.allclose(r["v"], v, rtol=1e-9)
    assert np.allclose(r["i"], I, rtol=1e-12)


def test_battery_rint_discharge_into_resistor(tmp_path):
    Q, soc0, ns, R0, R = 40.0, 0.95, 96, 0.08, 15.0
    r = run(tmp_path, RINT + "L1 p gnd resistor R=15\n", step=1.0, stop=3600)

    def rhs(t, y):
        i = ns * np.interp(y[0], OCV_X, OCV_Y) / (R0 + R)
        return [-i / (3600 * Q)]

    ref = solve_ivp(rhs, (0, 3600), [soc0], t_eval=r["time"], rtol=1e-11, atol=1e-12,
                    max_step=5.0)
    err = np.max(np.abs(r["soc"] - ref.y[0]))
    print(f"battery_rint on 15 ohm: soc(1 h) = {r['soc'][-1]:.6f} (solve_ivp {ref.y[0][-1]:.6f})")
    assert err < 1e-6
    assert np.allclose(r["v"], R * r["i"], rtol=1e-9)


def test_ultracapacitor_discharge(tmp_path):
    C, Rs, Rl, v0, R = 63.0, 18e-3, 1e3, 2.7, 0.1
    r = run(tmp_path, f"""
.include "supplies.cir"
.include "electrical.cir"
U1 p gnd ultracapacitor C={C} Rs={Rs} Rleak={Rl} v0={v0}
R1 p gnd resistor R={R}
G0 gnd ground
.output vc = U1.vc
.output v = p.v
""", step=0.01, stop=20)
    t = r["time"]
    tau = C / (1 / (R + Rs) + 1 / Rl)
    vc = v0 * np.exp(-t / tau)
    print(f"ultracapacitor: vc(20 s) = {r['vc'][-1]:.6f} V (analytic {vc[-1]:.6f}), tau {tau:.4f} s")
    assert np.max(np.abs(r["vc"] - vc)) < 1e-6 * v0
    assert np.max(np.abs(r["v"] - vc * R / (R + Rs))) < 1e-6 * v0


FC = dict(N=100, Acell=100, E0=1.031, A=0.03, i0=0.00004, r=0.245, m=2.11e-5, nm=8, ilim=1.5,
          Roff=1e6)


def fc_voltage(I, N=FC["N"], Acell=FC["Acell"]):
    """The stack's terminal voltage at the current I [A] out of it (supplies.cir, written again)."""
    i = max(I, 0) / Acell
    mt = FC["m"] * math.exp(FC["nm"] * min(i, FC["ilim"])) * (1 + FC["nm"] * max(i - FC["ilim"], 0))
    cell = FC["E0"] - FC["A"] * math.asinh(i / (2 * FC["i0"])) - FC["r"] * i - mt
    return N * cell - FC["Roff"] * min(I, 0)


@pytest.mark.parametrize("R", [0.2, 0.5, 2.0, 50.0, 5000.0, 50000.0])
def test_fuel_cell_operating_point_on_a_resistor(tmp_path, R):
    r = run(tmp_path, f"""
.include "supplies.cir"
.include "electrical.cir"
FC1 p gnd fuel_cell
R1 p gnd resistor R={R}
G0 gnd ground
.output v = p.v
.output i = FC1.I
""", step=1e-3, stop=1e-3)
    I = brentq(lambda I: fc_voltage(I) - R * I, 1e-9, 250.0, xtol=1e-14)
    print(f"fuel_cell on {R} ohm: I = {r['i'][-1]:.6f} A (brentq {I:.6f}), v = {r['v'][-1]:.5f} V")
    assert r["i"][-1] == pytest.approx(I, rel=1e-9)
    assert r["v"][-1] == pytest.approx(R * I, rel=1e-9)


def test_fuel_cell_blocks_reverse_current(tmp_path):
    voc = fc_voltage(0.0)
    r = run(tmp_path, f"""
.include "supplies.cir"
.include "electrical.cir"
FC1 p gnd fuel_cell
V1 p gnd vsource V={voc + 20}
G0 gnd ground
.output i = FC1.I
""", step=1e-3, stop=1e-3)
    assert r["i"][-1] == pytest.approx(-20 / FC["Roff"], rel=1e-9)


def test_fuel_cell_curve_is_smooth_and_falls_from_open_circuit():
    """The polarisation curve (the reference above, checked against the netlist by the tests
    around it) has no flat start and no corner: its slope at zero current is the Butler-Volmer
    N·A/(2·i0·Acell), and it is Tafel's law above a few i0."""
    N, Acell, A, i0 = FC["N"], FC["Acell"], FC["A"], FC["i0"]
    dI = 1e-7
    slope0 = (fc_voltage(dI) - fc_voltage(0.0)) / dI
    assert slope0 == pytest.approx(-N * A / (2 * i0 * Acell), rel=1e-3)
    I0 = i0 * Acell  # the current at the exchange current density, where the clamp had its corner
    left = (fc_voltage(I0) - fc_voltage(I0 - dI)) / dI
    right = (fc_voltage(I0 + dI) - fc_voltage(I0)) / dI
    assert left == pytest.approx(right, rel=1e-3)
    for k in (20, 100, 1000):
        i = k * i0
        tafel = FC["E0"] - A * math.log(i / i0) - FC["r"] * i - FC["m"] * math.exp(FC["nm"] * i)
        assert fc_voltage(i * Acell) == pytest.approx(N * tafel, abs=N * A * (i0 / i) ** 2)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_fuel_cell_load_dump_behind_a_filter(tmp_path, backend):
    """The stack of `elevesc new --supply fuel_cell` (400 cells of 300 cm^2 behind 1 mH and
    2 mF, a 10 kohm bleed resistor) carries 1.85 ohm, about 140 A, until the load opens at 0.2 s:
    the filter rings the stack's current down towards zero.  With Tafel's law clamped at i0
    (a flat start up to 12 mA, a corner there), Newton cycled between the forward branch, the
    blocking branch and the flat start, and the run stopped at t = 0.203 s (numpy: no
    convergence; the kernel: a NaN from the overflowed mass-transport exponential)."""
    N, Acell, Rb = 400, 300, 10e3
    r = run(tmp_path, f"""
.include "supplies.cir"
.include "electrical.cir"
.component load (p n : electrical)
  .param R = 1.85 [ohm]
  .param t0 = 0.2 [s]
  p.i = if(time < t0, (p.v - n.v)/R, 0)
  n.i = -p.i
.ends
FC fcp gnd fuel_cell N={N} Acell={Acell}
LF fcp bus inductor L=1m i0=0.12
CB bus gnd capacitor C=2m v0=385
RB bus gnd resistor R={Rb:g}
LD bus gnd load
G0 gnd ground
.output i = FC.I
.output v = bus.v
.tran step=1m stop=4 interval=1m
""", backend=backend)
    t, i, v = r["time"], r["i"], r["v"]
    before = t < 0.2
    Iload = brentq(lambda I: fc_voltage(I, N, Acell) - (1.85 * Rb / (1.85 + Rb)) * I, 1e-6, 500)
    assert i[before][-1] == pytest.approx(Iload, rel=1e-4), "settled on the load before the dump"
    assert i.min() > -1e-3, "the stack blocks: no reverse current beyond (v - Voc)/Roff"
    assert v.max() < fc_voltage(0.0, N, Acell), "the bus stays below the open-circuit voltage"
    Ib = brentq(lambda I: fc_voltage(I, N, Acell) - Rb * I, 1e-9, 1.0, xtol=1e-15)
    print(f"fuel_cell load dump ({backend}): min current {i.min():.4g} A, bus {v.max():.2f} V at "
          f"most, {v[-1]:.3f} V at 4 s (bleed point {Rb * Ib:.3f} V)")
    assert v[-1] == pytest.approx(Rb * Ib, abs=0.1), "settled where the bleed resistor meets the curve"
