"""Source breakpoints (stepping/breakpoints.py): a jump of a source in time alone is stepped to,
re-solved after, and stepped from, in the three loops, so the trapezoidal rule keeps its second
order. Against the analytic solutions of an RL and an RC driven by late steps.

The RL: 5 V through 10 Ω into 10 mH (τ = 1 ms) from t0: i = 0.5·(1 - exp(-(t - t0)/τ)). Before
breakpoints its error at 10 µs steps was 5.0e-3 of the peak, halving with the step (first
order); measured now 3.07e-6 (10 µs), 7.66e-7 (5 µs): the trapezoidal rule's own error,
(h/τ)²/12 · e^-1 · 0.5 A ≈ 1.5e-6 A at 10 µs, relative to the peak 3.1e-6."""

from __future__ import annotations

import numpy as np
import pytest

from eleves_cir.compiler import compile_file
from eleves_cir.stepping import breakpoints as B
from eleves_cir.stepping.solver import build_system, run_options, simulate

from ..conftest import EXAMPLES
from ..tables import assert_columns_close

RL = """.include "electrical.cir"
.param t0 = 1m [s]
V2 c 0 vstep V1=5 t0=t0
R2 c d resistor R=10
L2 d 0 inductor L=10m
.output i2 = L2.i
.output vd = d.v
.tran step={step} stop=10m
"""
BACKENDS = ["numpy", "numba", "auto"]


def _net(tmp_path, text, name="rl"):
    p = tmp_path / f"{name}.cir"
    p.write_text(text, encoding="utf-8")
    return compile_file(p).net


def _rl_error(tmp_path, step, backend, t0=1e-3, **kw):
    net = _net(tmp_path, RL.format(step=step))
    r = simulate(net, {"t0": t0}, run_options(net, backend=backend, **kw))
    t = r["time"]
    exact = np.where(t >= t0, 0.5 * (1 - np.exp(-(t - t0) / 1e-3)), 0.0)
    return float(np.max(np.abs(r["i2"] - exact))) / 0.5, r


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_late_step_on_the_grid_is_second_order(tmp_path, backend):
    e10, r = _rl_error(tmp_path, "10u", backend)
    e5, _ = _rl_error(tmp_path, "5u", backend)
    assert e10 < 5e-6, e10  # (measured 3.07e-6; before breakpoints 5.0e-3)
    assert 3.5 < e10 / e5 < 4.5, (e10, e5)  # second order
    if backend == "auto":
        assert r.meta["stepping"] == "native loop"


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_late_step_between_grid_points_is_second_order(tmp_path, backend):
    """t0 = 1.0037 ms lies inside a step at 10 µs and at 5 µs: the step is taken in two pieces."""
    e10, r = _rl_error(tmp_path, "10u", backend, t0=1.0037e-3)
    e5, _ = _rl_error(tmp_path, "5u", backend, t0=1.0037e-3)
    assert e10 < 5e-6, e10
    assert 3.0 < e10 / e5 < 5.0, (e10, e5)
    assert np.all(np.diff(r["time"]) > 0) and r["time"][-1] == 1e-2  # samples on the grid


def test_the_three_loops_agree(tmp_path):
    runs = {b: _rl_error(tmp_path, "10u", b, t0=1.0037e-3)[1] for b in BACKENDS}
    for b in ("numba", "auto"):
        for c in ("i2", "vd"):
            scale = float(np.max(np.abs(runs["numpy"][c])))
            assert float(np.max(np.abs(runs[b][c] - runs["numpy"][c]))) <= 1e-9 * scale, (b, c)


def test_the_sample_at_a_breakpoint_is_after_the_jump(tmp_path):
    """A breakpoint on a grid point: the sample there is the point solved just after the jump
    (the inductor's voltage jumps from 0 to 5 V at t0, its current does not)."""
    _, r = _rl_error(tmp_path, "10u", "numpy")
    k = int(np.flatnonzero(np.isclose(r["time"], 1e-3, rtol=0, atol=1e-12))[0])
    assert r["vd"][k - 1] == pytest.approx(0.0, abs=1e-12)
    assert r["vd"][k] == pytest.approx(5.0, rel=1e-9)
    assert abs(r["i2"][k]) < 1e-12


def test_breakpoints_follow_the_parameters(tmp_path):
    net = _net(tmp_path, RL.format(step="10u"))
    s = build_system(net, {"t0": 2.5e-3}, "numba", reuse=True)
    assert B.of_system(s, 0.0, 1e-2) == [2.5e-3]
    e, _ = _rl_error(tmp_path, "10u", "auto", t0=2.5e-3)
    assert e < 5e-6


def test_instants_reads_comparisons_of_time_with_numbers():
    from eleves_cir.language import expr as E
    from eleves_cir.language.parser import parse_expr
    exprs = [parse_expr(t, "test") for t in (
        "if(time >= 0.001, 1, 0)", "2*(0.003 < time)", "if(time > x, 1, 0)",  # (x: a place)
        "if(time <= 4e-3 + 1e-3, 1, 0)", "sin(time)", "if(x >= 0.5, 1, 0)")]
    assert B.instants(exprs) == [0.001, 0.003, 5e-3]
    assert B.left(1.0) < 1.0 < B.right(1.0)
    assert E.TIME == "time"


def test_dc_motor_fault_with_its_events_and_a_breakpoint():
    """dc_motor_fault: the supply's vstep drops at t_fault (a breakpoint) where a fault event
    also fires: the kernel and the reference agree."""
    net = compile_file(EXAMPLES / "dc_motor_fault.cir").net
    s = build_system(net, None, "numba", reuse=True)
    assert B.of_system(s, 0.0, net.analysis_dict["stop"]) == [0.3]  # its t_fault
    opts = dict(stop=0.32)  # (through the fault)
    ker = simulate(net, options=run_options(net, backend="numba", **opts))
    ref = simulate(net, options=run_options(net, backend="numpy", **opts))
    assert_columns_close(ker, ref, 1e-7)
