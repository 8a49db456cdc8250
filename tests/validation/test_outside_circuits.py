"""Circuits written by an outside checker from the README, docs/language.md and ``elevesc lib``
alone, of kinds a power-electronics or EV engineer tries first, against ngspice
(tests/validation/ngspice.py: trapezoidal, reltol 1e-6, a maximum step well below ours, UIC) or
an analytic solution. Each tolerance is stated beside the value measured (with the kernel, the
command's default when they were measured); the tests run the command's default now, auto,
which steps the nets without events in the native loop, within the same tolerances. The strict
xfails are problems found and not fixed here (see their reasons).

| circuit | reference | measured (tolerance) |
| --- | --- | --- |
| half-wave, exponential diode, RC, 10 us | ngspice, B diode | vk 1.4e-5 (1e-4), i 2.9e-4 (1e-3) |
| the same at 100 us | the same | error ratio 89 (> 30: second order) |
| bridge of exponential diodes, 10 us | ngspice, B diodes | vo 7.4e-6 (5e-5) |
| Greinacher doubler, bounded exponentials | ngspice, D model | vb 2.7e-4, vo 3.5e-4 (1e-3) |
| synchronous buck, 23.7 kHz on 1 us steps | ngspice, SW, 10 ns | vo 3.0e-5, il 4.6e-5 (2e-4) |
| boost, library diode, damp_steps 2 | ngspice, SW, steep D | vo 1.1e-3, il 1.9e-3 (5e-3) |
| LC tanks coupled through a capacitor loop | the discrete solution | 1.3e-12 (1e-9), E 2.2e-13 (1e-10) |
| twin-T notch and Wien network, .ac | ngspice .ac | 8e-12 dB, 2.7e-12 deg (1e-6) |
| stacked sources and current sources, op | ngspice .op | 5e-15 V (1e-10) |
| lossy gear and flywheel, both directions | analytic | 1.7e-9, 4.6e-10 (1e-6) |
| DC motor, inertia split Jm + element | matrix exponential | ia 3.9e-7, w 2.2e-8 (1e-5) |
| series RLC, linearize | roots of L·C·s² + R·C·s + 1 | 2e-16 relative (1e-12) |
| the DC motor, linearize and ac --at 0.05 s | its poles, w/V | 0, 5.6e-16 (1e-9) |
| ideal switch closing between capacitors | charge sharing | 1.5e-12 V (1e-9) |
| a bridge whose load floats (auto: the native loop) | the numpy reference | 1.8e-14 (1e-7) |
"""

from __future__ import annotations

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate
from tests.circuits import DEXP, HALFWAVE_DEXP
from tests.tables import assert_columns_close

from . import ngspice

# the same law below vmax, continued along its tangent above: Newton's iterates far forward
# keep a derivative in scale (the plain law failed the doubler in the kernel before the sub-steps)
DLIN = """.component dlin (p n : electrical)
* exponential-law diode continued linearly beyond vmax
  .param Is = 1e-14 [A]
  .param Vt = 25m [V]
  .param vmax = 0.9 [V]
  p.i = if(p.v - n.v < vmax, Is*(exp((p.v - n.v)/Vt) - 1), Is*(exp(vmax/Vt)*(1 + (p.v - n.v - vmax)/Vt) - 1))
  n.i = -p.i
.ends
"""

# ngspice's D model at the temperature where kT/q = 25 mV (N = 1, IS = 1e-14)
T_25MV = 0.025 * 1.602176634e-19 / 1.380649e-23 - 273.15
D_MODEL = f".model DX D(IS=1e-14 N=1)\n.options temp={T_25MV!r} tnom={T_25MV!r}"


def _bdiode(name: str, p: str, n: str) -> str:
    return f"{name} {p} {n} I=1e-14*(exp(V({p},{n})/0.025)-1)"


def _run(tmp_path, text: str, name: str = "c", **kw):
    """A run of ``text`` with the command line's default backend (auto) unless ``kw`` says."""
    path = tmp_path / f"{name}.cir"
    path.write_text(text, encoding="utf-8")
    net = compile_file(path).net
    kw.setdefault("backend", "auto")
    return simulate(net, options=run_options(net, **kw))


def _err(r, col: str, w: ngspice.Waves, vec: str | None = None) -> float:
    t = np.asarray(r["time"])
    m = w.covers(t)
    return ngspice.peak_error(np.asarray(r[col])[m], w.at(vec or col, t[m]))


# ---------------------------------------------------------------------------------------------
# rectifiers of exponential-law diodes

HALFWAVE = DEXP + '.include "electrical.cir"\n' + HALFWAVE_DEXP + """.output id = D1.p.i
.tran step=10u stop=100m
"""
HALFWAVE_SP = ("V1 s 0 SIN(0 10 50)\nRs s a 1\n" + _bdiode("BD1", "a", "k")
               + "\nRL k 0 1k\nCL k 0 100u IC=0")


@pytest.fixture(scope="module")
def halfwave_ref():
    ngspice.require()
    return ngspice.run(HALFWAVE_SP, {"vk": "v(k)", "id": "(v(s)-v(a))/1"}, step=10e-6, stop=0.1,
                       max_step=1e-6)


def test_halfwave_rectifier_against_ngspice(tmp_path, halfwave_ref):
    """10 us: vk within 1e-4 of its peak (measured 1.4e-5), the diode current within 1e-3
    (2.9e-4); at 100 us the current's error is larger by the trapezoidal rule's factor (measured
    89 for a tenfold step; asserted > 30)."""
    fine = _run(tmp_path, HALFWAVE)
    assert _err(fine, "vk", halfwave_ref) < 1e-4
    e_fine = _err(fine, "id", halfwave_ref)
    assert e_fine < 1e-3
    coarse = _run(tmp_path, HALFWAVE, step=100e-6)
    assert _err(coarse, "id", halfwave_ref) > 30 * e_fine
    assert 9.0 < float(np.max(fine["vk"])) < 9.5  # the peak less the diode's drop


BRIDGE = DEXP + """.include "electrical.cir"
V1 s 0 vsine VA=20 f=50
Rs s a resistor R=0.5
D1 a p dexp
D2 0 p dexp
D3 m a dexp
D4 m 0 dexp
RL p m resistor R=100
CL p m capacitor C=470u
RB m 0 resistor R=1meg
RB2 p 0 resistor R=1meg
.output vo = p.v - m.v
.tran step=10u stop=60m
"""


def test_full_wave_bridge_against_ngspice(tmp_path):
    """The load across a bridge of four exponential diodes (its nodes held to the ground by
    1 Mohm each, as ngspice needs too): within 5e-5 of the peak at 10 us (measured 7.4e-6)."""
    ngspice.require()
    w = ngspice.run("V1 s 0 SIN(0 20 50)\nRs s a 0.5\n" + "\n".join(
        [_bdiode("BD1", "a", "p"), _bdiode("BD2", "0", "p"), _bdiode("BD3", "m", "a"),
         _bdiode("BD4", "m", "0")]) + "\nRL p m 100\nCL p m 470u IC=0\nRB m 0 1meg\nRB2 p 0 1meg",
        {"vo": "v(p)-v(m)"}, step=10e-6, stop=0.06, max_step=1e-6)
    r = _run(tmp_path, BRIDGE)
    assert _err(r, "vo", w) < 5e-5
    assert float(np.max(r["vo"])) > 18.0


DOUBLER = """.include "electrical.cir"
V1 s 0 vsine VA=10 f=1k
Rs s a resistor R=10
C1 a b capacitor C=10u
D1 0 b DIODE
D2 b o DIODE
C2 o 0 capacitor C=10u
RL o 0 resistor R=10k
.output vb = b.v
.output vo = o.v
.tran step=10u stop=20m
"""
DOUBLER_SP = f"""V1 s 0 SIN(0 10 1k)
Rs s a 10
C1 a b 10u IC=0
D1 0 b DX
D2 b o DX
C2 o 0 10u IC=0
RL o 0 10k
{D_MODEL}"""


def test_voltage_doubler_against_ngspice(tmp_path):
    """Greinacher doubler (a clamp and a peak detector), diodes continued linearly beyond
    0.9 V: within 1e-3 of the peak at 10 us (measured vb 2.7e-4, vo 3.5e-4), the output near
    twice the peak less two drops."""
    ngspice.require()
    w = ngspice.run(DOUBLER_SP, {"vb": "v(b)", "vo": "v(o)"}, step=1e-6, stop=0.02, max_step=1e-7)
    r = _run(tmp_path, DLIN + DOUBLER.replace("DIODE", "dlin"))
    assert _err(r, "vb", w) < 1e-3
    assert _err(r, "vo", w) < 1e-3
    assert 17.0 < float(r["vo"][-1]) < 19.0


def test_plain_exponential_doubler_runs_in_the_kernel(tmp_path):
    """The plain exponential law in the compiled kernel at 10 us: its Newton failed (a NaN
    derivative at step 1, divergence, a singular iterate) before this session's kernel changes
    (sub-steps where a step's Newton fails, Newton's stopping rule); now it runs, to the numpy
    reference's output within 1e-6 V (measured 4.4e-7)."""
    text = DEXP + DOUBLER.replace("DIODE", "dexp")
    r = _run(tmp_path, text, "k", backend="numba")
    assert r.meta["complete"] is True
    ref = _run(tmp_path, text, "r", backend="numpy")
    assert np.max(np.abs(np.asarray(r["vo"]) - np.asarray(ref["vo"]))) < 1e-6


def test_plain_exponential_doubler_runs_in_the_reference(tmp_path):
    """The numpy reference (full Newton) runs the plain law at 10 us, to the doubler's output
    of the bounded law within 1e-9 V (the two laws agree below 0.9 V, and no diode goes
    beyond)."""
    a = _run(tmp_path, DEXP + DOUBLER.replace("DIODE", "dexp"), "a", backend="numpy")
    b = _run(tmp_path, DLIN + DOUBLER.replace("DIODE", "dlin"), "b", backend="numpy")
    assert np.max(np.abs(np.asarray(a["vo"]) - np.asarray(b["vo"]))) < 1e-9


FLOATING_BRIDGE = BRIDGE.replace("RB m 0 resistor R=1meg\nRB2 p 0 resistor R=1meg\n", "")


@pytest.mark.xfail(strict=True, reason="a bridge whose load floats (held only by the diodes' "
                   "leakage) fails in the kernel: 'Newton did not converge at t = 0.02122 s ... "
                   "residual norm 1.14e-13' (5 us: at 11.255 ms), where the numpy reference runs "
                   "it: reported, kernel.py not edited")
def test_floating_bridge_runs_in_the_kernel(tmp_path):
    r = _run(tmp_path, FLOATING_BRIDGE, backend="numba")
    assert r.meta["complete"] is True


def test_floating_bridge_runs_by_default(tmp_path):
    """The same bridge with the command's default (auto): the native loop steps it (full Newton,
    as the reference), complete, every column within 1e-7 of its scale of the numpy
    reference's (measured: 1.8e-14)."""
    r = _run(tmp_path, FLOATING_BRIDGE)
    ref = _run(tmp_path, FLOATING_BRIDGE, backend="numpy")
    assert r.meta["complete"] is True and r.meta["stepping"] == "native loop"
    assert_columns_close(r, ref, 1e-7)


# ---------------------------------------------------------------------------------------------
# switched converters from library parts, a carrier that is not a multiple of the step

BUCK = """.include "electrical.cir"
.include "switching.cir"
.include "signals.cir"
V1 in 0 vsource V=48
Dset d signal_const value=0.4
P1 d g pwm f=23.7k
P2 d gb pwm f=23.7k ylow=1 yhigh=0
S1 in sw g switch Ron=10m Roff=1meg
S2 sw 0 gb switch Ron=10m Roff=1meg
L1 sw o inductor L=100u
C1 o 0 capacitor C=47u
RL o 0 resistor R=5
.output vo = o.v
.output il = L1.i
.options damp_steps=0
.tran step=1u stop=3m
"""


def _gates(f: float, d: float, both: bool) -> str:
    T = 1 / f
    g = f"VG g 0 PULSE(0 1 0 1n 1n {d * T - 1e-9!r} {T!r})"
    return g + (f"\nVGB gb 0 PULSE(1 0 0 1n 1n {d * T - 1e-9!r} {T!r})" if both else "")


def test_synchronous_buck_against_ngspice(tmp_path):
    """48 V, D = 0.4 at 23.7 kHz (42.19 steps a period), 1 us steps, no damping steps:
    within 2e-4 of the peaks (measured vo 3.0e-5, il 4.6e-5) and the mean output over the last
    five periods within 1e-5 of ngspice's (measured 8e-7 relative)."""
    ngspice.require()
    w = ngspice.run("V1 in 0 48\n" + _gates(23.7e3, 0.4, True) + """
S1 in sw g 0 SWM
S2 sw 0 gb 0 SWM
L1 sw o 100u IC=0
C1 o 0 47u IC=0
RL o 0 5
.model SWM SW(RON=10m ROFF=1meg VT=0.5 VH=0)""", {"vo": "v(o)", "il": "i(L1)"},
                    step=1e-6, stop=3e-3, max_step=10e-9)
    r = _run(tmp_path, BUCK)
    assert _err(r, "vo", w) < 2e-4
    assert _err(r, "il", w) < 2e-4
    t = np.asarray(r["time"])
    last = t > 3e-3 - 5 / 23.7e3
    ours, ref = np.mean(np.asarray(r["vo"])[last]), np.mean(w.at("vo", t[last]))
    assert abs(ours / ref - 1) < 1e-5


BOOST = """.include "electrical.cir"
.include "switching.cir"
.include "signals.cir"
V1 in 0 vsource V=12
Dset d signal_const value=0.5
P1 d g pwm f=31.3k
L1 in sw inductor L=100u
S1 sw 0 g switch Ron=10m Roff=1meg
D1 sw o diode Ron=10m Roff=1meg
C1 o 0 capacitor C=100u
RL o 0 resistor R=20
.output vo = o.v
.output il = L1.i
.tran step=1u stop=4m
"""


def test_boost_with_the_library_diode_against_ngspice(tmp_path):
    """12 V, D = 0.5 at 31.3 kHz, the library's diode (the start is in discontinuous
    conduction, whose blocked inductor meets 1 Mohm: the default damping steps), against a
    steep ngspice diode (N = 0.001: 0.7 mV forward): within 5e-3 of the peaks (measured vo
    1.1e-3, il 1.9e-3)."""
    ngspice.require()
    w = ngspice.run("V1 in 0 12\n" + _gates(31.3e3, 0.5, False) + """
L1 in sw 100u IC=0
S1 sw 0 g 0 SWM
D1 sw o DM
C1 o 0 100u IC=0
RL o 0 20
.model SWM SW(RON=10m ROFF=1meg VT=0.5 VH=0)
.model DM D(IS=1e-12 N=0.001 RS=10m)""", {"vo": "v(o)", "il": "i(L1)"},
                    step=1e-6, stop=4e-3, max_step=10e-9)
    r = _run(tmp_path, BOOST)
    assert _err(r, "vo", w) < 5e-3
    assert _err(r, "il", w) < 5e-3
    assert float(np.min(r["il"])) < 0.0 < float(np.max(r["il"]))  # it was discontinuous


# ---------------------------------------------------------------------------------------------
# lossless networks, index reduction, small-signal analyses

TANKS = """.include "electrical.cir"
L1 n1 0 inductor L=1m
C1 n1 0 capacitor C=1u v0=1
L2 n2 0 inductor L=1m
C2 n2 0 capacitor C=1u
Cc n1 n2 capacitor C=0.1u v0=1
.output v1 = n1.v
.output v2 = n2.v
.output i1 = L1.i
.output i2 = L2.i
.tran step=1u stop=200m
"""


def test_coupled_tanks_keep_the_trapezoidal_solution_and_the_energy(tmp_path):
    """Two LC tanks coupled by Cc: C1, Cc, C2 close a loop of capacitors (one state made
    algebraic). The trapezoidal rule maps each mode's frequency w to 2/h·atan(w·h/2) exactly,
    so 200,000 steps follow that solution within 1e-9 of the peak (measured 1.3e-12), and the
    stored energy stays within 1e-10 of its start (measured 2.2e-13)."""
    r = _run(tmp_path, TANKS)
    t = np.asarray(r["time"])
    h, L, C, Cc = 1e-6, 1e-3, 1e-6, 0.1e-6
    w1, w2 = (2 / h * np.arctan(h / 2 / np.sqrt(L * c)) for c in (C, C + 2 * Cc))
    v1 = 0.5 * (np.cos(w1 * t) + np.cos(w2 * t))
    v2 = 0.5 * (np.cos(w1 * t) - np.cos(w2 * t))
    assert ngspice.peak_error(r["v1"], v1) < 1e-9
    assert ngspice.peak_error(r["v2"], v2) < 1e-9
    a, b = np.asarray(r["v1"]), np.asarray(r["v2"])
    E = 0.5 * C * (a**2 + b**2) + 0.5 * Cc * (a - b)**2 + 0.5 * L * (
        np.asarray(r["i1"])**2 + np.asarray(r["i2"])**2)
    assert (E.max() - E.min()) / E[0] < 1e-10


TWIN_T = """.include "electrical.cir"
V1 in 0 vsource V=0
Ra in a resistor R=10k
Rb a out resistor R=10k
C3 a 0 capacitor C=20n
Ca in b capacitor C=10n
Cb b out capacitor C=10n
R3 b 0 resistor R=5k
RL out 0 resistor R=1meg
Rw1 in w1 resistor R=10k
Cw1 w1 w capacitor C=10n
Rw2 w 0 resistor R=10k
Cw2 w 0 capacitor C=10n
.output vout = out.v
.output vw = w.v
"""


def test_twin_t_and_wien_against_ngspice_ac(tmp_path):
    """81 frequencies: within 1e-6 dB and 1e-6 degrees (measured 8e-12 dB, 2.7e-12 deg), down
    to the notch's -53.6 dB."""
    ngspice.require()
    from eleves_cir.analyses.ac import ac
    path = tmp_path / "twin_t.cir"
    path.write_text(TWIN_T, encoding="utf-8")
    res = ac(compile_file(path).net, "V1", ["vout", "vw"], 10.0, 100e3, points_per_decade=20)
    w = ngspice.run_ac("""V1 in 0 DC 0 AC 1
Ra in a 10k
Rb a out 10k
C3 a 0 20n
Ca in b 10n
Cb b out 10n
R3 b 0 5k
RL out 0 1meg
Rw1 in w1 10k
Cw1 w1 w 10n
Rw2 w 0 10k
Cw2 w 0 10n""", {"vout": "v(out)", "vw": "v(w)"}, 20, 10, 100e3)
    np.testing.assert_allclose(res.freq_hz, w.freq, rtol=1e-9)
    for k, name in enumerate(["vout", "vw"]):
        z = np.asarray(res.response[:, k])
        ratio = z / w[name]
        assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) < 1e-6
        assert np.max(np.abs(np.angle(ratio, deg=True))) < 1e-6
    assert np.min(20 * np.log10(np.abs(w["vout"]))) < -50  # the notch is in the sweep


SOURCES = """.include "electrical.cir"
V1 a 0 vsource V=12
V2 b a vsource V=5
R1 b c resistor R=10
I1 0 c isource I=2
R2 c 0 resistor R=10
R3 c d resistor R=4.7
R4 d 0 resistor R=2.2
I2 d b isource I=0.3
R5 b d resistor R=33
"""


def test_stacked_sources_operating_point_against_ngspice(tmp_path):
    """Two voltage sources stacked, a current source into a node and one across a bridge arm:
    node voltages within 1e-10 V of ngspice's .op (measured 5e-15), the stacked source's
    current within 1e-10 A."""
    ngspice.require()
    from eleves_cir.analyses.op import operating_point
    path = tmp_path / "sources.cir"
    path.write_text(SOURCES, encoding="utf-8")
    op = operating_point(compile_file(path).net)
    ref = ngspice.run_op(SOURCES_SP, {"c": "v(c)", "d": "v(d)", "iv2": "i(V2)"})
    assert abs(op["c.v"] - ref["c"]) < 1e-10
    assert abs(op["d.v"] - ref["d"]) < 1e-10
    assert abs(op["V2.p.i"] - ref["iv2"]) < 1e-10


SOURCES_SP = """V1 a 0 12
V2 b a 5
R1 b c 10
I1 0 c 2
R2 c 0 10
R3 c d 4.7
R4 d 0 2.2
I2 d b 0.3
R5 b d 33"""


GEARS = """.include "rotational.cir"
.include "mechanics.cir"
* motoring: 10 N m on 0.01 kg m2, gear 5:1 at 0.9 into a 2 kg m2 flywheel with 0.5 N m s
T1 a torque_source T=10
J1 a inertia J=0.01
G1 a b gear N=5 eta=0.9
J2 b inertia J=2
B2 b damper B=0.5
* regenerating: a 2 kg m2 flywheel at 10 rad/s drives back into 0.01 kg m2 and a damper
J3 c inertia J=0.01 w0=50
B3 c damper B=0.01
G2 c e gear N=5 eta=0.9
J4 e inertia J=2 w0=10
.output wb = b.w
.output wa = a.w
.output we = e.w
.tran step=1m stop=10
"""


def test_gear_both_power_directions_analytic(tmp_path):
    """Referred to the output: motoring (J2 + eta·N²·J1)·w' = eta·N·T - B·w, regenerating
    (J4 + N²·J3/eta)·w' = -(N²·B3/eta)·w. Within 1e-6 of the peaks (measured 1.7e-9 and
    4.6e-10)."""
    r = _run(tmp_path, GEARS)
    t = np.asarray(r["time"])
    N, eta = 5.0, 0.9
    wb = eta * N * 10 / 0.5 * (1 - np.exp(-0.5 * t / (2 + eta * N**2 * 0.01)))
    we = 10 * np.exp(-(N**2 * 0.01 / eta) * t / (2 + N**2 * 0.01 / eta))
    assert ngspice.peak_error(r["wb"], wb) < 1e-6
    assert ngspice.peak_error(r["wa"], N * wb) < 1e-6
    assert ngspice.peak_error(r["we"], we) < 1e-6


MOTOR = """.include "electrical.cir"
.include "motor_dc.cir"
.include "rotational.cir"
Vs supply 0 vstep V1=12
M1 supply 0 shaft dc_motor R=0.5 L=1.5mH K=0.05 Jm=1e-4
J1 shaft inertia J=1.5e-4
B1 shaft damper B=1e-4
.output ia = M1.ia
.output w = shaft.w
.tran step=10u stop=0.2
"""


def test_dc_motor_with_split_inertia_analytic(tmp_path):
    """The rotor's 1e-4 in the motor and 1.5e-4 on the shaft tie into one 2.5e-4 kg m2: the
    matrix exponential of the two-state model within 1e-5 of the peaks (measured ia 3.9e-7,
    w 2.2e-8)."""
    import scipy.linalg as sl
    r = _run(tmp_path, MOTOR)
    R, L, K, J, B, V = 0.5, 1.5e-3, 0.05, 2.5e-4, 1e-4, 12.0
    A = np.array([[-R / L, -K / L], [K / J, -B / J]])
    xss = -np.linalg.solve(A, np.array([V / L, 0.0]))
    t = np.asarray(r["time"])
    E = sl.expm(A * 10e-6)  # the samples are k·h exactly: x_k = xss - E^k·xss
    X = np.empty((len(t), 2))
    y = xss.copy()
    for k in range(len(t)):
        X[k] = xss - y
        y = E @ y
    assert ngspice.peak_error(r["ia"], X[:, 0]) < 1e-5
    assert ngspice.peak_error(r["w"], X[:, 1]) < 1e-5


RLC = """.include "electrical.cir"
V1 in 0 vstep V1=1
R1 in a resistor R=10
L1 a b inductor L=1m
C1 b 0 capacitor C=10u
.output vc = b.v
.tran step=1u stop=5m
"""


def test_rlc_linearized_poles_analytic(tmp_path):
    """The eigenvalues of A are the roots of L·C·s² + R·C·s + 1 within 1e-12 relative (measured
    2e-16), and the DC gain from V1 to vc is 1."""
    from eleves_cir.analyses.linearize import linearize
    path = tmp_path / "rlc.cir"
    path.write_text(RLC, encoding="utf-8")
    lin = linearize(compile_file(path).net, ["V1"], ["vc"])
    ev = np.sort_complex(np.linalg.eigvals(lin.A))
    roots = np.sort_complex(np.roots([1e-3 * 10e-6, 10 * 10e-6, 1.0]))
    assert np.max(np.abs(ev - roots) / np.abs(roots)) < 1e-12
    gain = -lin.C @ np.linalg.solve(lin.A, lin.B) + lin.D
    assert abs(gain[0, 0] - 1.0) < 1e-12


CAPS = """.include "electrical.cir"
.include "switching.cir"
.include "controls.cir"
C1 a 0 capacitor C=1u v0=10
C2 b 0 capacitor C=3u v0=0
S1 a b g switch Ron=0 Roff=1e12
G1 g signal_step y0=0 y1=1 t0=1m
RL1 a 0 resistor R=1meg
RL2 b 0 resistor R=1meg
.output va = a.v
.output vb = b.v
.tran step=1u stop=3m
"""


def test_ideal_switch_between_capacitors_shares_the_charge(tmp_path):
    """C1 decays with 1 s, closes onto C2 at 1 ms: both at C1's charge over 4 uF, then decaying
    with 4 uF · 0.5 Mohm = 2 s; within 1e-9 V at every sample from the firing on (measured
    1.5e-12). Before it, within 2e-8 V: the open switch's 1e12 ohm leaks 1e-11 A, 1e-8 V from C1
    in the 1 ms (measured 1.0e-8)."""
    r = _run(tmp_path, CAPS)
    t = np.asarray(r["time"])
    v = 10 * np.exp(-1e-3) / 4
    after = t >= 1e-3
    ref = v * np.exp(-(t[after] - 1e-3) / 2.0)
    assert np.max(np.abs(np.asarray(r["va"])[after] - ref)) < 1e-9
    assert np.max(np.abs(np.asarray(r["vb"])[after] - ref)) < 1e-9
    assert np.max(np.abs(np.asarray(r["va"])[~after] - 10 * np.exp(-t[~after]))) < 2e-8


# ---------------------------------------------------------------------------------------------
# found and not fixed here

RL_LATE_STEP = """.include "electrical.cir"
V2 c 0 vstep V1=5 t0=1m
R2 c d resistor R=10
L2 d 0 inductor L=10m
.output i2 = L2.i
.tran step=10u stop=10m
"""


def test_late_voltage_step_is_second_order(tmp_path):
    """A vstep at t0 = 1 ms (a strict xfail before source breakpoints: 5.0e-3 of the peak at
    10 us, first order; tests/validation/test_breakpoints.py has the orders)."""
    r = _run(tmp_path, RL_LATE_STEP)
    t = np.asarray(r["time"])
    ref = np.where(t >= 1e-3, 0.5 * (1 - np.exp(-(t - 1e-3) * 1000)), 0.0)
    assert ngspice.peak_error(r["i2"], ref) < 1e-4


def test_dc_motor_with_split_inertia_linearized_during_its_transient(tmp_path):
    """``linearize --at`` and ``ac --at`` on the net whose rotor speed the index reduction made a
    dummy derivative (der(M1.wr) algebraic): both stopped on KeyError 'der(M1.wr)', the
    transient's result holding no column of it. At 0.05 s, the poles of the two-state model
    within 1e-9 relative (measured 0: the same numbers) and w/V = K/((L·s + R)(J·s + B) + K²)
    within 1e-9 (measured 5.6e-16) at 1-1000 Hz."""
    from eleves_cir.analyses.ac import ac
    from eleves_cir.analyses.linearize import linearize
    path = tmp_path / "motor.cir"
    path.write_text(MOTOR, encoding="utf-8")
    net = compile_file(path).net
    lin = linearize(net, ["Vs"], ["w"], at=0.05)
    R, L, K, J, B = 0.5, 1.5e-3, 0.05, 2.5e-4, 1e-4
    poles = np.sort_complex(np.linalg.eigvals(np.array([[-R / L, -K / L], [K / J, -B / J]])))
    got = np.sort_complex(np.asarray(lin.eigenvalues))
    assert np.max(np.abs(got - poles) / np.abs(poles)) < 1e-9
    res = ac(net, "Vs", ["w"], 1.0, 1000.0, points_per_decade=5, at=0.05)
    s = 2j * np.pi * res.freq_hz
    ref = K / ((L * s + R) * (J * s + B) + K**2)
    assert np.max(np.abs(res.response[:, 0] / ref - 1)) < 1e-9
