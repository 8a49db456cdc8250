"""Step responses of RC, RL, RLC and the DC motor against their analytic solutions.

Tolerances (issue 2): within 1e-4 of the peak at 1000 steps per time constant (or per period);
halving the step divides the maximum error by 4 ± 0.5 (the trapezoidal rule is second order);
the DC motor's final speed equals K·V/(R·B + K²) within 1e-4 relative.
"""

import math

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate

from ..conftest import EXAMPLES

V = 10.0


def rc_exact(t):
    tau = 1e-3
    return V * (1 - np.exp(-t / tau))


def rl_exact(t):
    R, L = 10.0, 10e-3
    return V / R * (1 - np.exp(-R * t / L))


def rlc_exact(t):
    """Capacitor voltage of the series RLC step response (underdamped), zero initial state."""
    R, L, C = 10.0, 1e-3, 10e-6
    a = R / (2 * L)
    w0 = 1 / math.sqrt(L * C)
    wd = math.sqrt(w0 * w0 - a * a)
    return V * (1 - np.exp(-a * t) * (np.cos(wd * t) + a / wd * np.sin(wd * t)))


RLC_PERIOD = 2 * math.pi / math.sqrt(1 / (1e-3 * 10e-6) - (10.0 / 2e-3) ** 2)

CASES = {
    # name: (column, exact, time constant or period [s], stop [s])
    "rc_step": ("vc", rc_exact, 1e-3, 10e-3),
    "rl_step": ("il", rl_exact, 1e-3, 10e-3),
    "rlc_series": ("vc", rlc_exact, RLC_PERIOD, 10e-3),
}


def max_error(name, steps_per_tau):
    col, exact, tau, stop = CASES[name]
    net = compile_file(EXAMPLES / f"{name}.cir").net
    h = tau / steps_per_tau
    n = int(round(stop / h))
    h = stop / n
    res = simulate(net, options=run_options(net, step=h, stop=stop, interval=h))
    t = res["time"]
    err = np.max(np.abs(res[col] - exact(t)))
    peak = np.max(np.abs(exact(t)))
    return err, peak


@pytest.mark.parametrize("name", sorted(CASES))
def test_step_response_within_1e4_of_peak(name):
    err, peak = max_error(name, 1000)
    assert err <= 1e-4 * peak, f"{name}: max error {err:.3g} vs peak {peak:.3g}"


@pytest.mark.parametrize("name", sorted(CASES))
def test_second_order_convergence(name):
    e1, _ = max_error(name, 50)
    e2, _ = max_error(name, 100)
    ratio = e1 / e2
    assert 3.5 <= ratio <= 4.5, f"{name}: error ratio {ratio:.3f} when halving the step"


def test_dc_motor_final_speed():
    net = compile_file(EXAMPLES / "dc_motor.cir").net
    res = simulate(net)
    R, K, B, Vs = 0.5, 0.05, 1e-4, 12.0
    w_final = K * Vs / (R * B + K * K)
    assert res["w"][-1] == pytest.approx(w_final, rel=1e-4)
    # and the current settles to the friction torque's share: ia = B·w/K
    assert res["ia"][-1] == pytest.approx(B * w_final / K, rel=5e-3)
