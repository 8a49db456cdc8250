"""Random switched networks of the wide family (tests/validation/test_ill_conditioned.py:
resistors 1 nΩ ... 1 PΩ, switches 1 pΩ / 1e18 Ω) against exact rational solutions: how many
runs come out complete and wrong with the compiler's reductions, without and with the checks
after the run (eleves_cir/stepping/accuracy.py).  Not a test: a table.

    python benchmarks/switched_scan.py [--seeds 200] [--backend numpy]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import tempfile
import warnings

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from eleves_cir.errors import RunError  # noqa: E402
from eleves_cir.stepping import accuracy  # noqa: E402
from eleves_cir.stepping.solver import run_options, simulate  # noqa: E402
from tests.validation.test_ill_conditioned import (  # noqa: E402
    WIDE,
    _compile,
    _network_error,
    _switched_network,
)


def _outcome(c, voltages, backend: str) -> str:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = simulate(c.net, options=run_options(c.net, backend=backend))
    except RunError:
        return "stopped"
    if _network_error(r, voltages) > 1.0:
        return "wrong"
    return "again" if r.meta.get("explicit_elimination") else "right"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--backend", default="numpy")
    a = ap.parse_args()
    counts = {"off": {}, "on": {}}
    wrong: dict[str, list[int]] = {"off": [], "on": []}
    checks = accuracy.inexact_place, accuracy.unmet_relation
    with tempfile.TemporaryDirectory() as d:
        for seed in range(a.seeds):
            text, voltages = _switched_network(seed, **WIDE)
            c = _compile(pathlib.Path(d), f"wide{seed}", text)
            for mode in ("off", "on"):
                if mode == "off":
                    accuracy.inexact_place = accuracy.unmet_relation = lambda *x, **k: None
                else:
                    accuracy.inexact_place, accuracy.unmet_relation = checks
                got = _outcome(c, voltages, a.backend)
                counts[mode][got] = counts[mode].get(got, 0) + 1
                if got == "wrong":
                    wrong[mode].append(seed)
    accuracy.inexact_place, accuracy.unmet_relation = checks
    print(f"{a.seeds} nets, backend {a.backend}; 'again': taken again with every place solved")
    print(f"{'checks':8} {'right':>6} {'again':>6} {'stopped':>8} {'wrong':>6}  wrong seeds")
    for mode in ("off", "on"):
        k = counts[mode]
        print(f"{mode:8} {k.get('right', 0):6d} {k.get('again', 0):6d} {k.get('stopped', 0):8d} "
              f"{k.get('wrong', 0):6d}  {wrong[mode]}")


if __name__ == "__main__":
    main()
