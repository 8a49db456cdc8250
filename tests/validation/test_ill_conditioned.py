"""Ill-conditioned nets (issue 13, part 3: no silent wrong answer), on both backends.

Each net here is either right within the stated tolerance, against its analytic answer, or
stopped with a clear error that keeps the partial result; never complete and wrong. What makes
them hard (eleves_cir/stepping/kernel.py, the notes above GROWTH_MAX):

- an ideal switch that opens the only path of a 1 mH inductor carrying 10 A: the initialisation
  after the firing holds the current, so the switch's voltage is Roff·10 A (1e16 V at
  Roff = 1e15) and the inductor's derivative -1e19 A/s; the next step's first guess is far from
  its solution (1e-12 A), and a single solve from there loses everything to the rounding of the
  residual (before: ±4e21 A for the rest of the run, exit 0);
- factors borrowed from another marking (an open switch's Roff·i row for a closed one's
  Ron·i residual) make an update tiny however far the point is;
- rows whose scales differ by 1e24 (Ron = 1e-12 and Roff = 1e18 in the same net) pivot badly
  unless the rows are equilibrated;
- tiny and huge capacitances and inductances (C from 1e-18 F to 1e6 F), stiff shafts between
  inertias of 1e-6 and 1 kg·m².

Tolerances are stated per test: the run's own (atol + rtol·|x|, 1e-8 by default), plus what the
integration method leaves where that matters (the damped steps after a firing, the trapezoidal
rule's error on an exponential, the oscillation a stiff shaft keeps).
"""

from __future__ import annotations

import math
import random
import warnings
from fractions import Fraction

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import RunError
from eleves_cir.stepping import kernel as K
from eleves_cir.stepping.solver import build_system, run_options, simulate

BACKENDS = ("numpy", "numba", "auto")  # auto: the native loop where it steps the net
HEAD = """.include "electrical.cir"
.include "controls.cir"
.include "switching.cir"
.include "rotational.cir"
"""


def _compile(tmp_path, name: str, text: str):
    path = tmp_path / f"{name}.cir"
    path.write_text(HEAD + text, encoding="utf-8")
    return compile_file(path)


def _run(c, backend: str, system=None, **kw):
    return simulate(c.net, options=run_options(c.net, backend=backend, **kw), system=system)


def _stopped_clearly(err: RunError) -> None:
    """A stop is allowed when it says what was lost and keeps what was computed before."""
    msg = err.diagnostics[0].message
    assert "accuracy lost" in msg or "singular" in msg, msg
    assert err.partial is not None and err.partial.meta["complete"] is False


# ---------------------------------------------------------------------------------------------
# the switch of the issue: it opens the only path of a 1 mH inductor carrying 10 A

H, L, T_OPEN = 1e-5, 1e-3, 1e-3
SOURCES = {
    # 10 V through the switch (Ron = 1 mΩ) and 0.999 Ω: 10 A closed, 10/(Roff + 0.999) A open
    "vsource": ("V1 in gnd vsource V=10\nR1 b gnd resistor R=0.999\n", "L1 a b", 0.999),
    # 10 A into 1 Ω, the inductor across it through the switch (Ron = 1 nΩ): 10 A closed (all
    # of it through the inductor at DC), 10/(Roff + 1) A open
    "isource": ("I1 gnd in isource I=10\nR0 in gnd resistor R=1\n", "L1 a gnd", 1.0),
}
ROFFS = [1e6, 1e9, 1e12, 1e15, 1e18]
BEYOND = [1e24, 1e30]  # beyond the usual extremes: right, or a clear stop


def _switch_net(tmp_path, source: str, roff: float, options: str = ""):
    src, ind, _ = SOURCES[source]
    ron = "1m" if source == "vsource" else "1n"
    return _compile(tmp_path, f"sw_{source}", f"""{src}
CTL ctrl signal_step y0=1 y1=0 t0=1m
S1 in a ctrl switch Ron={ron} Roff={roff!r}
{ind} inductor L=1mH i0=10
G0 gnd ground
.output il = L1.i
{options}
.tran step=10u stop=3m
""")


def _switch_error(r, source: str, roff: float, atol: float = 1e-8, rtol: float = 1e-8) -> float:
    """The largest error of the inductor current in units of its stated tolerance: the run's
    tolerance, plus, after the opening at 1 ms, what the damped steps leave of the initial 10 A
    (two backward-Euler steps multiply it by 1/(1 + h/τ) each, τ = L/(Roff + R); the trapezoidal
    steps after them do not let it grow)."""
    t, i = r["time"], r["il"]
    rload = SOURCES[source][2]
    tau = L / (roff + rload)
    after = t > T_OPEN + 1e-12
    exact = np.where(after, 10.0 / (roff + rload), 10.0)
    k = np.clip(np.round((t - T_OPEN) / H), 0, 2)
    with np.errstate(over="ignore"):
        left = np.where(after, 10.0 * (1.0 + H / tau) ** -k, 0.0)
    tol = 2 * left + atol + rtol * np.abs(exact)
    return float(np.max(np.abs(i - exact) / tol))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("source", sorted(SOURCES))
@pytest.mark.parametrize("roff", ROFFS + BEYOND)
def test_open_switch_on_an_inductor(tmp_path, roff, source, backend):
    """Roff = 1e6 ... 1e18 (the usual extremes) must complete and be right; beyond (1e24, 1e30)
    right or stopped clearly. The issue's case: Roff = 1e15 gave ±1.2e9 A, complete."""
    c = _switch_net(tmp_path, source, roff)
    try:
        r = _run(c, backend)
    except RunError as err:
        if roff in ROFFS:
            raise
        _stopped_clearly(err)
        return
    assert r.meta["complete"]
    assert _switch_error(r, source, roff) <= 1.0


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("roff", ROFFS + BEYOND)
def test_open_switch_to_its_last_digits(tmp_path, roff, backend):
    """With atol = 1e-20 the open switch's current (1e-29 A at Roff = 1e30) must be right to
    1e-8 of itself: the linear solves are refined until they are."""
    c = _switch_net(tmp_path, "vsource", roff)
    r = _run(c, backend, atol=1e-20)
    assert r.meta["complete"]
    assert _switch_error(r, "vsource", roff, atol=1e-20) <= 1.0


@pytest.mark.parametrize("backend", BACKENDS)
def test_current_source_through_an_open_switch(tmp_path, backend):
    """10 A forced through a switch that opens (Roff = 1e15) into an inductor: the inductor keeps
    10 A and the source's node goes to Roff·10 A = 1e16 V, each to 1e-9 of itself."""
    c = _compile(tmp_path, "series", """
I1 gnd in isource I=10
CTL ctrl signal_step y0=1 y1=0 t0=1m
S1 in a ctrl switch Ron=1m Roff=1e15
L1 a gnd inductor L=1mH i0=10
G0 gnd ground
.output il = L1.i
.output vin = in.v
.tran step=10u stop=3m
""")
    r = _run(c, backend)
    t = r["time"]
    assert np.allclose(r["il"], 10.0, rtol=1e-9, atol=0)
    v = np.where(t >= T_OPEN, 1e16, 1e-2)  # (the step at 1 ms holds the open switch's value)
    assert np.allclose(r["vin"], v, rtol=1e-9, atol=0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_solve_that_does_not_settle_stops_with_the_place_and_relation(tmp_path, backend):
    """When the refinement has no iterations left to settle (max_newton = 2 leaves one), the run
    stops at the first step after the opening (3 ms), names the place and the relation, and
    keeps the result up to the opening."""
    c = _compile(tmp_path, "unsettled", """
.options max_newton=2
V1 in gnd vsource V=10
CTL ctrl signal_step y0=1 y1=0 t0=3m
S1 in a ctrl switch Ron=1m Roff=1e15
L1 a b inductor L=1mH
R1 b gnd resistor R=0.999
G0 gnd ground
.output il = L1.i
.tran step=10u stop=5m
""")
    with pytest.raises(RunError) as info:
        _run(c, backend)
    err = info.value
    msg = err.diagnostics[0].message
    assert msg.startswith("accuracy lost at t = 0.00301 s (step 301)"), msg
    assert "place 'a.v'" in msg and "relation 'S1.e2'" in msg and "switching.cir" in msg
    assert "max_newton" in err.diagnostics[0].hint
    part = err.partial
    assert part.meta["complete"] is False and part["time"][-1] == pytest.approx(3e-3)
    # before the opening the inductor charges towards 10 A with τ = 1 ms
    t = part["time"]
    assert np.allclose(part["il"], 10.0 * (1 - np.exp(-t / 1e-3)), rtol=0, atol=1e-3)


# ---------------------------------------------------------------------------------------------
# kilo-amperes, micro-amperes and a closed switch of 1 nΩ


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("ron", [1e-3, 1e-6, 1e-9])
def test_kilo_and_micro_amperes_through_a_closed_switch(tmp_path, ron, backend):
    """1 kV through a closed switch (Ron) into 1 Ω || 1 GΩ: about 1 kA and 1 µA, each to 1e-9 of
    itself; beside them a 1 nH, 1 nΩ branch whose current ramps at 1e12 A/s."""
    c = _compile(tmp_path, "kilo", f"""
V1 in gnd vsource V=1k
CTL ctrl signal_step y0=1 y1=1 t0=0
S1 in a ctrl switch Ron={ron!r} Roff=1e15
R1 a gnd resistor R=1
R2 a gnd resistor R=1e9
L1 in b inductor L=1e-9
R3 b gnd resistor R=1e-9
G0 gnd ground
.output i1 = R1.p.i
.output i2 = R2.p.i
.tran step=1u stop=100u
""")
    r = _run(c, backend)
    rpar = 1.0 / (1.0 + 1e-9)
    va = 1000.0 * rpar / (ron + rpar)
    assert np.allclose(r["i1"][1:], va, rtol=1e-9, atol=0)
    assert np.allclose(r["i2"][1:], va / 1e9, rtol=1e-9, atol=0)


# ---------------------------------------------------------------------------------------------
# tiny and huge capacitances and inductances


# the trapezoidal rule's global error on x' = -x/τ: about (h/τ)²/12·(t/τ)·e^(-t/τ) of the step's
# size, at most 3.1e-6 at h = τ/100; asserted within 1e-5 of it
EXP_TOL = 1e-5


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("R,C", [(1e9, 1e-15), (1e12, 1e-18), (1e-9, 1e6), (1e-6, 1e3)])
def test_rc_with_extreme_values(tmp_path, R, C, backend):
    """A 1 V step into R-C, τ = RC = 1 µs ... 1 ms, 200 steps of τ/100: v = 1 - e^(-t/τ)."""
    tau = R * C
    h = tau / 100
    c = _compile(tmp_path, "rc", f"""
V1 in gnd vstep V1=1
R1 in a resistor R={R!r}
C1 a gnd capacitor C={C!r}
G0 gnd ground
.output vc = C1.v
.tran step={h!r} stop={200 * h!r}
""")
    r = _run(c, backend)
    t = r["time"]
    assert np.max(np.abs(r["vc"] - (1 - np.exp(-t / tau)))) <= EXP_TOL


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("R,Lv", [(1e-9, 1e-12), (1e9, 1e6), (1e-12, 1e-15), (1e12, 1e9)])
def test_rl_with_extreme_values(tmp_path, R, Lv, backend):
    """A 1 V step into R-L, τ = L/R = 1 ms: i = (1 - e^(-t/τ))/R (1e12 A down to 1e-12 A)."""
    tau = Lv / R
    h = tau / 100
    c = _compile(tmp_path, "rl", f"""
V1 in gnd vstep V1=1
R1 in a resistor R={R!r}
L1 a gnd inductor L={Lv!r}
G0 gnd ground
.output il = L1.i
.tran step={h!r} stop={200 * h!r}
""")
    r = _run(c, backend)
    t = r["time"]
    exact = (1 - np.exp(-t / tau)) / R
    assert np.max(np.abs(r["il"] - exact)) <= EXP_TOL / R


# ---------------------------------------------------------------------------------------------
# stiff mechanical couplings

SHAFT = """
.component shaft (a b : rotational)
* Elastic, damped shaft: a.tau = K·phi + B·(a.w - b.w), der(phi) = a.w - b.w.
  .param K = 1 [N*m/rad] "stiffness"
  .param B = 0 [N*m*s/rad] "damping"
  .state phi = 0 [rad] "twist"
  der(phi) = a.w - b.w
  a.tau = K*phi + B*(a.w - b.w)
  b.tau = -a.tau
.ends
"""


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("K_,B,J1,J2", [(1e12, 0.0, 1.0, 1.0), (1e12, 1e3, 1.0, 1e-6),
                                         (0.0, 1e9, 1.0, 1e-6), (1e15, 1e6, 1e3, 1e-3)])
def test_stiff_shaft_between_inertias(tmp_path, K_, B, J1, J2, backend):
    """A torque of 1 N·m on J1, coupled to J2 by a shaft far stiffer than the step resolves
    (ω = √(K(1/J1 + 1/J2)) up to 1e9 rad/s at h = 0.1 ms): both turn as one body,
    w = T·t/(J1 + J2), but for the twist's own motion. Started from rest, that motion is bounded
    by its quasi-static speed difference (T·J2/(J1 + J2))·ω/K for a spring, T·J2/(B(J1 + J2))
    for a damper alone, shared J2:J1 between the two speeds; asserted within twice that, plus
    1e-6 of the final speed."""
    h = 1e-4
    c = _compile(tmp_path, "shaft", SHAFT + f"""
T1 a torque_source T=1
M1 a inertia J={J1!r}
S1 a b shaft K={K_!r} B={B!r}
M2 b inertia J={J2!r}
.output w1 = M1.w
.output w2 = M2.w
.tran step={h!r} stop={200 * h!r}
""")
    r = _run(c, backend)
    t = r["time"]
    rigid = t / (J1 + J2)
    if K_ > 0:
        omega = math.sqrt(K_ * (1 / J1 + 1 / J2))
        d = J2 / (J1 + J2) * omega / K_
    else:
        d = J2 / (B * (J1 + J2))
    slack = 1e-6 * rigid[-1]
    assert np.max(np.abs(r["w1"] - rigid)) <= 2 * d * J2 / (J1 + J2) + slack
    assert np.max(np.abs(r["w2"] - rigid)) <= 2 * d * J1 / (J1 + J2) + slack


# ---------------------------------------------------------------------------------------------
# random resistive networks with switches, against an exact rational nodal solve


def _exact_solve(A, b):
    n = len(A)
    M = [row[:] + [b[i]] for i, row in enumerate(A)]
    for k in range(n):
        p = next(i for i in range(k, n) if M[i][k] != 0)
        M[k], M[p] = M[p], M[k]
        for i in range(k + 1, n):
            f = M[i][k] / M[k][k]
            if f:
                for j in range(k, n + 1):
                    M[i][j] -= f * M[k][j]
    x = [Fraction(0)] * n
    for i in range(n - 1, -1, -1):
        x[i] = (M[i][n] - sum(M[i][j] * x[j] for j in range(i + 1, n))) / M[i][i]
    return x


def _switched_network(seed: int, lo: int, hi: int, ron: float, roff: float):
    """Six nodes, nine resistors of 10^lo ... 10^hi Ω, three switches (Ron, Roff) that change
    state at 1, 2 or 3 ms, a current and a voltage source; the netlist and the node voltages as
    a function of time (exact nodal analysis of each switch state, in rationals)."""
    rng = random.Random(seed)
    nodes = [f"n{k}" for k in range(1, 7)]
    every = ["gnd"] + nodes
    edges = [(nd, every[rng.randrange(0, k + 1)]) for k, nd in enumerate(nodes)]
    while len(edges) < 9:
        edges.append(tuple(rng.sample(every, 2)))
    rs = [float(f"{10 ** rng.uniform(lo, hi):.3g}") for _ in edges]
    sws = [tuple(rng.sample(every, 2)) for _ in range(3)]
    t0s = [rng.choice([1, 2, 3]) for _ in sws]
    closed0 = [rng.random() < 0.5 for _ in sws]
    current = float(f"{10 ** rng.uniform(-6, 3):.3g}")
    inode = rng.choice(nodes)
    volts = float(f"{10 ** rng.uniform(-3, 3):.3g}")
    vnode = rng.choice([nd for nd in nodes if nd != inode])
    lines = [f"R{k} {a} {b} resistor R={r!r}" for k, ((a, b), r) in enumerate(zip(edges, rs))]
    for k, ((a, b), t0, c0) in enumerate(zip(sws, t0s, closed0)):
        lines.append(f"C{k} c{k} signal_step y0={int(c0)} y1={int(not c0)} t0={t0}m")
        lines.append(f"S{k} {a} {b} c{k} switch Ron={ron!r} Roff={roff!r}")
    lines += [f"I1 gnd {inode} isource I={current!r}", f"V1 {vnode} gnd vsource V={volts!r}",
              "G0 gnd ground"] + [f".output v_{nd} = {nd}.v" for nd in nodes]
    lines.append(".tran step=0.5m stop=4m")
    idx = {nd: k for k, nd in enumerate(nodes)}
    memo: dict = {}

    def voltages(t: float) -> dict[str, float]:
        closed = tuple(c0 if t < t0 * 1e-3 - 1e-12 else not c0 for c0, t0 in zip(closed0, t0s))
        if closed not in memo:
            n = len(nodes) + 1
            A = [[Fraction(0)] * n for _ in range(n)]
            b = [Fraction(0)] * n
            branches = list(zip(edges, rs)) + [(e, ron if cl else roff) for e, cl in zip(sws, closed)]
            for (a, c), r in branches:
                g = 1 / Fraction(r)
                for p, q in ((a, c), (c, a)):
                    if p in idx:
                        A[idx[p]][idx[p]] += g
                        if q in idx:
                            A[idx[p]][idx[q]] -= g
            b[idx[inode]] += Fraction(current)
            A[idx[vnode]][n - 1] += 1
            A[n - 1][idx[vnode]] = Fraction(1)
            b[n - 1] = Fraction(volts)
            x = _exact_solve(A, b)
            memo[closed] = {nd: float(x[idx[nd]]) for nd in nodes}
        return memo[closed]

    return "\n".join(lines) + "\n", voltages


NARROW = dict(lo=-6, hi=9, ron=1e-9, roff=1e15)
WIDE = dict(lo=-9, hi=15, ron=1e-12, roff=1e18)


def _network_error(r, voltages) -> float:
    """The largest node-voltage error in units of 1e-6 of the node's voltage plus 1e-12 of the
    largest one plus 1e-7 V (ten times the run's atol: factors borrowed from the marking before a
    firing stop Newton within a few tolerances)."""
    worst = 0.0
    for k, t in enumerate(r["time"]):
        ref = voltages(float(t))
        vmax = max(abs(v) for v in ref.values())
        for nd, v in ref.items():
            err = abs(r[f"v_{nd}"][k] - v) / (1e-6 * abs(v) + 1e-12 * vmax + 1e-7)
            worst = max(worst, err)
    return worst


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("explicit", [False, True], ids=["lu", "reduced"])
@pytest.mark.parametrize("seed", range(12))
def test_random_switched_networks(tmp_path, seed, explicit, backend):
    """Resistors of 1 µΩ ... 1 GΩ, switches of 1 nΩ / 1e15 Ω: every sample right, both through
    the solver's LU (explicit=False: every place solved) and with the compiler's reductions.
    (Before: the kernel was wrong on 37 of 40 such nets, at t = 0 and after each firing.)"""
    text, voltages = _switched_network(seed, **NARROW)
    c = _compile(tmp_path, f"net{seed}", text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # the reductions are the default path (simulate builds the system: it may take the run
        # again with every place solved, stepping/accuracy.py)
        s = None if explicit else build_system(c.net, backend=backend, explicit=False)
        r = _run(c, backend, system=s)
    assert r.meta["complete"]
    assert _network_error(r, voltages) <= 1.0


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("seed", [60, 61, 62, 63, 64, 65, 66, 67, 68, 69, 70, 71])
def test_random_switched_networks_wider(tmp_path, seed, backend):
    """Resistors of 1 nΩ ... 1 PΩ, switches of 1 pΩ / 1e18 Ω (rows whose scales differ by 1e30),
    through the solver's LU: right, or stopped clearly (seed 62 puts two closed 1 pΩ switches in
    parallel: how the current splits between them is not determined to 1e-8 A in double
    precision, and the numpy backend says so)."""
    text, voltages = _switched_network(seed, **WIDE)
    c = _compile(tmp_path, f"wide{seed}", text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = build_system(c.net, backend=backend, explicit=False)
        try:
            r = _run(c, backend, system=s)
        except RunError as err:
            _stopped_clearly(err)
            return
    assert r.meta["complete"]
    assert _network_error(r, voltages) <= 1.0


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("seed", [97, 114, 150, 153])
def test_explicit_formulas_that_lose_accuracy_are_abandoned(tmp_path, seed, backend):
    """Seeds of the wide family that the compiler's explicit elimination got wrong (by 57 to
    6.8e7 of the tolerance above: a small current computed as a difference of terms of 1e14 A,
    a node voltage as 4.5e10·v4 - 1.4e7): the check after the run (stepping/accuracy.py) finds
    the formula, the run is taken again with every place solved, and it is right; the result
    says so (``explicit_elimination``, a warning)."""
    text, voltages = _switched_network(seed, **WIDE)
    c = _compile(tmp_path, f"wide{seed}", text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = _run(c, backend)
    assert r.meta["complete"]
    assert r.meta["explicit_elimination"].startswith("abandoned")
    assert any("taken again with every place solved" in w for w in r.meta["warnings"])
    assert _network_error(r, voltages) <= 1.0


def test_a_given_system_whose_formulas_lose_accuracy_is_refused(tmp_path):
    """A caller who built the system with the reductions gets a run error naming the place,
    with the partial result: not a silent swap, not a wrong answer."""
    text, _ = _switched_network(97, **WIDE)
    c = _compile(tmp_path, "wide97", text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = build_system(c.net, backend="numpy")
        with pytest.raises(RunError) as info:
            _run(c, "numpy", system=s)
    msg = info.value.diagnostics[0].message
    assert "computed by a formula" in msg and "R6.p.i" in msg, msg
    assert info.value.partial is not None and info.value.partial.meta["complete"] is False


def test_beyond_double_precision_is_said_so(tmp_path):
    """Seed 100 of the wide family: with every place solved, the equilibrated matrix's smallest
    singular value is 2e-15 of its largest (rounding level): the error says singular to double
    precision, with the number, and names the relations."""
    text, _ = _switched_network(100, **WIDE)
    c = _compile(tmp_path, "wide100", text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(RunError) as info:
            build_system(c.net, backend="numpy", explicit=False)
    msg = info.value.diagnostics[0].message
    assert "to double precision" in msg and "relation" in msg, msg


@pytest.mark.xfail(strict=True, reason="a kept place at a node of 1e8-1e10 ohm whose currents are "
                   "below the run's atol (1e-8 A): every relation holds to Newton's tolerance, "
                   "the voltage is 0.1-1 V off; only the unreduced LU resolves it")
@pytest.mark.parametrize("seed", [21, 165])
def test_random_switched_network_reduced_high_impedance(tmp_path, seed):
    """The class the checks after the run do not see (wrong by 2.9e4 and 6.5e7 of the
    tolerance above), kept here so that a fix shows."""
    text, voltages = _switched_network(seed, **WIDE)
    c = _compile(tmp_path, f"wide{seed}", text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = _run(c, "numpy")
    assert _network_error(r, voltages) <= 1.0


# ---------------------------------------------------------------------------------------------
# the kernel's pieces


def test_equilibrated_order_only_where_the_order_grows():
    """A well-scaled matrix keeps partial pivoting's row order; one whose order grows beyond
    GROWTH_MAX on the equilibrated scale (partial pivoting takes the row of 1e14 for the first
    column, which it meets with 0.294, as a huge inertia's row does) takes the order of its
    row-equilibrated matrix, without growth."""
    n = 3
    ref, perm = np.zeros(n, np.int64), np.zeros(n, np.int64)
    J = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]])
    assert K._pivot_rows(J.copy(), ref)
    ok, scaled, growth = K._equilibrated_order(J.copy(), perm)
    assert ok and not scaled and np.array_equal(perm, ref) and growth < 10
    J = np.array([[2.6e-4, 0.0, 0.0], [0.294, 1e14, 0.0], [0.0, 1.0, 1.0]])
    LU = J.copy()
    assert K._pivot_rows(LU, ref) and ref[0] == 1
    rs, cs = np.zeros(n), np.zeros(n)
    K._equilibrate(J, rs, cs)
    assert K._growth(LU, ref, rs, cs) > K.GROWTH_MAX
    ok, scaled, growth = K._equilibrated_order(J.copy(), perm)
    assert ok and scaled and perm[0] == 0 and growth < 10


def test_transposed_solve_with_the_kernels_factors():
    """_solve_slot_t (rows of the inverse, for the refinement's rounding floor) against numpy."""
    from tests.unit.test_kernel import _factor, _system
    for n, density, seed in [(5, 0.3, 0), (30, 0.1, 1), (60, 0.05, 2)]:
        A = _system(n, density, seed)
        ok, f, _ = _factor(A)
        assert ok
        b = np.random.default_rng(seed).random(n)
        y = b.copy()
        K._solve_slot_t(0, f, False, y, np.zeros(n))
        ref = np.linalg.solve(A.T, b)
        assert np.max(np.abs(y - ref)) <= 1e-12 * np.max(np.abs(ref))
