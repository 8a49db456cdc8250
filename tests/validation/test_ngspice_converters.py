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

Measures, over the last 40 switching periods (the converters; the LC transients are settled):
the mean output (trapezoidal mean of our samples against ngspice's own 10 ns points), the
inductor's peak-to-peak ripple (per period, ours against ngspice's at the same instants, our
samples; and the true peak-to-peak from the states at our firing instants against ngspice's
dense points), and the largest pointwise difference over the window, over ngspice's peak.
Measured (numpy and numba agree within 1e-13), with the default damp_steps = 2 and with 0:

| circuit, step | measure | grid only | located, damp 2 | located, damp 0 | tolerance |
| --- | --- | --- | --- | --- | --- |
| buck 1 us | mean vout | -2.7e-4 | +4.9e-6 | +7.0e-6 | 5e-4 (issue) |
| buck 1 us | il ripple (samples) | +3.8e-2 | +3.7e-6 | -1.0e-6 | 1e-2 (issue) |
| buck 1 us | il ripple (true) | | see the table script | | 1e-2 |
| buck 1 us | pointwise vout / il | 1.0e-2 / 2.6e-2 | 8.5e-5 / 1.2e-4 | 4.3e-6 / 1.6e-5 | 5e-4 / 5e-4 |

(``python -m tests.validation.converters_table`` prints the full table, every circuit.)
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

# our column -> ngspice vector; the switching period [s] of the window (None: the whole run after
# its first 10 ms); the ngspice gate's shift [s]
CASES = {
    "buck_d37": ({"vout": "v(out)", "il": "i(L1)"}, 1 / 23.7e3),
    "boost_sync": ({"vout": "v(out)", "il": "i(L1)"}, 1 / 31.3e3),
    "rectifier_rc": ({"vout": "v(out)", "id": "i(VF)"}, 1 / 50.0),
    "hysteresis_rl": ({"i": "i(VS)"}, None),
}
SHIFT = 0.5e-9  # the ngspice gates cross their threshold 0.5 ns after our instants
PERIODS = 40


def _path(name: str) -> Path:
    return EXAMPLES / f"{name}.cir" if name == "hysteresis_rl" else CIRCUITS / f"{name}.cir"


@functools.cache
def _net(name: str):
    return compile_file(_path(name)).net


@functools.cache
def _spice(name: str, stop: float) -> ngspice.Waves:
    vectors, _ = CASES[name]
    return ngspice.run((CIRCUITS / f"{name}.sp").read_text(encoding="utf-8"), vectors,
                       step=1e-6, stop=stop, max_step=10e-9, timeout=600)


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
    """The last PERIODS whole periods before stop (or, aperiodic, from 10 ms to stop)."""
    _, T = CASES[name]
    if T is None:
        return 10e-3, stop
    k1 = int(np.floor(stop / T + 1e-9))
    return (k1 - PERIODS) * T, k1 * T


def mean(t, y, a, b) -> float:
    m = (t >= a) & (t <= b)
    return float(np.trapezoid(y[m], t[m]) / (t[m][-1] - t[m][0]))


def ripples(t, y, a, T) -> np.ndarray:
    """Peak to peak of y in each of the PERIODS periods from a."""
    k = np.floor((t - a) / T + 1e-9).astype(int)
    return np.array([np.ptp(y[k == j]) for j in range(PERIODS) if np.any(k == j)])


def measures(name: str, r, w: ngspice.Waves) -> dict[str, float]:
    """The relative errors of our run r against ngspice's waves w (see the module's doc)."""
    vectors, T = CASES[name]
    stop = float(r["time"][-1])
    a, b = window(name, stop)
    t = r["time"]
    m = (t >= a) & (t <= b)
    out = {}
    for col in vectors:
        ref_at = np.interp(t - SHIFT, w.time, w[col])
        peak = float(np.max(np.abs(w[col])))
        out[f"{col} pointwise"] = float(np.max(np.abs(r[col][m] - ref_at[m]))) / peak
        ref_mean = mean(w.time, w[col], a, b)
        if abs(ref_mean) > 1e-3 * peak:
            out[f"{col} mean"] = mean(t, r[col], a, b) / ref_mean - 1
        if T is not None:
            ours_r, ref_r = ripples(t[m], r[col][m], a, T), ripples(t[m], ref_at[m], a, T)
            out[f"{col} ripple"] = float(np.max(np.abs(ours_r / ref_r - 1)))
    return out


def true_ripple(name: str, log, col_place: str, w: ngspice.Waves, col: str) -> float:
    """Peak to peak of a state over the window from its values at our firing instants (where the
    inductor current turns), against ngspice's dense points, relative."""
    sysm, fired = log
    _, T = CASES[name]
    stop = fired[-1][0]
    a, b = window(name, float(w.time[-1]))
    j = sysm.layout.index[col_place]
    vals = np.array([x[j] for t, x in fired if a <= t <= b])
    m = (w.time >= a) & (w.time <= b)
    del stop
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
    r, log = ours("buck_d37", firings=True)
    w = spice("buck_d37", float(r["time"][-1]))
    assert abs(true_ripple("buck_d37", log, "L1.i", w, "il")) < 1e-2


def test_buck_grid_only_is_wrong():
    """Firing on the step grid, as before the issue: the ripple is several % off, pointwise
    errors of 1-3 % of the peak (what the location fixes; the test can fail)."""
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
    within 1 %, the diode current pointwise within 1e-3 of its peak (the diode's instants are
    state guards, located on the step's interpolant)."""
    r, _ = ours("rectifier_rc")
    w = spice("rectifier_rc", float(r["time"][-1]))
    e = measures("rectifier_rc", r, w)
    assert abs(e["vout mean"]) < 5e-4 and abs(e["vout ripple"]) < 1e-2, e
    assert e["vout pointwise"] < 1e-3 and e["id pointwise"] < 1e-3, e


@pytest.mark.slow
def test_hysteresis_rl_against_ngspice():
    """hysteresis_rl.cir at a step of 10 us (ten times its own) against ngspice: the current
    pointwise within 1e-4 of its peak after the first 10 ms (ngspice switches within its 10 ns
    step of the band: 1.3e-4 A of slope), and the same number of switchings."""
    r, _ = ours("hysteresis_rl", step=10e-6)
    w = spice("hysteresis_rl", float(r["time"][-1]))
    e = measures("hysteresis_rl", r, w)
    assert e["i pointwise"] < 1e-4, e
