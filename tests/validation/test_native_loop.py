"""The native stepping loop (stepping/native.py, native_loop.py) against the Python reference
(numpy backend: the same discrete equations, full Newton and scipy's LU) and the compiled kernel,
on every netlist of the repository it steps, and on nets where it must hand over to the kernel.

Tolerance: a column of the native run within 1e-7 of its scale (the largest |value| of the
reference's column, at least 1) of the reference: Newton stops both at 1e-8 (atol and rtol), and
the two differ only by where each Newton stops and by the LU's rounding (measured: 1e-13 of the
scale or less on these nets)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from eleves_cir.compiler import compile_file
from eleves_cir.errors import UsageError
from eleves_cir.stepping import native as N
from eleves_cir.stepping.solver import _NativeRun, build_system, run_options, simulate

from ..circuits import DEXP
from ..conftest import EXAMPLES, NETLISTS
from ..tables import assert_columns_close

TOL = 1e-7
# each netlist the native loop steps, over its first steps (the whole short ones)
NETS = sorted(p for p in NETLISTS.rglob("*.cir") if "lib" not in p.parts)


def _compare(a, ref, tol=TOL):
    assert_columns_close(a, ref, tol)


def _eligible(path):
    net = compile_file(path).net
    s = build_system(net, None, "numba", reuse=True)
    act = s.active(s.layout.marking0)
    return net, N.eligible(s, int(act.sum()) if act.all() else -1)


@pytest.mark.parametrize("path", NETS, ids=lambda p: p.stem)
def test_native_loop_matches_the_reference(path):
    net, why = _eligible(path)
    if why is not None:
        pytest.skip(f"not for the native loop: {why}")
    a = net.analysis_dict
    stop = min(a["stop"], 2000 * a["step"])  # the first 2000 steps (the whole short nets)
    nat = simulate(net, options=run_options(net, backend="native", stop=stop))
    ref = simulate(net, options=run_options(net, backend="numpy", stop=stop))
    assert nat.meta["stepping"] == "native loop" and nat.meta["backend"] == "native"
    assert nat.meta["complete"] and "native_loop" not in nat.meta
    _compare(nat, ref)
    # the same Newton, the same number of solves (to a few where a stop lands on the rounding)
    assert abs(nat.meta["newton_iterations"] - ref.meta["newton_iterations"]) <= max(
        2, 0.01 * ref.meta["newton_iterations"])


def test_rc_step_against_the_analytic_solution():
    """vc = 10·(1 - exp(-t/τ)), τ = 1 ms, 1 µs steps: the trapezoidal rule's error is
    h²/12·|v'''|·t ≤ (1e-6)²/12 · 10/τ³ · τ ≈ 8e-7 V at most; measured 3.1e-7 V."""
    net = compile_file(EXAMPLES / "rc_step.cir").net
    r = simulate(net, options=run_options(net, backend="auto"))
    assert r.meta["stepping"] == "native loop"
    t = r["time"]
    err = float(np.max(np.abs(r["vc"] - 10.0 * (1.0 - np.exp(-t / 1e-3)))))
    assert err < 8.4e-7
    assert 1e-8 < err  # (the rule's own error, not a copy of the answer)


def test_the_steps_do_not_depend_on_the_chunks(monkeypatch):
    net = compile_file(EXAMPLES / "validation" / "vehicle_coast_wheels.cir").net
    opts = run_options(net, backend="native")
    a = simulate(net, options=opts)
    monkeypatch.setattr(_NativeRun, "FIRST_CHUNK", 7)
    monkeypatch.setattr(_NativeRun, "CHUNK_SECONDS", 1e-9)
    b = simulate(net, options=opts)
    for c in a.names:
        np.testing.assert_array_equal(a[c], b[c])


def test_a_shorter_last_step_and_an_output_interval():
    """A stop time that is not a whole number of steps ends on a shorter last step, sampled at
    the stop time; an interval samples every k steps and the end: as the reference does."""
    net = compile_file(EXAMPLES / "rlc_series.cir").net
    opts = dict(step=3e-6, stop=5e-3, interval=1e-4)
    nat = simulate(net, options=run_options(net, backend="native", **opts))
    ref = simulate(net, options=run_options(net, backend="numpy", **opts))
    assert nat["time"][-1] == 5e-3 and nat.meta["last_step"] < 3e-6
    _compare(nat, ref)


DIODE_RC = DEXP + """.include "electrical.cir"
V1 s 0 vsine VA=10 f=50
Rs s a resistor R=1
D1 a k dexp
Rl k 0 resistor R=100
Cl k 0 capacitor C=100u
.output vk = k.v
.tran step={step} stop=40m
"""


def _netlist(tmp_path, text, name="net.cir"):
    p = tmp_path / name
    p.write_text(text)
    return compile_file(p).net


def test_a_nonlinear_net_against_the_reference(tmp_path):
    """A half-wave rectifier of an exponential diode into an RC load, at 10 µs steps."""
    net = _netlist(tmp_path, DIODE_RC.format(step="10u"))
    nat = simulate(net, options=run_options(net, backend="native"))
    ref = simulate(net, options=run_options(net, backend="numpy"))
    assert nat.meta["stepping"] == "native loop"
    _compare(nat, ref)
    assert 8.0 < float(np.max(nat["vk"])) < 10.0  # charged to the peak, less the diode's drop


def test_what_the_native_loop_cannot_do_goes_to_the_kernel(tmp_path):
    """At 1 ms steps the rectifier's full-step Newton fails (an iterate far forward on the
    exponential): the native loop hands the net over, and the kernel runs it from the start, with
    its sub-steps; the result is the kernel's, to the bit, and says so."""
    net = _netlist(tmp_path, DIODE_RC.format(step="1m"))
    auto = simulate(net, options=run_options(net, backend="auto"))
    kern = simulate(net, options=run_options(net, backend="numba"))
    assert "native_loop" in auto.meta and "left the net to the kernel" in auto.meta["native_loop"]
    assert auto.meta["stepping"] == "compiled kernel"
    for c in kern.names:
        np.testing.assert_array_equal(auto[c], kern[c])


def test_an_ill_conditioned_linear_net_is_right(tmp_path):
    """1e15 Ω beside 1 mΩ, 1e-18 F and 1 nH in a linear net: the native loop's factors are
    within GROWTH_VERIFY, and its inductor current settles at 10 V / 1 mΩ as the reference's."""
    net = _netlist(tmp_path, """.include "electrical.cir"
V1 a gnd vstep V1=10
R1 a b resistor R=1m
R2 b gnd resistor R=1e15
R3 b c resistor R=1e15
C1 c gnd capacitor C=1e-18
L1 b gnd inductor L=1e-9
G0 gnd ground
.output iL = L1.i
.tran step=1u stop=100u
""")
    r = simulate(net, options=run_options(net, backend="auto"))
    ref = simulate(net, options=run_options(net, backend="numpy"))
    assert r.meta["stepping"] == "native loop" and r.meta["complete"]
    assert r["iL"][-1] == pytest.approx(1e4, rel=1e-12)
    _compare(r, ref, tol=1e-12)


def test_grown_factors_go_to_the_kernel(tmp_path):
    """A shaft of 1e15 N·m/rad between inertias of 1e3 and 1e-3 kg·m² (tests/validation/
    test_ill_conditioned.py's stiffest): a Newton iteration's factors grow beyond GROWTH_MAX on
    the equilibrated scale, where the kernel finds its row order again on the row-equilibrated
    matrix; the native loop hands the net over, and the result is the kernel's, to the bit."""
    from .test_ill_conditioned import SHAFT, _compile
    c = _compile(tmp_path, "shaft", SHAFT + """T1 a torque_source T=1
M1 a inertia J=1e3
S1 a b shaft K=1e15 B=1e6
M2 b inertia J=1e-3
.output w1 = M1.w
.output w2 = M2.w
.tran step=1e-4 stop=0.02
""")
    auto = simulate(c.net, options=run_options(c.net, backend="auto"))
    kern = simulate(c.net, options=run_options(c.net, backend="numba"))
    assert "grew beyond" in auto.meta["native_loop"] and auto.meta["stepping"] == "compiled kernel"
    for col in kern.names:
        np.testing.assert_array_equal(auto[col], kern[col])
    t = auto["time"]
    assert np.allclose(auto["w1"], t / (1e3 + 1e-3), rtol=1e-6, atol=1e-9)  # one body


def test_auto_weighs_the_run_length():
    """auto: the native loop for a short run of the paper EV (its cost model under the budget),
    the kernel for the whole 35 s (the native loop's full Newton would take seconds)."""
    net = compile_file(NETLISTS / "ev4wd_paper.cir").net
    s = build_system(net, None, "numba", reuse=True)
    from eleves_cir.stepping.solver import _native_why
    assert _native_why(s, run_options(net, backend="auto", stop=0.1)) is None
    why = _native_why(s, run_options(net, backend="auto"))
    assert why is not None and "would take the native loop" in why
    assert N.predicted_seconds(s.n, len(s.layout.jac_rows), True, 350_000) > N.NATIVE_BUDGET_S


def test_native_refuses_a_net_with_events():
    net = compile_file(EXAMPLES / "hysteresis_rl.cir").net
    with pytest.raises(UsageError, match="native cannot step this net: it has events"):
        simulate(net, options=run_options(net, backend="native"))
    r = simulate(net, options=run_options(net, backend="auto", stop=1e-4))
    assert r.meta["stepping"] == "compiled kernel"


def test_the_loop_ir_declares_only_what_loads_without_numba(monkeypatch):
    text, names = N.loop_ir()
    declared = {s for s in N._declared(text) if not s.startswith("llvm.")}
    assert declared <= N._WRAPPER_SYMBOLS | N._C_MATH
    assert not declared & set(N._TRAPS)  # defined as traps
    assert set(names) == {"step", "rows"}
    # an IR with a symbol of numba's runtime is refused where it is made
    monkeypatch.setattr(N, "_WRAPPER_SYMBOLS", set())
    with pytest.raises(N.NativeLoopError, match="cannot load without numba"):
        N.make_ir()


def test_a_damaged_ir_entry_is_made_again(tmp_path, monkeypatch):
    monkeypatch.setenv("ELEVES_CACHE", str(tmp_path))
    monkeypatch.setattr(N, "SHIPPED", tmp_path / "none.ll")  # (a wheel build's, in this tree)
    said = []
    text, names = N.loop_ir(said.append)
    assert said == [N.BEFORE]
    entry = next((tmp_path / "native-loop").glob("*.ll"))
    entry.write_bytes(b"\xff\xfe damaged")
    said.clear()
    again = N.loop_ir(said.append)
    assert said == [N.BEFORE] and set(again[1]) == {"step", "rows"}
    said.clear()
    assert N.loop_ir(said.append) == again and said == []  # kept again


def test_the_ir_a_wheel_carries_is_used_while_its_key_holds(tmp_path, monkeypatch):
    """hatch_build.py writes the IR where the wheel carries it; a process uses it (nothing made,
    nothing said) while its key (the sources, llvmlite, the CPU) is this process's."""
    monkeypatch.setenv("ELEVES_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(N, "SHIPPED", tmp_path / "pycache" / "native_loop.ll")
    N.write_shipped_ir()
    said = []
    text, names = N.loop_ir(said.append)
    assert said == [] and set(names) == {"step", "rows"} and "define" in text
    assert not (tmp_path / "cache" / "native-loop").exists() or not any(
        (tmp_path / "cache" / "native-loop").iterdir())
    # another key (another CPU, another llvmlite, edited sources): not used
    head, body = N.SHIPPED.read_text().split("\n", 1)
    meta = json.loads(head)
    meta["key"] = "0" * 64
    N.SHIPPED.write_text(json.dumps(meta) + "\n" + body)
    N.loop_ir(said.append)
    assert said == [N.BEFORE]
