"""eleves_cir/reduction/index.py: Pantelides, dummy derivatives, hidden constraints, tied initial values,
the reduction per marking, and what stays singular.

Tolerances: a reduced net and its hand-reduced twin solve the same discrete equations, so they
agree to rounding (1e-9 of the peak); analytic answers are met within the trapezoidal rule's error,
stated at each test.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from click.testing import CliRunner

from eleves_cir.cli.main import main
from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import RunError
from eleves_cir.stepping.solver import build_system, index_analysis, reachable_markings, run_options, simulate
from tests.circuits import HIDDEN_CONSTRAINT, HIDDEN_INDUCTORS, PARALLEL_CAPACITORS
from tests.conftest import NETLISTS

HEAD = '.include "electrical.cir"\n.include "rotational.cir"\n.include "mechanics.cir"\n'


def net_of(tmp_path, text, name="sys.cir"):
    p = tmp_path / name
    p.write_text(HEAD + text, encoding="utf-8")
    return compile_file(p).net


def run(net, backend="numpy", **opts):
    return simulate(net, options=run_options(net, backend=backend, **opts))


# ---------------------------------------------------------------------------------------------
# what is reduced, and the choice of states

PARALLEL = PARALLEL_CAPACITORS


def test_index_one_nets_are_left_alone(tmp_path):
    net = compile_file(NETLISTS / "examples" / "rlc_series.cir").net
    ((report, warnings),) = index_analysis(net)
    assert not report.changed and not warnings
    assert report.lines()[0].startswith("index reduction: none needed")


def test_parallel_capacitors_keep_the_larger_one_as_the_state(tmp_path):
    net = net_of(tmp_path, PARALLEL)
    s = build_system(net)
    red = s.diagnostics.index_reduction
    assert red.demoted == ("C2.v",)  # the 10 uF one: the smaller derivative weight
    assert red.states == ("C1.v",)
    assert int(s.layout.is_state.sum()) == 1
    assert [n for n, _ in red.differentiated] == ["C1.e1", "C2.e1"]
    r = run(net)
    # one capacitor of the sum: v = I·t/(C1 + C2), exact for the trapezoidal rule
    assert np.allclose(r["v"], r["time"] / 480e-6, rtol=1e-12, atol=1e-12)


def test_the_choice_does_not_depend_on_the_order_of_the_lines(tmp_path):
    lines = [ln for ln in PARALLEL.strip().splitlines()]
    swapped = "\n".join([lines[0], lines[2], lines[1]] + lines[3:]) + "\n"
    equal = PARALLEL.replace("C=10u", "C=470u")
    equal_swapped = swapped.replace("C=10u", "C=470u")
    a = build_system(net_of(tmp_path, equal, "a.cir")).diagnostics.index_reduction
    b = build_system(net_of(tmp_path, equal_swapped, "b.cir")).diagnostics.index_reduction
    assert a.demoted == b.demoted == ("C2.v",)  # equal weights: the first name stays a state
    assert a.states == b.states == ("C1.v",)


def test_index_three_mass_on_a_position_source(tmp_path):
    """A position imposed on a mass: x = A·sin(ωt) with x' = v; the force is M·x'' (index 3:
    the constraint is differentiated twice).  Both derivatives of the source are exact, so the
    force and the speed are exact at any step (1e-12 of the peak)."""
    net = net_of(tmp_path, """
.component pos_sine (port : translational)
  .param A = 0.1 [m] "amplitude"
  .param f = 5 [Hz] "frequency"
  .state x = 0 [m] "position"
  der(x) = port.v
  x = A*sin(2*pi*f*time)
.ends
P1 p pos_sine
M1 p mass M=3
.output F = P1.port.f
.output v = M1.v
.tran step=1e-4 stop=0.2
""")
    red = build_system(net).diagnostics.index_reduction
    assert dict(red.differentiated)["P1.e2"] == 2
    assert int(build_system(net).layout.is_state.sum()) == 0
    w = 2 * np.pi * 5
    for backend in ("numpy", "numba"):
        r = run(net, backend)
        t = r["time"]
        # the mass takes M·a, so the source takes -M·a
        assert np.max(np.abs(r["F"] - 3 * 0.1 * w * w * np.sin(w * t))) < 1e-12 * 3 * 0.1 * w * w
        assert np.max(np.abs(r["v"] - 0.1 * w * np.cos(w * t))) < 1e-12 * 0.1 * w


def test_a_hidden_constraint_two_inductors_through_a_parallel_rc(tmp_path):
    """L1 - (R || C) - L2: no relation says L1.i = L2.i, the two junction laws do together.
    The combination is found numerically, differentiated, and L2 becomes algebraic; the net
    equals one inductor L1 + L2 in series with the R || C (to rounding)."""
    tied = net_of(tmp_path, HIDDEN_CONSTRAINT.format(inductors=HIDDEN_INDUCTORS), "tied.cir")
    hand = net_of(tmp_path, HIDDEN_CONSTRAINT.format(
        inductors="L1 n1 n2 inductor L=1.22m\nW0 n3 gnd resistor R=0"), "hand.cir")
    s = build_system(tied)
    assert s.diagnostics.index_reduction.combined, "the combination of junction laws was not found"
    assert int(s.layout.is_state.sum()) == 2  # one inductor current and the capacitor voltage
    a, b = run(tied), run(hand)
    for col in ("i", "vc"):
        assert np.max(np.abs(a[col] - b[col])) < 1e-9 * np.max(np.abs(b[col]))


# ---------------------------------------------------------------------------------------------
# tied initial values

def test_tied_initial_values_are_projected_and_named(tmp_path):
    """C1 = 1 uF at 0 V beside C2 = 3 uF at 5 V: the charge is shared, 15 uC / 4 uF = 3.75 V,
    with a warning naming both states and the lines that gave their values."""
    net = net_of(tmp_path, """
C1 a gnd capacitor C=1u
C2 a gnd capacitor C=3u v0=5
R1 a gnd resistor R=1k
G0 gnd ground
.output v = a.v
.tran step=1u stop=1m
""")
    r = run(net)
    assert r["v"][0] == pytest.approx(3.75, rel=1e-12)
    # then one 4 uF capacitor into 1 kohm: trapezoidal error (h/τ)²/12 relative, 5e-9
    assert np.max(np.abs(r["v"] - 3.75 * np.exp(-r["time"] / 4e-3))) < 1e-8 * 3.75
    (w,) = r.meta["warnings"]
    assert "C1.v = 0" in w and "C2.v = 5" in w and "sys.cir:6" in w and "3.75" in w


def test_gear_initial_values_share_the_momentum_through_the_ratio(tmp_path):
    """Ja (input) at wa0, Jb (output) at wb0 across an ideal gear of ratio N: the impulsive
    coupling keeps N·Ja·wa + Jb·wb, so wb = (N·Ja·wa0 + Jb·wb0)/(N²·Ja + Jb), wa = N·wb."""
    N, Ja, Jb, wa0, wb0 = 4.0, 0.5, 8.0, 20.0, 1.0
    net = net_of(tmp_path, f"""
Ja a inertia J={Ja} w0={wa0}
G1 a b gear N={N} eta=1
Jb b inertia J={Jb} w0={wb0}
.output wa = Ja.w
.output wb = Jb.w
.tran step=1m stop=0.01
""")
    r = run(net)
    wb = (N * Ja * wa0 + Jb * wb0) / (N * N * Ja + Jb)
    assert r["wb"][0] == pytest.approx(wb, rel=1e-12)
    assert r["wa"][0] == pytest.approx(N * wb, rel=1e-12)
    assert r.meta["warnings"] and "Ja.w" in r.meta["warnings"][0]


# ---------------------------------------------------------------------------------------------
# per marking: an ideal switch between two capacitors

SWITCHED = """
.include "signals.cir"
.component sw_ideal (p n : electrical, ctrl : signal in)
  .mode on off = off
  .fire off -> on when ctrl > 0.5
  .fire on -> off when ctrl <= 0.5
  .in on: p.v = n.v
  .in off: p.i = 0
  n.i = -p.i
.ends
.component ctl (y : signal out)
  y = if(time >= 1m, if(time < 2m, 1, 0), 0)
.ends
K1 k ctl
C1 a gnd capacitor C=1u v0=10
C2 b gnd capacitor C=3u
R1 a gnd resistor R=1k
R2 b gnd resistor R=2k
S1 a b k sw_ideal
G0 gnd ground
.output va = a.v
.output vb = b.v
.tran step=1u stop=3m interval=10u
"""


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_closing_a_switch_between_capacitors_changes_the_index(tmp_path, backend):
    """Open: two states.  At 1 ms the switch closes: one state, the charge shared at the
    closing, then one 4 uF capacitor into 1k || 2k.  At 2 ms it opens: two states again, each
    decaying into its own resistor.  Trapezoidal error of each stretch: (h/τ)²/12 per unit
    time constant, about 1e-7 relative here; tolerance 1e-6 of 10 V."""
    net = net_of(tmp_path, SWITCHED)
    marks, more = reachable_markings(net)
    assert not more and len(marks) == 2
    reports = [r for r, _ in index_analysis(net, markings=marks)]
    assert [r.changed for r in reports] == [False, True]
    assert reports[1].demoted == ("C1.v",)
    r = run(net, backend)
    t, va, vb = r["time"], r["va"], r["vb"]
    assert r.meta["restructures"] == 2 and r.meta["restructured_at"] == pytest.approx([1e-3, 2e-3])
    tau1, tau2 = 1e3 * 1e-6, 2e3 * 3e-6
    before = t < 1e-3
    assert np.allclose(va[before], 10 * np.exp(-t[before] / tau1), atol=1e-6 * 10)
    assert np.allclose(vb[before], 0, atol=1e-12)
    v1 = 10 * np.exp(-1e-3 / tau1)
    shared = (1e-6 * v1) / 4e-6
    tau = (1e3 * 2e3 / 3e3) * 4e-6
    on = (t >= 1e-3) & (t < 2e-3)
    assert va[on][0] == pytest.approx(shared, rel=1e-6)
    assert np.allclose(va[on], shared * np.exp(-(t[on] - 1e-3) / tau), atol=1e-6 * 10)
    assert np.allclose(va[on], vb[on], rtol=0, atol=1e-12 * 10)
    after = t > 2e-3
    v2 = shared * np.exp(-1e-3 / tau)
    assert np.allclose(va[after], v2 * np.exp(-(t[after] - 2e-3) / tau1), atol=1e-6 * 10)
    assert np.allclose(vb[after], v2 * np.exp(-(t[after] - 2e-3) / tau2), atol=1e-6 * 10)


# ---------------------------------------------------------------------------------------------
# what is truly singular: named, before any run

SINGULAR = {
    # a cut of current sources: 1 A in, 0.3 A out of the same pair of nodes
    "current_cut": ("IS gnd top isource I=1\nR1 top n1 resistor R=1\nR2 top n1 resistor R=2.2\n"
                    "XI n1 gnd isource I=0.3\n"
                    "G0 gnd ground\n.output v = top.v\n.tran step=1u stop=1m\n",
                    "contradict each other", ("top.kcl", "n1.kcl")),
    # a torque into a gear that drives nothing: no speed satisfies it
    "torque_into_nothing": ("T1 s0 torque_source T=1\nX1 s0 s1 gear N=2 eta=0.9\n"
                            ".output w = s0.w\n.tran step=1m stop=0.1\n",
                            "singular system", ("s0.w",)),
}


@pytest.mark.parametrize("case", sorted(SINGULAR))
def test_singular_nets_are_named_by_check_and_run(tmp_path, case):
    text, what, names = SINGULAR[case]
    net = net_of(tmp_path, text)
    with pytest.raises(RunError) as exc:
        run(net)
    msg = exc.value.render()
    assert what in msg and "numerically dependent" not in msg
    for nm in names:
        assert nm in msg
    res = CliRunner().invoke(main, ["check", str(tmp_path / "sys.cir")])
    assert res.exit_code == 1 and what in res.output and "Traceback" not in res.output


# ---------------------------------------------------------------------------------------------
# the command line

def test_compile_explain_and_check(tmp_path):
    (tmp_path / "sw.cir").write_text(HEAD + SWITCHED, encoding="utf-8")
    res = CliRunner().invoke(main, ["compile", str(tmp_path / "sw.cir"), "-o",
                                    str(tmp_path / "sw.net"), "--explain"])
    assert res.exit_code == 0, res.output
    out = res.output
    assert "index reduction in the marking S1.on" in out
    assert "state made algebraic: C1.v" in out
    assert re.search(r"differentiated once: S1\.e\d", out)
    assert "1 of the 2 markings shown need no index reduction" in out
    (tmp_path / "par.cir").write_text(HEAD + PARALLEL, encoding="utf-8")
    res = CliRunner().invoke(main, ["check", str(tmp_path / "par.cir")])
    assert res.exit_code == 0 and "index reduced: 2 relation(s) differentiated" in res.output


# ---------------------------------------------------------------------------------------------
# the paper's EV with the rotor inertia on the motor and the wheel inertia on the wheel

def test_paper_ev_with_split_inertias_equals_the_lumped_one(tmp_path):
    """ev4wd_paper.cir lumps J = Jw + Jm into each wheel; written as the physics is (Jm on each
    pmsm_abc, Jw on each wheel) the reduction ties each motor's speed to its wheel's.  Over the
    first 12 s (through the turn), with Newton tolerances of 1e-10: the states (vx, vy, r, X,
    Y, psi, w1..w4) within 1e-9 of their peak (measured: 8e-11), every column within 1e-7
    (measured: 1.8e-8 on P_batt, a sum of products of phase currents and voltages).  At the
    default tolerance 1e-8 the two formulations' Newton iterations stop at different points
    (8e-6 of P_batt's peak)."""
    src = (NETLISTS / "ev4wd_paper.cir").read_text(encoding="utf-8")
    split = re.sub(r"(M\d \S+ \S+ \S+ \S+ \S+ pmsm_abc)", r"\1 Jm=Jm", src).replace("J=Jw+Jm", "J=Jw")
    assert split.count("Jm=Jm") == 4 and "J=Jw+Jm" not in split
    (tmp_path / "split.cir").write_text(split, encoding="utf-8")
    lumped = compile_file(NETLISTS / "ev4wd_paper.cir").net
    net = compile_file(tmp_path / "split.cir", [NETLISTS]).net
    s = build_system(net, backend="numba")
    assert len(s.diagnostics.index_reduction.demoted) == 4
    assert int(s.layout.is_state.sum()) == int(build_system(lumped, backend="numba").layout.is_state.sum())
    a = run(lumped, "numba", stop=12, rtol=1e-10, atol=1e-10)
    b = run(net, "numba", stop=12, rtol=1e-10, atol=1e-10)
    states = ("vx", "vy", "r", "X", "Y", "psi", "w1", "w2", "w3", "w4")
    for col in a.names:
        if col == "time":
            continue
        peak = max(np.max(np.abs(a[col])), 1e-300)
        err = np.max(np.abs(a[col] - b[col])) / peak
        assert err < (1e-9 if col in states else 1e-7), (col, err)
