"""The paper's EV with hysteresis current control (netlists/ev4wd_paper_hysteresis.cir): which
step does it need once switching instants are located within the step (issue 17)?

For each step, against a reference run at 1 us with located events:

- Tm1 (motor 1's torque): its mean and its peak to peak over 1-2 s, from runs of 2 s sampled
  every ``--every`` us (the reference's samples taken at the same instants as the run's: the
  switching makes the two trajectories drift apart, as any two runs of a hysteresis controller
  do, so what is compared is the statistics of the same sampling);
- vx and r over the whole 35 s at the netlist's 10 ms samples: the largest difference over the
  column's peak.

    python benchmarks/hysteresis_step.py [--steps 5,10,20,25,40,50] [--stop 35] [--grid]

``--grid`` adds the run that fires on the step grid (locate_events = 0) at 5 us, the netlist's old
way.
Not a test: a table (README, *Speed*; the netlist's step).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from eleves_cir.compiler import compile_file  # noqa: E402
from eleves_cir.stepping.solver import run_options, simulate  # noqa: E402

NET = pathlib.Path(__file__).resolve().parents[1] / "netlists" / "ev4wd_paper_hysteresis.cir"


def run(net, step, stop, interval, locate=1):
    t = time.perf_counter()
    r = simulate(net, options=run_options(net, backend="numba", step=step, stop=stop,
                                          interval=interval, locate_events=locate))
    return r, time.perf_counter() - t


def torque_stats(r, every_s):
    """Mean and peak to peak of Tm1 over [1, 2] s, at the samples every every_s seconds."""
    t, y = r["time"], r["Tm1"]
    m = (t >= 1.0 - 1e-12) & (t <= 2.0 + 1e-12)
    on = m & (np.abs(t / every_s - np.rint(t / every_s)) < 1e-6)
    mean = float(np.trapezoid(y[m], t[m]) / (t[m][-1] - t[m][0]))
    return mean, float(np.ptp(y[on]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", default="5,10,20,25,40,50", help="steps to try [us]")
    ap.add_argument("--stop", type=float, default=35.0)
    ap.add_argument("--ref", type=float, default=1.0, help="the reference's step [us]")
    ap.add_argument("--grid", action="store_true", help="also the runs on the step grid")
    a = ap.parse_args()
    net = compile_file(NET).net
    steps = [float(s) * 1e-6 for s in a.steps.split(",")]
    href = a.ref * 1e-6
    # the reference: 2 s sampled every 5 us (Tm1), and the whole run at 10 ms (vx, r)
    ref2, w2 = run(net, href, 2.0, 5e-6)
    ref, w = run(net, href, a.stop, 10e-3)
    print(f"reference {a.ref:g} us: 2 s in {w2:.1f} s, {a.stop:g} s in {w:.1f} s, "
          f"{ref.meta['steps']} steps, {ref.meta['firings']} firings, "
          f"{ref.meta['events_located']} located")
    print("| step | events | Tm1 mean | Tm1 p-p | vx | r | stepping, 35 s | firings, located |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    runs = [(h, 1) for h in steps] + ([(5e-6, 0)] if a.grid else [])
    for h, locate in runs:
        if True:
            every = max(5e-6, h)
            r2, _ = run(net, h, 2.0, every, locate)
            r, wall = run(net, h, a.stop, 10e-3, locate)
            m0, p0 = torque_stats(ref2, every)
            m1, p1 = torque_stats(r2, every)
            err = {}
            for col in ("vx", "r"):
                peak = float(np.max(np.abs(ref[col])))
                err[col] = float(np.max(np.abs(r[col] - ref[col]))) / peak
            print(f"| {h * 1e6:g} us | {'located' if locate else 'grid'} | {m1 / m0 - 1:+.2e} | "
                  f"{p1 / p0 - 1:+.2e} | {err['vx']:.2e} | {err['r']:.2e} | "
                  f"{r.meta['wall_time_s']:.1f} s ({wall:.1f} s all) | "
                  f"{r.meta['firings']}, {r.meta['events_located']} |", flush=True)


if __name__ == "__main__":
    main()
