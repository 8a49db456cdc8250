"""dcdc_switched (netlists/lib/converters.cir): buck, boost and buck-boost with real switching,
against its averaged twin dcdc_avg, the analytic ripple, and the analytic output of
discontinuous conduction (issue 17).

The converter feeds C = 100 uF in parallel with R; the duty cycle is a constant signal; the
carrier is 23.7 kHz (42.19 steps of 1 us a period: every edge falls within a step and is
located there). Continuous conduction (CCM), R = 2 ohm (buck) or 10 ohm, 30 ms:

- the mean output over the last 40 periods within 0.5 % of dcdc_avg's steady state (same L, RL;
  the switched cell adds the switches' 1 mohm: measured -0.10 %, -0.15 %, -0.28 %);
- the inductor's peak-to-peak ripple within 1 % of (Vin - Vo)·D/(L·fs) (buck) or Vin·D/(L·fs)
  (boost, buck-boost), Vo the measured mean (measured within 0.01 %, -0.34 %, -0.45 %: the drop
  on RL and the switches). The peaks are at the switching instants k/fs and (k + D)/fs, between
  samples: each is the line through the two samples before it, extended to it.

Discontinuous conduction (DCM), light load, 40-100 ms, with K = 2·L/(R·T) below its critical
value: the diodes block when the current returns to zero (a state guard, located within the
step), and the output follows M(K, D) of the textbook (buck 2/(1 + sqrt(1 + 4K/D²)), boost
(1 + sqrt(1 + 4D²/K))/2, buck-boost D/sqrt(K)), which neglects the losses: within 1 %
(measured -0.40 %, -0.46 %, -0.55 %). Here the default damped steps are needed: while the
switches and diodes all block, the inductor meets their 1 Mohm paths, a mode of 1e-10 s, and
the trapezoidal rule alone rings on it until the diodes chatter (the run diverges with
damp_steps = 0); they also take energy out of the LC at each firing (test_damped_steps_cost).
With sync = 1 the same light load stays in continuous conduction (the current reverses through
the synchronous switch) and the buck's output is D·Vin again.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate

FS = 23.7e3
T = 1 / FS
L = 100e-6


def _run(tmp_path, topology, Vin, D, R, stop, cell="dcdc_switched", extra="", **kw):
    fs = f" fs={FS:g}" if cell == "dcdc_switched" else ""
    il = "L1.i" if cell == "dcdc_switched" else "i"
    p = tmp_path / f"{cell}_{topology}.cir"
    p.write_text(f""".include "electrical.cir"
.include "signals.cir"
.include "converters.cir"
V1 in gnd vsource V={Vin}
DUTY d signal_const value={D}
X1 in gnd out gnd d {cell} topology={topology} L={L}{fs} {extra}
C1 out gnd capacitor C=100u
R1 out gnd resistor R={R}
G0 gnd ground
.output vout = out.v
.output il = X1.{il}
.tran step=1u stop={stop}
""", encoding="utf-8")
    net = compile_file(p).net
    return simulate(net, options=run_options(net, backend="numba", **kw))


def _window(r, periods=40):
    t = r["time"]
    t1 = math.floor(t[-1] / T + 1e-9) * T
    return t1 - periods * T, t1


def _mean(r, col):
    a, b = _window(r)
    t = r["time"]
    m = (t >= a - 1e-12) & (t <= b + 1e-12)
    return float(np.trapezoid(r[col][m], t[m]) / (t[m][-1] - t[m][0]))


def _at_instant(t, y, tp):
    """y at tp from the line through the two samples before it (the same mode)."""
    k = int(np.searchsorted(t, tp, side="left")) - 1
    t0, t1, y0, y1 = t[k - 1], t[k], y[k - 1], y[k]
    return y1 + (y1 - y0) / (t1 - t0) * (tp - t1)


def _ripple(r, D):
    """Peak to peak of the inductor current in each of the last 40 periods, at the instants."""
    a, _ = _window(r)
    t, y = r["time"], r["il"]
    k0 = round(a / T)
    return np.array([_at_instant(t, y, (k + D) * T) - _at_instant(t, y, (k + 1) * T)
                     for k in range(k0, k0 + 40)])


CCM = [(0, 48.0, 0.37, 2.0), (1, 24.0, 0.4, 10.0), (2, 24.0, 0.6, 10.0)]


@pytest.mark.parametrize("topology,Vin,D,R", CCM)
def test_mean_against_dcdc_avg(tmp_path, topology, Vin, D, R):
    r = _run(tmp_path, topology, Vin, D, R, 30e-3)
    assert r.meta["events_located"] > 1000  # both edges of 711 periods within their steps
    avg = _run(tmp_path, topology, Vin, D, R, 30e-3, cell="dcdc_avg")
    assert _mean(r, "vout") == pytest.approx(float(avg["vout"][-1]), rel=5e-3)
    ideal = {0: D * Vin, 1: Vin / (1 - D), 2: D / (1 - D) * Vin}[topology]
    assert _mean(r, "vout") == pytest.approx(ideal, rel=2e-2)


@pytest.mark.parametrize("topology,Vin,D,R", CCM)
def test_ripple_against_analytic(tmp_path, topology, Vin, D, R):
    r = _run(tmp_path, topology, Vin, D, R, 30e-3)
    vo = _mean(r, "vout")
    formula = ((Vin - vo) if topology == 0 else Vin) * D / (L * FS)
    ripple = _ripple(r, D)
    assert np.all(np.abs(ripple / formula - 1) < 1e-2), (ripple.min(), ripple.max(), formula)


DCM = [(0, 48.0, 0.37, 50.0, 60e-3), (1, 24.0, 0.4, 100.0, 100e-3), (2, 24.0, 0.4, 50.0, 50e-3)]


def _dcm_ratio(topology, D, R):
    K = 2 * L / (R * T)
    crit = {0: 1 - D, 1: D * (1 - D) ** 2, 2: (1 - D) ** 2}[topology]
    assert K < crit  # discontinuous conduction
    return {0: 2 / (1 + math.sqrt(1 + 4 * K / D**2)),
            1: (1 + math.sqrt(1 + 4 * D**2 / K)) / 2,
            2: D / math.sqrt(K)}[topology]


@pytest.mark.parametrize("topology,Vin,D,R,stop", DCM)
def test_discontinuous_conduction_output(tmp_path, topology, Vin, D, R, stop):
    r = _run(tmp_path, topology, Vin, D, R, stop)
    assert _mean(r, "vout") == pytest.approx(_dcm_ratio(topology, D, R) * Vin, rel=1e-2)
    # the diodes block at zero current: it does not go negative beyond their leakage
    a, _ = _window(r)
    assert np.min(r["il"][r["time"] >= a]) > -1e-3


def test_damped_steps_cost(tmp_path):
    """Each backward-Euler step after a firing takes energy out of the LC: the DCM buck-boost's
    output with damp_steps = 2 is lower than with 1 by more than 0.2 % (measured -0.55 %
    against -0.26 % of the analytic value), both within 1 %."""
    topology, Vin, D, R, stop = DCM[2]
    m = _dcm_ratio(topology, D, R) * Vin
    two = _mean(_run(tmp_path, topology, Vin, D, R, stop), "vout") / m - 1
    one = _mean(_run(tmp_path, topology, Vin, D, R, stop, damp_steps=1), "vout") / m - 1
    assert two < one - 2e-3
    assert abs(two) < 1e-2 and abs(one) < 1e-2


def test_synchronous_rectifier_keeps_continuous_conduction(tmp_path):
    """The DCM buck above with sync = 1: the current reverses through the synchronous switch,
    the converter stays in continuous conduction, and the output is D·Vin (within 0.5 %, the
    drop on RL and the switches) instead of the DCM 32.6 V."""
    topology, Vin, D, R, stop = DCM[0]
    r = _run(tmp_path, topology, Vin, D, R, stop, extra="sync=1")
    a, _ = _window(r)
    assert np.min(r["il"][r["time"] >= a]) < -1.0
    assert _mean(r, "vout") == pytest.approx(D * Vin, rel=5e-3)
