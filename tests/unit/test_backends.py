"""The compiled backend (numba kernel) and the numpy reference give the same results: 1e-9 of
each column's peak on every example (issue 6), on a horizon that keeps the suite short."""

import numpy as np
import pytest

from eleves_cir.net import load_net
from eleves_cir.solver import run_options, simulate

from ..conftest import EXAMPLES

# example -> stop time [s] used here (the full runs are exercised by their own tests)
CASES = {"rc_step": None, "rl_step": None, "rlc_series": None, "dc_motor": 0.1,
         "buck_switched": 2e-3, "buck_avg": 5e-3, "hysteresis_rl": 10e-3, "dc_motor_fault": 0.32}


@pytest.mark.parametrize("name", sorted(CASES))
def test_numba_agrees_with_numpy(name):
    path = EXAMPLES / f"{name}.net"
    if not path.exists():
        pytest.skip(f"{name}.net not present")
    net = load_net(path)
    stop = CASES[name]
    runs = {b: simulate(net, options=run_options(net, stop=stop, backend=b)) for b in ("numpy", "numba")}
    a, b = runs["numpy"], runs["numba"]
    assert a.meta["backend"] == "numpy" and b.meta["backend"] == "numba"
    assert a.names == b.names
    # firing counts may differ by a firing pair that cancels within one step (a guard at its
    # threshold to rounding); the trajectories must not
    assert abs(a.meta["firings"] - b.meta["firings"]) <= max(2, 0.02 * a.meta["firings"])
    for col in a.names:
        peak = max(np.max(np.abs(a[col])), 1e-300)
        err = np.max(np.abs(a[col] - b[col]))
        assert err <= 1e-9 * peak, f"{name}.{col}: {err:.3g} vs peak {peak:.3g}"
