"""Switched converters against ngspice (issue 17): switching instants located within the step.

Each circuit is written twice under ``tests/validation/circuits/``: an eleves-cir ``.cir`` with
the library's switching elements (``pwm``, ``switch``, ``diode``, ``dcdc_switched``,
``hysteresis``), and an ngspice deck ``.sp`` with equivalent switches (``SW`` models of the same
Ron and Roff; a diode is a switch controlled by its own voltage; the gates are 0/1 pulses whose
1 ns edges cross the switch's threshold 0.5 ns after our instants). ngspice runs with the
trapezoidal rule at a maximum step of 10 ns, reltol 1e-6 (tests/validation/ngspice.py).

- ``buck_d37``: the buck of the issue, 48 V, D = 0.37, fs = 23.7 kHz (a period of 42.19 steps
  of 1 us), L = 100 uH, C = 100 uF, R = 2 ohm.
- ``boost_sync``: ``dcdc_switched`` as a synchronous boost, 24 V, D = 0.45, 31.3 kHz, 10 ohm.
- ``rectifier_rc``: a half-wave rectifier, 10 V 50 Hz, Vf = 0.7 V, into 100 uF beside 100 ohm
  (the diode's two guards are on the places).
- ``hysteresis_rl``: netlists/examples/hysteresis_rl.cir at 10 us, ten times its step.

Measures, over a window of whole periods before the stop time (the last 40 for the converters,
2 for the rectifier; from 10 ms for the hysteresis), at our samples, relative: the mean (ours,
trapezoidal on our samples, against ngspice's on its own points), the peak-to-peak ripple in
each period (ngspice interpolated at our samples: the largest difference over the periods), and
the largest pointwise difference over ngspice's peak. ``python -m
tests.validation.converters_table`` prints them all (numba backend; numpy agrees within 1e-13),
for firing on the step grid at the step h and at h/10, and with the instants located, with the
default damp_steps = 2 and with 0 (the hysteresis example runs with 0, its netlist's):

| circuit, h | measure | grid, h | grid, h/10 | located | located, damp 0 |
| --- | --- | --- | --- | --- | --- |
| buck, 1 us | vout mean | -2.7e-4 | -3.6e-4 | +4.9e-6 | +7.0e-6 |
| | vout ripple | 3.7e-1 | 6.5e-2 | 9.7e-3 | 1.9e-5 |
| | il ripple | 7.3e-2 | 6.4e-3 | 1.2e-4 | 1.1e-4 |
| | vout, il pointwise | 1.0e-2, 2.6e-2 | 3.0e-3, 5.0e-3 | 8.5e-5, 1.2e-4 | 4.3e-6, 1.6e-5 |
| sync boost, 1 us | vout mean | -2.5e-3 | -4.0e-4 | -4.3e-5 | +3.0e-6 |
| | il ripple | 7.2e-2 | 1.0e-2 | 2.2e-4 | 1.4e-4 |
| | vout, il pointwise | 1.2e-2, 3.4e-2 | 2.8e-3, 4.4e-3 | 7.8e-5, 2.0e-4 | 6.6e-6, 9.5e-6 |
| rectifier, 10 us | vout mean, ripple | 4.7e-6, 8.6e-6 | 3.6e-6, 1.0e-5 | 5.3e-6, 2.2e-5 | 3.3e-6, 7.2e-6 |
| | vout, id pointwise | 2.5e-4, 7.3e-3 | 8.4e-6, 2.3e-4 | 1.6e-4, 4.5e-3 | 8.5e-6, 2.5e-4 |
| hysteresis RL, 10 us | i pointwise | 1.0e-1 | 9.5e-2 | 2.2e-4 | 2.2e-4 |

The issue's targets on the buck at 1 us are met with located events (mean 0.05 %, inductor ripple
1 %); on the step grid the ripple is 7 % off at 1 us and 0.6 % at 0.1 us. The mean of il (not in
the table) differs by 1e-4 for our samples' trapezoidal mean, which cuts the corners of the
waveform at its turns. The default backward-Euler steps after each firing cost 10 to 500 times
the accuracy of the trapezoidal rule (the "damp 0" column); a converter without a stiff mode
runs best with damp_steps = 0, one whose diodes block (discontinuous conduction: the inductor
meets its 1 Mohm paths, a 1e-10 s mode) needs them (test_lib_dcdc_switched.py).
For the hysteresis RL the difference is ngspice's own: against the exact solution ours is
5e-5 A (test_events.py), ngspice's 2.3e-3 A (its switchings late by up to its 10 ns step).
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import build_system, run_options, simulate

from . import ngspice

CIRCUITS = Path(__file__).parent / "circuits"
EXAMPLES = Path(__file__).parents[2] / "netlists" / "examples"

# our column -> ngspice vector; the period [s] over which ripples are taken, and how many of
# them before the stop time make the window (None: from 10 ms to the stop)
CASES = {
    "buck_d37": ({"vout": "v(out)", "il": "i(L1)"}, 1 / 23.7e3, 40),
    "boost_sync": ({"vout": "v(out)", "il": "i(L1)"}, 1 / 31.3e3, 40),
    "rectifier_rc": ({"vout": "v(out)", "id": "i(VF)"}, 1 / 50.0, 2),
    "hysteresis_rl": ({"i": "i(VS)"}, None, None),
}
MAX_STEP = {"rectifier_rc": 100e-9}  # ngspice's maximum step, 10 ns unless here
SHIFT = 0.5e-9  # the ngspice gates cross their threshold 0.5 ns after our instants


def _path(name: str) -> Path:
    return EXAMPLES / f"{name}.cir" if name == "hysteresis_rl" else CIRCUITS / f"{name}.cir"


@functools.cache
def _net(name: str):
    return compile_file(_path(name)).net


@functools.cache
def _spice(name: str, stop: float) -> ngspice.Waves:
    vectors = CASES[name][0]
    return ngspice.run((CIRCUITS / f"{name}.sp").read_text(encoding="utf-8"), vectors,
                       step=1e-6, stop=stop, max_step=MAX_STEP.get(name, 10e-9), timeout=600)


def spice(name: str, stop: float) -> ngspice.Waves:
    ngspice.require()
    return _spice(name, stop)


def ours(name: str, backend: str = "numba", firings: bool = False, **kw):
    """Our run (its .tran unless kw overrides), with the states at each firing if asked
    (numpy: on_fire is the reference loop's)."""
    net = _net(name)
    if not firings:
        return simulate(net, options=run_options(net, backend=backend, **kw)), None
    sysm = build_system(net)
    log: list[tuple[float, np.ndarray]] = []
    r = simulate(net, options=run_options(net, backend="numpy", **kw), system=sysm,
                 on_fire=lambda t, names, xb, xa: log.append((t, xa.copy())))
    return r, (sysm, log)


def window(name: str, stop: float) -> tuple[float, float]:
    """The last whole periods before stop (or, aperiodic, from 10 ms to stop)."""
    _, T, periods = CASES[name]
    if T is None:
        return 10e-3, stop
    k1 = int(np.floor(stop / T + 1e-9))
    return (k1 - periods) * T, k1 * T


def mean(t, y, a, b) -> float:
    m = (t >= a - 1e-12) & (t <= b + 1e-12)
    return float(np.trapezoid(y[m], t[m]) / (t[m][-1] - t[m][0]))


def ripples(t, y, a, b, T) -> np.ndarray:
    """Peak to peak of y in each period of [a, b]."""
    k = np.floor((t - a) / T + 1e-9).astype(int)
    n = round((b - a) / T)
    return np.array([np.ptp(y[k == j]) for j in range(n) if np.any(k == j)])


def measures(name: str, r, w: ngspice.Waves) -> dict[str, float]:
    """The relative errors of our run r against ngspice's waves w (see the module's doc)."""
    vectors, T, _ = CASES[name]
    a, b = window(name, float(r["time"][-1]))
    t = r["time"]
    m = (t >= a - 1e-12) & (t <= b + 1e-12)
    out = {}
    for col in vectors:
        ref_at = np.interp(t - SHIFT, w.time, w[col])
        peak = float(np.max(np.abs(w[col])))
        out[f"{col} pointwise"] = float(np.max(np.abs(r[col][m] - ref_at[m]))) / peak
        ref_mean = mean(w.time, w[col], a, b)
        if abs(ref_mean) > 1e-3 * peak:
            out[f"{col} mean"] = mean(t, r[col], a, b) / ref_mean - 1
        if T is not None:
            ours_r, ref_r = ripples(t[m], r[col][m], a, b, T), ripples(t[m], ref_at[m], a, b, T)
            out[f"{col} ripple"] = float(np.max(np.abs(ours_r / ref_r - 1)))
    return out


def true_ripple(name: str, fired, sysm, place: str, w: ngspice.Waves, col: str,
                stop: float) -> float:
    """Peak to peak of a state over the window from its values at our firing instants (where an
    inductor current turns), against ngspice's over its own points, relative."""
    a, b = window(name, stop)
    j = sysm.layout.index[place]
    vals = np.array([x[j] for t, x in fired if a <= t <= b])
    m = (w.time >= a) & (w.time <= b)
    return float(np.ptp(vals) / np.ptp(w[col][m]) - 1)


# ---------------------------------------------------------------------------------------------
# the buck of the issue


def test_buck_mean_and_ripple_against_ngspice():
    """step = 1 us, events located: the mean output within 0.05 % of ngspice at 10 ns, the
    inductor ripple (each period, at our samples) within 1 %; pointwise within 5e-4 of the peak
    with the default damping (measured 8.5e-5 and 1.2e-4), 5e-5 without (4.3e-6, 1.6e-5)."""
    r, _ = ours("buck_d37")
    assert r.meta["events_located"] > 400  # two located edges a period, 237 periods
    w = spice("buck_d37", float(r["time"][-1]))
    e = measures("buck_d37", r, w)
    assert abs(e["vout mean"]) < 5e-4, e
    assert abs(e["il ripple"]) < 1e-2, e
    assert e["vout pointwise"] < 5e-4 and e["il pointwise"] < 5e-4, e
    r0, _ = ours("buck_d37", damp_steps=0)
    e0 = measures("buck_d37", r0, w)
    assert e0["vout pointwise"] < 5e-5 and e0["il pointwise"] < 5e-5, e0


def test_buck_true_ripple_against_ngspice():
    """The true peak-to-peak of the inductor current, from its values at the located switching
    instants (where it turns), within 1 % of ngspice's (its 10 ns points); the samples alone
    miss the turns by up to a step's slope (3 % here)."""
    r, (sysm, fired) = ours("buck_d37", firings=True)
    stop = float(r["time"][-1])
    w = spice("buck_d37", stop)
    assert abs(true_ripple("buck_d37", fired, sysm, "L1.i", w, "il", stop)) < 1e-2


def test_buck_grid_only_is_wrong():
    """Firing on the step grid, as before the issue: the ripple is several % off, pointwise
    errors of 1-3 % of the peak (what the location fixes; the comparison can fail)."""
    r, _ = ours("buck_d37", locate_events=0)
    w = spice("buck_d37", float(r["time"][-1]))
    e = measures("buck_d37", r, w)
    assert e["il ripple"] > 1e-2 and e["il pointwise"] > 1e-2, e


# ---------------------------------------------------------------------------------------------
# the synchronous boost, the rectifier, the hysteresis controller


def test_synchronous_boost_against_ngspice():
    """dcdc_switched, topology 1, sync = 1, at 31.3 kHz, step 1 us: mean output within 0.05 %,
    inductor ripple within 1 %, pointwise within 5e-4 of the peak."""
    r, _ = ours("boost_sync")
    w = spice("boost_sync", float(r["time"][-1]))
    e = measures("boost_sync", r, w)
    assert abs(e["vout mean"]) < 5e-4 and abs(e["il ripple"]) < 1e-2, e
    assert e["vout pointwise"] < 5e-4 and e["il pointwise"] < 5e-4, e


def test_rectifier_against_ngspice():
    """The half-wave rectifier at 10 us: the output's mean within 0.05 % of ngspice, its ripple
    within 1 %, the output pointwise within 1e-3 of its peak and the diode current within 1e-2
    (the diode's instants are state guards, located on the step's interpolant; measured 1.6e-4,
    4.5e-3), and within 1e-4 and 1e-3 without the damped steps (8.5e-6, 2.5e-4)."""
    r, _ = ours("rectifier_rc")
    w = spice("rectifier_rc", float(r["time"][-1]))
    e = measures("rectifier_rc", r, w)
    assert abs(e["vout mean"]) < 5e-4 and abs(e["vout ripple"]) < 1e-2, e
    assert e["vout pointwise"] < 1e-3 and e["id pointwise"] < 1e-2, e
    e0 = measures("rectifier_rc", ours("rectifier_rc", damp_steps=0)[0], w)
    assert e0["vout pointwise"] < 1e-4 and e0["id pointwise"] < 1e-3, e0


@pytest.mark.slow
def test_hysteresis_rl_against_ngspice():
    """hysteresis_rl.cir at a step of 10 us (ten times its own) against ngspice: the current
    within 5e-4 of its peak over the whole 40 ms (measured 2.2e-4: ngspice's own error against
    the exact solution, 2.3e-3 A, its switchings late by up to its 10 ns step; ours is 5e-5 A,
    test_events.py)."""
    r, _ = ours("hysteresis_rl", step=10e-6)
    w = spice("hysteresis_rl", float(r["time"][-1]))
    e = measures("hysteresis_rl", r, w)
    peak = float(np.max(np.abs(w["i"])))
    full = float(np.max(np.abs(r["i"] - np.interp(r["time"], w.time, w["i"])))) / peak
    assert full < 5e-4 and e["i pointwise"] < 5e-4, (full, e)
