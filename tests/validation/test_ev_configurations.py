"""Drive configurations of the paper's four-wheel EV (issue 5): front-wheel drive ("traction",
netlists/ev_traction.cir), rear-wheel drive ("propulsion", netlists/ev_propulsion.cir), and the
degraded mode where motor 1's inverter opens its legs at 20 s (netlists/ev4wd_fault.cir), against
integral traction (netlists/ev4wd_paper.cir, averaged inverters, step 1e-4 s).

Each netlist is compiled from its .cir and run once per session (module-scoped fixtures), with the
numba backend, over the 35 s of the spec's scenario (start, plateau, turn from 7 s).

Why half the motors take about twice as long to 5 m/s: up to 5 m/s (w = 17 rad/s) each motor gives
close to its torque-limited 1.5·K·Iref = 798 N·m whatever the configuration, far below what the
tyres can carry (1.17·Fz·Rw = 1317 N·m), and the inertia to accelerate is almost the same (the
free wheels keep Jw, only the two rotors' Jm go), so the acceleration is about
(n·Tm/Rw - Fres)/(Mv + ΣJ/Rw²): 6.6 m/s² with four motors, 3.3 m/s² with two; the rolling
resistance takes a larger share of the smaller force, so the ratio is a little above 2 (2.02).
The speed at 7 s is lower with two motors partly because of that later start and partly because
in the voltage-limited region too each motor's torque-speed curve is the same, so the total force
is halved.  The terminal speed on a straight road is only about 10 % lower (about 15 against
16.7 m/s), because the voltage-limited torque falls steeply with the speed near its limit; the
"plateau" at 7 s (13 m/s with four motors) is the knee of the curve, not a steady state.

``python -m tests.validation.configurations_table`` prints the comparison table of
docs/configurations.md from the same helpers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate

NETLISTS = Path(__file__).resolve().parents[2] / "netlists"
STOP = 35.0
T_FAULT = 20.0
SPEC_COLUMNS = (["time", "vx", "vy", "r", "X", "Y", "psi", "delta"]
                + [f"{k}{i}" for k in ("w", "Ft", "Tm", "Tr") for i in range(1, 5)]
                + ["ia1", "ib1", "ic1", "P_batt", "Nf", "Nr"])

# name -> (netlist, label in the table)
CONFIGURATIONS = {
    "integral": ("ev4wd_paper.cir", "integral traction (4 motors)"),
    "traction": ("ev_traction.cir", "traction (front, motors 1 and 3)"),
    "propulsion": ("ev_propulsion.cir", "propulsion (rear, motors 2 and 4)"),
    "fault": ("ev4wd_fault.cir", "integral, motor 1's inverter open at 20 s"),
}


# ---------------------------------------------------------------------------------------------
# helpers (also used by configurations_table.py)

def run_configuration(name: str, stop: float = STOP, backend: str = "numba",
                      interval: float | None = None):
    """Compile netlists/<file>.cir of configuration ``name`` and run it to ``stop`` (output
    interval: the netlist's, 10 ms, unless given)."""
    net = compile_file(NETLISTS / CONFIGURATIONS[name][0]).net
    res = simulate(net, options=run_options(net, stop=stop, interval=interval, backend=backend))
    assert res.meta["complete"], res.meta.get("error")
    return res


def time_to(res, column: str, level: float) -> float:
    """First time ``column`` reaches ``level`` (linear interpolation between samples)."""
    t, y = res["time"], res[column]
    k = int(np.argmax(y >= level))
    if y[k] < level:
        return float("nan")
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (level - y[k - 1]) * (t[k] - t[k - 1]) / (y[k] - y[k - 1]))


def at(res, column: str, when: float) -> float:
    return float(np.interp(when, res["time"], res[column]))


def window(res, t0: float, t1: float) -> np.ndarray:
    t = res["time"]
    return (t >= t0 - 1e-9) & (t <= t1 + 1e-9)


def mean_over(res, column: str, t0: float, t1: float) -> float:
    return float(np.mean(res[column][window(res, t0, t1)]))


def metrics(res) -> dict[str, float]:
    """The figures of the comparison table."""
    return {"t5": time_to(res, "vx", 5.0), "vx7": at(res, "vx", 7.0),
            "vx35": at(res, "vx", 35.0), "r_turn": mean_over(res, "r", 20.0, 35.0)}


# ---------------------------------------------------------------------------------------------
# fixtures: one run per netlist and session

@pytest.fixture(scope="module")
def integral():
    return run_configuration("integral")


@pytest.fixture(scope="module")
def traction():
    return run_configuration("traction")


@pytest.fixture(scope="module")
def propulsion():
    return run_configuration("propulsion")


@pytest.fixture(scope="module")
def fault():
    return run_configuration("fault")


@pytest.fixture(scope="module")
def fault_dense():
    """The fault run to 0.3 s past the fault, every step recorded (the code is compiled already)."""
    return run_configuration("fault", stop=T_FAULT + 0.3, interval=1e-4)


@pytest.fixture(params=["traction", "propulsion"])
def half(request, traction, propulsion):
    """Each two-motor configuration in turn."""
    return request.param, {"traction": traction, "propulsion": propulsion}[request.param]


# ---------------------------------------------------------------------------------------------
# the two-motor configurations

def test_half_configurations_have_the_spec_columns(half):
    _, res = half
    assert set(SPEC_COLUMNS) <= set(res.names)
    assert res["time"][-1] == pytest.approx(STOP)


def test_undriven_wheels_have_no_motor_torque(half):
    name, res = half
    driven, free = ((1, 3), (2, 4)) if name == "traction" else ((2, 4), (1, 3))
    for i in free:
        assert np.all(res[f"Tm{i}"] == 0.0)
        # a free wheel is only dragged: on the straight, its tyre force is a small braking one
        assert np.all(res[f"Ft{i}"][window(res, 0.5, 7.0)] < 0.0)
        assert np.all(np.abs(res[f"Ft{i}"]) < 100.0)
    for i in driven:
        assert at(res, f"Tm{i}", 0.5) == pytest.approx(790, rel=0.02), "torque-limited start"


def test_half_configurations_accelerate(half):
    name, res = half
    assert at(res, "vx", 7.0) > 5.0, name


def test_half_configurations_turn_left(half):
    name, res = half
    turn = window(res, 10.0, STOP)
    assert np.all(np.abs(res["r"][turn]) > 0.1), name
    assert np.all(res["r"][turn] > 0.0), "counter-clockwise: a left turn"
    assert np.max(np.abs(res["Y"][window(res, 0.0, 7.0)])) < 1e-6, "straight before 7 s"
    # the heading turns counter-clockwise all along; Y grows while it is below pi (to about 16 s:
    # the path is a circle of some 30 m radius, driven round several times by 35 s)
    assert np.all(np.diff(res["psi"][window(res, 7.0, STOP)]) > 0)
    y = res["Y"][window(res, 7.0, 15.0)]
    assert np.all(np.diff(y) > 0), "Y grows: the path curves left"
    assert y[-1] > 30.0


def test_half_the_motors_take_about_twice_as_long_to_5_m_s(half, integral):
    name, res = half
    ratio = time_to(res, "vx", 5.0) / time_to(integral, "vx", 5.0)
    assert 1.8 <= ratio <= 2.2, f"{name}: ratio of times to 5 m/s {ratio:.3f}"


def test_half_the_motors_give_a_lower_plateau(half, integral):
    name, res = half
    v_half, v_full = at(res, "vx", 7.0), at(integral, "vx", 7.0)
    assert v_half < v_full, f"{name}: {v_half:.3f} >= {v_full:.3f} m/s at 7 s"
    # not a halved speed: the voltage-limited torque falls steeply with the speed
    assert v_half > 0.7 * v_full


def test_traction_and_propulsion_nearly_agree(traction, propulsion):
    """The body model (eq. 8) has fixed normal loads and linear lateral forces: with the same two
    motors the driven axle matters only through the steering of the front wheels' forces and the
    sideslip in the combined-slip tyre law, a small effect."""
    for col, tol in (("vx", 0.05), ("r", 0.005)):
        err = np.max(np.abs(traction[col] - propulsion[col]))
        assert err < tol, f"{col}: {err:.4g}"


# ---------------------------------------------------------------------------------------------
# the fault

def test_fault_has_the_spec_columns(fault):
    assert set(SPEC_COLUMNS) <= set(fault.names)
    assert fault.meta["firings"] == 3, "the three phase lines open, once each"


def test_fault_run_is_the_healthy_one_before_the_fault(fault, integral):
    before = window(fault, 0.0, T_FAULT - 1e-3)
    for col in ("vx", "r", "w1", "Tm1", "ia1"):
        scale = np.max(np.abs(integral[col][before]))
        assert np.max(np.abs(fault[col][before] - integral[col][before])) <= 1e-5 * scale, col


def test_motor_1_torque_vanishes_after_the_fault(fault):
    after = window(fault, T_FAULT + 0.05, STOP)
    assert np.max(np.abs(fault["Tm1"][after])) < 1.0
    assert np.max(np.abs(fault["ia1"][after])) < 0.1
    # the other three go on
    for i in (2, 3, 4):
        assert np.mean(fault[f"Tm{i}"][after]) > 40.0


def test_no_ringing_after_the_fault(fault_dense):
    """The open lines make motor 1's electrical time constant Ls/(Rs + Roff) about 10 ns, 1e4
    times below the step, with the ~100 A of the firing held in the states.  Undamped
    (damp_steps = 0) the trapezoidal rule carries them as a ringing that alternates in sign from
    step to step (about ±100 N·m in Tm1, still ±50 N·m 0.3 s later); one backward-Euler step leaves
    a ±0.01 N·m one.  The netlist's damp_steps = 2 leave only the smooth residual current of Roff
    (about 1e-3 N·m).  Every step is recorded here: a 10 ms output interval is an even number of
    steps and would hide a sign alternation."""
    res = fault_dense
    assert res.meta["step"] == pytest.approx(1e-4)
    assert len(res["time"]) == round((T_FAULT + 0.3) / 1e-4) + 1
    after = window(res, T_FAULT + 3e-4, T_FAULT + 0.3)
    tm1 = res["Tm1"][after]
    assert np.max(np.abs(tm1)) < 0.005
    assert np.max(np.abs(np.diff(tm1))) < 0.002, "no step-to-step ringing"


def test_yaw_rate_falls_after_the_fault(fault, integral):
    """Wheel 1 (front right) pushes on the outer side of the left turn: its d·Ft1 (about 155 N·m)
    turns the car to the left.  (The net yaw moment of the four tractive forces in the healthy turn
    is already slightly negative, -55 N·m over 25-35 s: the outer wheels turn faster and their
    voltage-limited motors give less torque.  Without Ft1 it is -238 N·m.)  Mean r over 25-35 s
    falls from 0.369 to 0.356 rad/s; the lower speed alone (12.6 against 13.0 m/s) would lower the
    steady-state yaw rate of the linear model, vx·δ/(L + K·vx²), by only 0.002 rad/s."""
    r_fault = mean_over(fault, "r", 25.0, 35.0)
    r_healthy = mean_over(integral, "r", 25.0, 35.0)
    assert r_fault < r_healthy - 0.005, f"{r_fault:.4f} vs {r_healthy:.4f} rad/s"
    assert r_fault > 0.25, "still turning left"
    assert np.mean(fault["Ft1"][window(fault, 25.0, 35.0)]) < 5.0
