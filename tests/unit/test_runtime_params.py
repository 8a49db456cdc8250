"""Run-time parameters (issue 15, stepping/build.py, reduction/params.py): one build of a net
serves every value of a parameter that keeps the build's decisions, and gives the numbers of a
build made for that value, to the bit; a value that breaks a decision is refused by ``bind``
(naming the parameter and the decision) and built again by ``simulate``.

The comparisons are bit for bit (``np.array_equal`` of the bits: every number of a bound system is
its tree's value, computed by the same float operations as the folding of a fresh build)."""

from __future__ import annotations

import numpy as np
import pytest

from eleves_cir.codegen import llvm as llvmgen
from eleves_cir.compiler.passes import compile_file
from eleves_cir.language import expr as E
from eleves_cir.net import Net, load_net
from eleves_cir.stepping import build as B
from eleves_cir.stepping.solver import build_system, param_values, run_options, simulate

from ..circuits import HIDDEN_CONSTRAINT, HIDDEN_INDUCTORS
from ..conftest import EXAMPLES, NETLISTS

ELEC = '.include "electrical.cir"\n'


def compile_text(tmp_path, name: str, text: str) -> Net:
    p = tmp_path / f"{name}.cir"
    p.write_text(text, encoding="utf-8")
    return compile_file(p).net


def bits(a) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, float)).view(np.int64)


def assert_same_run(a, b, what: str) -> None:
    assert a.names == b.names, what
    for c in a.names:
        assert np.array_equal(bits(a[c]), bits(b[c])), f"{what}: column {c} differs"
    assert a.meta["newton_iterations"] == b.meta["newton_iterations"], what


def parallel_rc(tmp_path) -> Net:
    """A 10 V step through R into 470 µF beside 10 µF: the index reduction keeps one state (the
    larger capacitor's voltage), the smaller one's derivative a dummy."""
    return compile_text(tmp_path, "parallel", ELEC + """V1 in gnd vstep V0=0 V1=10
R1 in a resistor R=100
C1 a gnd capacitor C=470u
C2 a gnd capacitor C=10u
G0 gnd ground
.output v = a.v
.output i1 = C1.p.i
.output i2 = C2.p.i
.tran step=1e-4 stop=0.05
""")


# (net, overrides, stop of the numba run [s]; the numpy run takes a tenth)
PAPER = "ev4wd_paper.net"
CASES = [
    (PAPER, {"Mv": 1300.0}, 0.3),            # the vehicle's mass
    (PAPER, {"M1.Rs": 0.035}, 0.3),         # a resistance: motor 1's stator
    (PAPER, {"Kc": 14.0}, 0.3),             # a gain: the inverters' current controllers
    ("examples/rc_step.net", {"R1.R": 2200.0, "V": 12.0}, None),
    ("examples/rlc_series.net", None, None),  # filled below: every parameter moved by 7 %
    ("parallel", {"R1.R": 150.0, "C1.C": 400e-6}, None),
]


def hidden_constraint(tmp_path) -> Net:
    """L1 - (R || C) - L2 (tests/circuits.py): a constraint no single relation states."""
    return compile_text(tmp_path, "hidden",
                        ELEC + HIDDEN_CONSTRAINT.format(inductors=HIDDEN_INDUCTORS))


def _net(name: str, tmp_path) -> Net:
    if name == "parallel":
        return parallel_rc(tmp_path)
    if name == "hidden":
        return hidden_constraint(tmp_path)
    return load_net(NETLISTS / name)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("name,over,stop", CASES)
def test_a_reused_build_equals_a_fresh_build_to_the_bit(name, over, stop, backend, tmp_path):
    net = _net(name, tmp_path)
    if over is None:
        over = {p: v * 1.07 for p, v in param_values(net).items() if v}
    if stop is None:
        stop = net.analysis_dict["stop"]
    opts = run_options(net, stop=stop if backend == "numba" else stop / 10, backend=backend)
    B.clear()
    nominal = simulate(net, options=opts)
    assert nominal.meta["build"]["reused"] is False
    reused = simulate(net, over, options=opts)
    assert reused.meta["build"]["reused"] is True, reused.meta["build"]
    fresh = simulate(net, over, options=opts, system=build_system(net, over, backend))
    assert_same_run(reused, fresh, f"{name} {over}")
    # and the value did change the run
    col = reused.names[1]
    assert not np.array_equal(reused[col], nominal[col])


def test_index_reduction_replays_its_choice_of_states(tmp_path):
    """The dummy derivative is the smaller capacitor's: a new C1 that stays the larger reuses
    the build; one that makes C1 the smaller is refused by bind, naming the choice."""
    net = parallel_rc(tmp_path)
    prep = B.prepare(net)
    assert "der(C2.v)" in prep.index_report.dummies
    B.bind(prep, {"C1.C": 100e-6})
    with pytest.raises(B.Rebuild) as err:
        B.bind(prep, {"C1.C": 5e-6})
    msg = str(err.value)
    assert "the dummy derivatives der(C2.v)" in msg and "C1.C = 5e-06 (built for 0.00047)" in msg
    # simulate builds it again: then C1 is the dummy
    B.clear()
    opts = run_options(net, backend="numpy")
    simulate(net, options=opts)
    r = simulate(net, {"C1.C": 5e-6}, options=opts)
    assert r.meta["build"]["reused"] is False
    assert "dummy derivatives" in r.meta["build"]["rebuilt_because"]
    assert "der(C1.v)" in r.meta["index_reduction"]["dummies"]
    fresh = simulate(net, {"C1.C": 5e-6}, options=opts,
                     system=build_system(net, {"C1.C": 5e-6}, "numpy"))
    assert_same_run(r, fresh, "C1 = 5 µF")


# ---------------------------------------------------------------------------------------------
# structural parameters: a rebuild, or a refusal naming the parameter and the decision

def test_a_zero_rotor_inertia_is_structural(tmp_path):
    """dc_motor's rotor inertia Jm = 0 removes the rotor speed's derivative (the shaft's
    inertia J1 holds it): any other value is another structure (two inertias on one shaft, which
    the index reduction ties)."""
    net = load_net(EXAMPLES / "dc_motor.net")
    prep = B.prepare(net, backend="numba")
    assert "M1.Jm" in prep.structural
    assert "M1.Jm" in prep.decisions.reasons()
    with pytest.raises(B.Rebuild) as err:
        B.bind(prep, {"M1.Jm": 1e-4})
    msg = str(err.value)
    assert "M1.Jm = 0.0001 (built for 0)" in msg and "(a term folded away)" in msg
    B.clear()
    opts = run_options(net, stop=0.05, backend="numba")
    nominal = simulate(net, options=opts)
    r = simulate(net, {"M1.Jm": 1e-4}, options=opts)
    assert r.meta["build"]["reused"] is False and "M1.Jm" in r.meta["build"]["rebuilt_because"]
    # the rotor's inertia beside J1 on one shaft: now a reduction ties them
    assert "index_reduction" not in nominal.meta and "index_reduction" in r.meta
    fresh = simulate(net, {"M1.Jm": 1e-4}, options=opts,
                     system=build_system(net, {"M1.Jm": 1e-4}, "numba"))
    assert_same_run(r, fresh, "Jm = 1e-4")


def test_a_choice_by_magnitude_is_replayed(tmp_path):
    """The damper's relation tau = B·w is solved for tau, the larger coefficient (1 against
    B = 1e-4): B = 0.5 keeps that choice, B = 2 flips it."""
    net = load_net(EXAMPLES / "dc_motor.net")
    prep = B.prepare(net)
    assert "B1.B" in prep.conditional and "B1.B" not in prep.structural
    B.bind(prep, {"B1.B": 0.5})
    with pytest.raises(B.Rebuild) as err:
        B.bind(prep, {"B1.B": 2.0})
    assert "'B1.flange.tau' is solved for, of the largest coefficient" in str(err.value)
    assert "B1.B = 2 (built for 0.0001)" in str(err.value)


def test_a_coefficient_made_zero_is_refused(tmp_path):
    """R = 0 would make the resistor's coefficient zero, which a fresh build drops: the build
    for R = 1 kΩ does not serve it."""
    net = load_net(EXAMPLES / "rc_step.net")
    prep = B.prepare(net)
    with pytest.raises(B.Rebuild) as err:
        B.bind(prep, {"R1.R": 0.0})
    assert "R1.R = 0 (built for 1000)" in str(err.value) and "(a term kept)" in str(err.value)


def test_paper_ev_structural_parameters_are_those_of_special_values():
    """What the paper EV's build says of its parameters: the zero rotor inertias, the road's
    zero slope, the Burckhardt tyre's D = 1, the steering ramp's start value 0 and length 1 s
    (folded away); the mass, the resistances, the gains are conditional (a new build only for a
    value that crosses a limit)."""
    prep = B.prepare(load_net(NETLISTS / PAPER), backend="numba")
    assert prep.structural == {"M1.Jm", "M2.Jm", "M3.Jm", "M4.Jm", "VEH.alphap", "W1.D", "W2.D",
                               "W3.D", "W4.D", "STEER.y0", "STEER.t0", "STEER.t1"}
    for p in ("Mv", "Fz", "Kc", "M1.Rs", "Eb", "Jw", "Rw"):
        assert p in prep.conditional, p


# ---------------------------------------------------------------------------------------------
# no code is generated for a new value

@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_a_new_mass_generates_no_code(backend):
    net = load_net(NETLISTS / PAPER)
    opts = run_options(net, stop=0.05 if backend == "numba" else 0.005, backend=backend)
    B.clear()
    simulate(net, options=opts)
    before = dict(B.counters), dict(llvmgen.stats)
    for mv in (1200.0, 1400.0, 1700.0):
        r = simulate(net, {"Mv": mv}, options=opts)
        assert r.meta["build"]["reused"] is True
    assert B.counters["prepared"] == before[0]["prepared"]
    assert B.counters["bound"] == before[0]["bound"] + 3
    assert llvmgen.stats["compiled"] == before[1]["compiled"]


# ---------------------------------------------------------------------------------------------
# the nominal values: the numbers of a net whose parameters are literals

def _literal(net: Net) -> Net:
    """The same net with every parameter replaced by its value (the numbers as the solver
    wrote them into the code before parameters were run-time values)."""
    import dataclasses
    pv = param_values(net)

    def lit(e):
        return None if e is None else E.substitute(e, lambda s: E.Num(pv[s.name]) if s.name in pv else None)
    return dataclasses.replace(
        net, params=(),
        places=tuple(dataclasses.replace(p, init=lit(p.init)) for p in net.places),
        transitions=tuple(dataclasses.replace(t, nonlinear=lit(t.nonlinear), source=lit(t.source))
                          for t in net.transitions),
        arcs=tuple(dataclasses.replace(a, weight=lit(a.weight)) for a in net.arcs),
        events=tuple(dataclasses.replace(ev, guard=lit(ev.guard)) for ev in net.events),
        outputs=tuple(dataclasses.replace(o, expr=lit(o.expr)) for o in net.outputs))


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("name", ["ev4wd_paper.net", "examples/dc_motor.net",
                                  "examples/hysteresis_rl.net", "examples/buck_switched.net",
                                  "examples/validation/vehicle_turn.net", "parallel"])
def test_run_time_numbers_give_the_numbers_of_literals(name, backend, tmp_path):
    net = _net(name, tmp_path)
    lit = _literal(net)
    a, b = build_system(net, backend=backend), build_system(lit, backend=backend)
    assert a.diagnostics.build["runtime_numbers"] > 0
    assert b.diagnostics.build["runtime_numbers"] == 0
    for m in ("G", "D", "init"):
        assert np.array_equal(bits(getattr(a.matrices, m)), bits(getattr(b.matrices, m))), m
    step = net.analysis_dict["step"]
    opts = run_options(net, stop=(400 if backend == "numba" else 40) * step, backend=backend)
    assert_same_run(simulate(net, options=opts, system=a), simulate(lit, options=opts, system=b),
                    name)


# ---------------------------------------------------------------------------------------------
# every parameter of small nets, one at a time: bound or built again, never different

def _outputs(s, seed: int) -> list:
    """The generated functions of a system at a few points near its start."""
    rng = np.random.default_rng(seed)
    lay, f = s.layout, s.functions
    sizes = {"f_src": len(lay.transition_names), "f_nl": len(lay.transition_names),
             "f_jac": len(lay.jac_rows), "f_guard": len(lay.event_names),
             "f_out": len(lay.output_names), "f_all": len(lay.all_names),
             "f_res": 2 * len(lay.transition_names)}
    out = []
    for _ in range(3):
        x = np.ascontiguousarray(s.matrices.init + 3 * rng.normal(size=s.n)) if s.n else np.zeros(1)
        t = float(rng.uniform(0, 1e-3))
        for name, size in sizes.items():
            fn = getattr(f, name)
            if fn is None:
                continue
            try:
                with np.errstate(all="ignore"):
                    out.append(bits(fn(x, t, np.zeros(max(size, 1))).copy()))
            except (ArithmeticError, ValueError) as exc:
                out.append(type(exc).__name__)
    return out


def _prepared(net: Net, backend: str) -> B.Prepared:
    prep = B.prepare(net, backend=backend)
    try:
        B.bind(prep)
    except B.Rebuild as exc:
        assert exc.numeric
        prep = B.prepare(net, backend=backend, numeric=True)
    return prep


@pytest.mark.parametrize("name,backend", [
    ("examples/rc_step.net", "numpy"), ("examples/rlc_series.net", "numpy"),
    ("examples/dc_motor.net", "numpy"), ("examples/buck_avg.net", "numpy"),
    ("examples/hysteresis_rl.net", "numpy"), ("examples/validation/wheel_spinup.net", "numpy"),
    ("cap_across_sine", "numpy"), ("parallel", "numpy"), ("hidden", "numpy"),
    ("examples/dc_motor.net", "numba"), ("parallel", "numba")])
def test_every_parameter_moved_alone_binds_or_builds_again(name, backend, tmp_path):
    """Each parameter moved by 13 % (0.1 from zero): a bind gives the system of a fresh build
    (G, D, the start, the warnings, every generated function at three points, bit for bit), or
    is refused for a decision the value breaks.  cap_across_sine: a capacitor across a sine
    source, whose declared initial value the projection moves (a warning)."""
    if name == "cap_across_sine":
        net = compile_file(NETLISTS.parent / "tests" / "validation" / "circuits" / f"{name}.cir").net
    else:
        net = _net(name, tmp_path)
    prep = _prepared(net, backend)
    bound = refused = 0
    for p, v in sorted(param_values(net).items()):
        over = {p: v * 1.13 if v else 0.1}
        try:
            a = B.bind(prep, over)
        except B.Rebuild as exc:
            assert p in str(exc), (p, str(exc))
            refused += 1
            continue
        b = build_system(net, over, backend)
        for m in ("G", "D", "init"):
            assert np.array_equal(bits(getattr(a.matrices, m)), bits(getattr(b.matrices, m))), (p, m)
        assert a.layout.names == b.layout.names, p
        assert a.diagnostics.warnings == b.diagnostics.warnings, p
        for x, y in zip(_outputs(a, 7), _outputs(b, 7)):
            assert (x == y) if isinstance(x, str) else np.array_equal(x, y), p
        bound += 1
    assert bound > 0


def test_a_hidden_constraint_fixes_the_values_it_was_computed_from(tmp_path):
    """The weights of the combination are a null space of the initialisation's Jacobian: the
    parameters of the relations it combines are structural, the source's frequency is not."""
    net = hidden_constraint(tmp_path)
    prep = _prepared(net, "numpy")
    assert prep.numeric and prep.index_report.combined
    assert {"L1.L", "L2.L", "R2.R", "C1.C"} <= prep.structural
    reason = prep.decisions.reasons()["L2.L"]
    assert "a combination of" in reason and "null space" in reason
    with pytest.raises(B.Rebuild):
        B.bind(prep, {"L2.L": 0.3e-3})
    B.bind(prep, {"V1.f": 3e3})


def test_the_generated_lu_reads_run_time_numbers():
    """Over the whole cycle the kernel's factorisation becomes generated code (from step 10,000
    here); its G and D entries that depend on parameters are run-time numbers of that code too:
    a reused build steps to the bit as a fresh one, both with a generated LU."""
    net = load_net(NETLISTS / PAPER)
    opts = run_options(net, backend="numba")
    B.clear()
    simulate(net, options=run_options(net, stop=0.01, backend="numba"))
    reused = simulate(net, {"Mv": 1300.0}, options=opts)
    assert reused.meta["build"]["reused"] is True
    fresh = simulate(net, {"Mv": 1300.0}, options=opts,
                     system=build_system(net, {"Mv": 1300.0}, "numba"))
    assert reused.meta["generated_lu_from_step"] is not None
    assert fresh.meta["generated_lu_from_step"] is not None
    assert_same_run(reused, fresh, "Mv = 1300, 35 s")


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_restructured_run_binds_each_markings_build(tmp_path, backend):
    """A switch closes between two capacitors at 1 ms and opens at 2 ms: each marking has its
    build (the index reduction of the closed switch ties the capacitors), the states are
    projected at the closing (the charge shared, C-weighted).  With other capacitances and
    initial voltage, the kept builds of both markings are bound: the run is the one of fresh
    builds for those values, to the bit."""
    from .test_index import SWITCHED, net_of
    net = net_of(tmp_path, SWITCHED)
    opts = run_options(net, backend=backend)
    over = {"C2.C": 2e-6, "C1.v0": 8.0}
    B.clear()
    fresh = simulate(net, over, options=opts)
    assert fresh.meta["restructures"] == 2 and fresh.meta["build"]["reused"] is False
    B.clear()
    simulate(net, options=opts)
    before = B.counters["prepared"]
    reused = simulate(net, over, options=opts)
    assert B.counters["prepared"] == before  # both markings' builds served the new values
    assert reused.meta["restructures"] == 2 and reused.meta["build"]["reused"] is True
    assert_same_run(reused, fresh, "switched capacitors")
