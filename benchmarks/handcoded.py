"""Hand-written versions of the benchmark models, integrated with scipy ``solve_ivp`` (LSODA).

The right-hand sides are compiled with numba, as a careful user of scipy would write them, so
that the comparison measures the integrators and not the Python interpreter in a RHS.  Each
``run_*`` function integrates the same model over the same horizon as the netlist case and
returns ``(wall seconds, cpu seconds, final values, number of RHS evaluations)``; the JIT compile
of the RHS is done (and excluded) before the clock starts.

- RLC series (netlists/examples/rlc_series.cir): L·di/dt = V - R·i - vc, C·dvc/dt = i.
- DC motor (netlists/examples/dc_motor.cir): L·dia/dt = V - R·ia - K·w, J·dw/dt = K·ia - B·w.
- The paper system (netlists/ev4wd_paper.cir): tests/validation/ev4wd_reference.py, imported.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parent.parent
RTOL = 1e-6
ATOL = 1e-6

# rlc_series.cir
RLC_V, RLC_R, RLC_L, RLC_C = 10.0, 10.0, 1e-3, 10e-6
# dc_motor.cir
DCM_V, DCM_R, DCM_L, DCM_K, DCM_J, DCM_B = 12.0, 0.5, 1.5e-3, 0.05, 2.5e-4, 1e-4


@njit(cache=True)
def rlc_rhs(t, y):
    """y = [il, vc]."""
    dy = np.empty(2)
    dy[0] = (RLC_V - RLC_R * y[0] - y[1]) / RLC_L
    dy[1] = y[0] / RLC_C
    return dy


@njit(cache=True)
def dc_motor_rhs(t, y):
    """y = [ia, w]."""
    dy = np.empty(2)
    dy[0] = (DCM_V - DCM_R * y[0] - DCM_K * y[1]) / DCM_L
    dy[1] = (DCM_K * y[0] - DCM_B * y[1]) / DCM_J
    return dy


def _timed_ivp(rhs, stop: float, y0: np.ndarray, names: tuple[str, ...], interval: float):
    rhs(0.0, y0)  # compile (or load) the RHS outside the clock
    t_eval = np.linspace(0.0, stop, int(round(stop / interval)) + 1)
    w0, c0 = time.perf_counter(), time.process_time()
    sol = solve_ivp(rhs, (0.0, stop), y0, method="LSODA", rtol=RTOL, atol=ATOL, t_eval=t_eval)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    if not sol.success:
        raise RuntimeError(sol.message)
    return wall, cpu, {nm: float(sol.y[k, -1]) for k, nm in enumerate(names)}, int(sol.nfev)


def run_rlc(stop: float = 0.01):
    """The RLC step response; final values il [A], vc [V]."""
    return _timed_ivp(rlc_rhs, stop, np.zeros(2), ("il", "vc"), 1e-5)


def run_dc_motor(stop: float = 0.5):
    """The DC motor step response; final values ia [A], w [rad/s]."""
    return _timed_ivp(dc_motor_rhs, stop, np.zeros(2), ("ia", "w"), 1e-3)


def run_paper(stop: float = 35.0):
    """The paper system (level avg), tests/validation/ev4wd_reference.py with rtol = atol = 1e-6."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from tests.validation import ev4wd_reference as ref

    ref.simulate(t_end=0.01, rtol=RTOL, atol=ATOL)  # compile the RHS outside the clock
    w0, c0 = time.perf_counter(), time.process_time()
    res = ref.simulate(t_end=stop, rtol=RTOL, atol=ATOL)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    final = {k: float(res[k][-1]) for k in ("vx", "vy", "r", "w1")}
    return wall, cpu, final, int(res["nfev"])


RUNS = {"rlc_series": run_rlc, "dc_motor": run_dc_motor, "paper_avg": run_paper}
