"""Full-horizon comparison of the paper's system with the independent reference; prints numbers.

    python -m tests.validation.compare_ev4wd                 # level avg, 0-35 s
    python -m tests.validation.compare_ev4wd --hysteresis    # level hysteresis vs avg, 0-35 s
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from eleves_cir.net import load_net
from eleves_cir.stepping.solver import run_options, simulate

from ..conftest import NETLISTS
from .ev4wd_reference import fit_circle
from .ev4wd_reference import simulate as reference_simulate

TOLS = {"avg": {"vx": 0.005, "w1": 0.005, "w2": 0.005, "w3": 0.005, "w4": 0.005, "vy": 0.02,
                "r": 0.02, "X": 0.5, "Y": 0.5},
        "hysteresis": {"vx": 0.03, "w1": 0.03, "w2": 0.03, "w3": 0.03, "w4": 0.03, "vy": 0.05,
                       "r": 0.01, "X": 2.0, "Y": 2.0}}


def run(name: str, stop: float):
    net = load_net(NETLISTS / f"{name}.net")
    t0 = time.perf_counter()
    res = simulate(net, options=run_options(net, stop=stop, backend="numba"))
    return res, time.perf_counter() - t0


def table(ours, ref, tols, label):
    print(f"\n{label}")
    print(f"{'column':<7}{'max |diff|':>12}{'peak':>10}{'diff/peak':>11}{'tolerance':>11}  ok")
    for col, tol in tols.items():
        d = float(np.max(np.abs(ours[col] - ref[col])))
        peak = float(np.max(np.abs(ref[col])))
        if col in ("X", "Y"):
            print(f"{col:<7}{d:>12.4g}{peak:>10.4g}{'':>11}{tol:>9.2g} m  {d <= tol}")
        else:
            print(f"{col:<7}{d:>12.4g}{peak:>10.4g}{d / peak:>11.3%}{tol:>11.1%}  {d <= tol * peak}")


def figures(res, label):
    t = res["time"]
    m = t >= 20.0
    at = {s: float(res["vx"][np.argmin(np.abs(t - s))]) for s in (1, 7, 8, 35)}
    xc, yc, radius = fit_circle(res["X"][m], res["Y"][m])
    split = (res["w1"][m] + res["w2"][m]).mean() / (res["w3"][m] + res["w4"][m]).mean() - 1
    print(f"{label}: vx(1, 7, 8, 35 s) = {at[1]:.3f}, {at[7]:.3f}, {at[8]:.3f}, {at[35]:.3f} m/s; "
          f"mean r(20-35 s) = {res['r'][m].mean():.4f} rad/s; right/left wheels {split:+.2%}; "
          f"path radius {radius:.2f} m")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hysteresis", action="store_true", help="compare the hysteresis level with avg")
    ap.add_argument("--stop", type=float, default=35.0)
    a = ap.parse_args()
    avg, wall = run("ev4wd_paper", a.stop)
    print(f"netlist run (avg, step 1e-4 s, {a.stop:g} s): {wall:.1f} s wall, "
          f"{avg.meta['steps']} steps, {avg.meta['newton_iterations']} Newton iterations")
    if a.hysteresis:
        hyst, wall_h = run("ev4wd_paper_hysteresis", a.stop)
        print(f"netlist run (hysteresis, step {hyst.meta['step']:g} s): {wall_h:.1f} s wall, "
              f"{hyst.meta['steps']} steps, {hyst.meta['firings']} firings")
        table(hyst, avg, TOLS["hysteresis"], "hysteresis against avg (spec: the two levels)")
        figures(hyst, "hysteresis")
    else:
        t0 = time.perf_counter()
        ref = reference_simulate(t_end=a.stop, t_eval=avg["time"])
        print(f"reference (solve_ivp LSODA, rtol 1e-8): {time.perf_counter() - t0:.1f} s wall")
        table(avg, ref, TOLS["avg"], "avg against the independent reference")
        figures(ref, "reference")
    figures(avg, "netlist avg")


if __name__ == "__main__":
    main()
