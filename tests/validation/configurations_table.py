"""Print the comparison table of docs/configurations.md: integral traction, traction (front),
propulsion (rear) and the fault run (motor 1's inverter open at 20 s), each netlist compiled and
run over the spec's 35 s with the numba backend.

    python -m tests.validation.configurations_table          (from the repository's root)
"""

from __future__ import annotations

import sys
import time

from .test_ev_configurations import CONFIGURATIONS, mean_over, metrics, run_configuration


def table() -> str:
    rows = {}
    for name in CONFIGURATIONS:
        t0 = time.perf_counter()
        res = run_configuration(name)
        rows[name] = metrics(res) | {"r_late": mean_over(res, "r", 25.0, 35.0)}
        print(f"{name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    t5_full = rows["integral"]["t5"]
    lines = ["| configuration | netlist | time to 5 m/s (s) | ratio to integral | vx at 7 s (m/s) "
             "| vx at 35 s (m/s) | mean r, 20-35 s (rad/s) | mean r, 25-35 s (rad/s) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, (netlist, label) in CONFIGURATIONS.items():
        m = rows[name]
        lines.append(f"| {label} | `netlists/{netlist}` | {m['t5']:.3f} | {m['t5'] / t5_full:.3f} "
                     f"| {m['vx7']:.3f} | {m['vx35']:.3f} | {m['r_turn']:.4f} | {m['r_late']:.4f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(table())
