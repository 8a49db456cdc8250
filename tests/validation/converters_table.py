"""The converter comparisons of test_ngspice_converters.py as a table (README, *Validation*):
for each circuit, our errors against ngspice at 10 ns, firing on the step grid at the circuit's
step and at a tenth of it, and with the switching instants located (the default damp_steps = 2,
and 0).

    python -m tests.validation.converters_table [--backend numba]
"""

from __future__ import annotations

import argparse

from . import test_ngspice_converters as T

STEPS = {"buck_d37": 1e-6, "boost_sync": 1e-6, "rectifier_rc": 10e-6, "hysteresis_rl": 10e-6}
RUNS = [("grid, h", dict(locate_events=0), 1.0), ("grid, h/10", dict(locate_events=0), 0.1),
        ("located, h", {}, 1.0), ("located, h, damp 0", dict(damp_steps=0), 1.0)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--backend", default="numba")
    a = ap.parse_args()
    print("| circuit | step h | measure | " + " | ".join(r[0] for r in RUNS) + " |")
    print("| --- | --- | --- |" + " --- |" * len(RUNS))
    for name, h in STEPS.items():
        cols: dict[str, list[str]] = {}
        for _label, kw, scale in RUNS:
            r, _ = T.ours(name, backend=a.backend, step=h * scale, **kw)
            w = T.spice(name, float(r["time"][-1]))
            for k, v in T.measures(name, r, w).items():
                cols.setdefault(k, []).append(f"{v:+.1e}" if "pointwise" not in k else f"{v:.1e}")
        for k, vals in cols.items():
            print(f"| {name} | {h * 1e6:g} us | {k} | " + " | ".join(vals) + " |", flush=True)


if __name__ == "__main__":
    main()
