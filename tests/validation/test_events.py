"""Switching instants located within the step (issue 17; eleves_cir/stepping/solver.py,
_Run._to_grid, and the kernel's twin).

A guard that turns true within a step fires at its instant: exactly for a guard of time alone
(a pwm carrier), as the root of the guard on the step's interpolant for a guard on the places
(a hysteresis band); the samples stay on the grid; nets without guards step as before.

- pwm edges: every firing instant of a 23.7 kHz carrier at a 1 us step is k/fs or (k + D)/fs
  to 16 roundings of the time.
- a state guard: hysteresis_rl.cir at 10 us (ten times its step): at each firing |iref - i| is
  the half band to 1e-9 A (measured 1e-13), and every sample within the band to 1e-6 A.
- order: the same net at 8, 4, 2 us against its exact solution (piecewise exponentials between
  switching instants found by root finding): with located events the error falls 4 times a
  halving (measured 3.97, 3.98, 3.99 with damp_steps = 0; 3.80, 4.26, 3.89 with the default 2,
  720 times larger: the backward-Euler steps after each firing); on the step grid it stays near
  1 A (the switchings fall on the wrong steps; the sequence drifts).
- several events in one step fire in time order; simultaneous ones together; the grid, the
  sample at a firing instant, chattering, the count of located instants in the results.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import RunError
from eleves_cir.stepping.solver import build_system, run_options, simulate

from ..conftest import EXAMPLES, ROOT


def _compile(tmp_path, name: str, text: str):
    path = tmp_path / f"{name}.cir"
    path.write_text(text, encoding="utf-8")
    return compile_file(path).net


def _fired(net, **kw):
    """The run (reference loop) and its firings: (t, names, x before, x after)."""
    sysm = build_system(net)
    log = []
    r = simulate(net, options=run_options(net, **kw), system=sysm,
                 on_fire=lambda t, names, xb, xa: log.append((t, names, xb.copy(), xa.copy())))
    return r, sysm, log


PWM = """.include "signals.cir"
.include "switching.cir"
DUTY d signal_const value={D}
P1 d y pwm f={f}
{extra}
.output y = y
.tran step=1u stop={stop}
"""


def test_pwm_edges_are_located_exactly(tmp_path):
    """fs = 23.7 kHz, D = 0.37, step 1 us: the edges fall within steps; each firing is at
    k/fs (low to high) or (k + D)/fs (high to low) to 16 roundings of t, and the samples keep
    the regular grid."""
    f, D = 23.7e3, 0.37
    net = _compile(tmp_path, "pwm", PWM.format(D=D, f=f, extra="", stop="2m"))
    r, _, log = _fired(net)
    assert np.array_equal(r["time"], np.arange(2001) * 1e-6)
    # all but the firing at t = 0, and an edge that falls within a snap of a grid point
    assert len(log) - 3 <= r.meta["events_located"] <= len(log) - 1
    for t, names, _, _ in log[1:]:
        k = math.floor(t * f + 0.5)
        edge = k / f if names == ("P1.f1",) else (math.floor(t * f) + D) / f
        assert names in (("P1.f1",), ("P1.f2",))
        assert abs(t - edge) <= 16 * 2.2e-16 * t
    # the samples: y is high exactly where the carrier is below the duty (its right limit: at
    # t = 100 us the carrier is 2.37 periods, the edge falls on the grid point, y is low there)
    c = np.mod(r["time"] * f, 1.0)
    assert np.array_equal(r["y"], np.where(c < D - 1e-12, 1.0, 0.0))


def test_simultaneous_edges_fire_together_and_in_time_order(tmp_path):
    """A second carrier of the same frequency and duty fires with the first, in one round; a
    third, 0.3 of a step behind, fires after it within the same step."""
    f, D = 23.7e3, 0.37
    extra = f"P2 d y2 pwm f={f}\nP3 d y3 pwm f={f} phase={-0.3e-6 * f}"
    net = _compile(tmp_path, "pwm3", PWM.format(D=D, f=f, extra=extra, stop="0.5m"))
    _, _, log = _fired(net)
    times = [t for t, *_ in log]
    assert times == sorted(times)
    together = [names for _, names, _, _ in log if "P1.f2" in names]
    assert together and all("P2.f2" in n and "P3.f2" not in n for n in together)
    p3 = [t for t, names, _, _ in log if "P3.f2" in names]
    p1 = [t for t, names, _, _ in log if "P1.f2" in names]
    for a, b in zip(p1, p3):
        assert b - a == pytest.approx(0.3e-6, abs=1e-15)
    # most pairs fall within one step (0.3 us apart in 1 us), each at its own instant
    assert sum(math.floor(a / 1e-6) == math.floor(b / 1e-6) for a, b in zip(p1, p3)) >= len(p1) / 2


def test_a_sample_at_a_firing_instant_holds_the_values_after_it(tmp_path):
    """fs = 1 kHz at 1 us: the edges fall on grid points; the samples there are after the
    firing (y high at n mod 1000 < 300), whichever side the rounding of time puts the edge."""
    net = _compile(tmp_path, "pwm1k", PWM.format(D=0.3, f="1k", extra="", stop="5m"))
    r = simulate(net, options=run_options(net))
    n = np.arange(len(r["time"]))
    assert np.array_equal(r["y"], np.where(n % 1000 < 300, 1.0, 0.0))
    assert r.meta["events_located"] == 0  # every edge at a grid point


# ---------------------------------------------------------------------------------------------
# a guard on the places: the hysteresis controller

HYST = dict(Vdc=100.0, R=1.0, L=10e-3, Ipk=10.0, w=2 * math.pi * 50, dI=0.5)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_hysteresis_band_at_ten_times_the_step(backend):
    """hysteresis_rl.cir at 10 us: every sample within the band to 1e-6 A; at each firing the
    error is the half band to 1e-9 A (reference loop's firing states)."""
    net = compile_file(EXAMPLES / "hysteresis_rl.cir").net
    r = simulate(net, options=run_options(net, step=10e-6, backend=backend))
    m = r["time"] >= 2e-3
    assert np.max(np.abs(r["i"] - r["iref"])[m]) <= HYST["dI"] + 1e-6
    assert r.meta["events_located"] == r.meta["firings"] > 350
    if backend == "numpy":
        _, sysm, log = _fired(net, step=10e-6)
        j = sysm.layout.index["L1.i"]
        errs = [abs(HYST["Ipk"] * math.sin(HYST["w"] * t) - xb[j]) - HYST["dI"]
                for t, _, xb, _ in log if t > 2e-3]
        assert max(abs(e) for e in errs) < 1e-9


def _hysteresis_exact(ts, stop):
    """i(t) of hysteresis_rl.cir: L·i' = s·Vdc - R·i from i = 0, s = -1; s turns +1 where
    iref - i reaches +dI and -1 where it reaches -dI (root finding on the exponentials)."""
    Vdc, R, L, Ipk, w, dI = (HYST[k] for k in ("Vdc", "R", "L", "Ipk", "w", "dI"))
    t0, i0, s = 0.0, 0.0, -1.0
    out = np.empty_like(ts)
    k = 0
    while True:
        a = s * Vdc / R

        def f(t, t0=t0, i0=i0, a=a):
            return a + (i0 - a) * math.exp(-(t - t0) * R / L)

        def g(t, f=f, s=s):
            return Ipk * math.sin(w * t) - f(t) + s * dI

        t1, t = None, t0
        while t < stop:
            if g(t + 1e-6) * g(t) <= 0:
                t1 = brentq(g, t, t + 1e-6, xtol=1e-16, rtol=1e-15)
                break
            t += 1e-6
        end = t1 if t1 is not None else np.inf
        while k < len(ts) and ts[k] < end:
            out[k] = f(ts[k])
            k += 1
        if t1 is None or k >= len(ts):
            return out
        i0, t0, s = f(t1), t1, -s


def _order_errors(damp, locate, steps=(8e-6, 4e-6, 2e-6), stop=6e-3):
    net = compile_file(EXAMPLES / "hysteresis_rl.cir").net
    errs = []
    for h in steps:
        r = simulate(net, options=run_options(net, step=h, stop=stop, damp_steps=damp,
                                              locate_events=locate))
        errs.append(float(np.max(np.abs(r["i"] - _hysteresis_exact(r["time"], stop)))))
    return errs


def test_second_order_with_located_events():
    """Halving the step divides the error by 4 (3.5 to 4.5) with located events, damped or not;
    without damping the error is far smaller (below 1e-5 A at 8 us)."""
    for damp in (0, 2):
        e = _order_errors(damp, 1)
        ratios = [e[k] / e[k + 1] for k in range(len(e) - 1)]
        assert all(3.5 < q < 4.5 for q in ratios), (damp, e)
        if damp == 0:
            assert e[0] < 1e-5


def test_hysteresis_at_ten_times_the_step_against_the_exact_solution():
    """hysteresis_rl.cir (damp_steps = 0) at 10 us over its 40 ms: within 1e-4 A of the exact
    solution everywhere (measured 5.0e-5 A; ngspice at 10 ns: 2.3e-3 A, its switchings late by
    up to its step)."""
    net = compile_file(EXAMPLES / "hysteresis_rl.cir").net
    r = simulate(net, options=run_options(net, step=10e-6, backend="numba"))
    assert np.max(np.abs(r["i"] - _hysteresis_exact(r["time"], 40e-3))) < 1e-4


def test_grid_firing_is_not_second_order():
    """On the step grid (locate_events = 0) the error does not fall 4 times a halving: the
    switchings land on the wrong steps (the error stays above 0.1 A)."""
    e = _order_errors(0, 0)
    assert min(e) > 0.1 and e[0] / e[1] < 2.0


# ---------------------------------------------------------------------------------------------
# what stays as it was


def test_nets_without_guards_step_as_before():
    """No guards: the same numbers to the bit whether location is on or off, and nothing
    located."""
    net = compile_file(EXAMPLES / "rlc_series.cir").net
    on = simulate(net, options=run_options(net, backend="numba"))
    off = simulate(net, options=run_options(net, backend="numba", locate_events=0))
    for c in on.names:
        assert np.array_equal(on[c], off[c])
    assert on.meta["events_located"] == 0 and on.meta["part_steps"] == 0


def test_chattering_is_still_reported():
    """Two transitions that re-enable each other stop the run, naming both (located or not)."""
    from eleves_cir.compiler.passes import compile_file as cf
    net = cf(ROOT / "tests" / "data" / "chatter.cir").net
    for backend in ("numpy", "numba"):
        with pytest.raises(RunError, match="chattering"):
            simulate(net, options=run_options(net, backend=backend))
