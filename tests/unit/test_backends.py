"""The compiled backend (numba kernel) and the numpy reference give the same results: 1e-9 of
each column's peak on every example (issue 6), on a horizon that keeps the suite short.

The kernel takes chord (modified) Newton steps and the reference full Newton steps: both stop
within the Newton tolerance of the same discrete solution, so the nonlinear nets are run with a
tolerance of 1e-11 here, well below the 1e-9 asked of the agreement."""

import numpy as np
import pytest

from eleves_cir.net import load_net
from eleves_cir.stepping.solver import run_options, simulate

from ..conftest import EXAMPLES, NETLISTS

# example -> stop time [s] used here (the full runs are exercised by their own tests)
CASES = {"rc_step": None, "rl_step": None, "rlc_series": None, "dc_motor": 0.1,
         "buck_switched": 2e-3, "buck_avg": 5e-3, "hysteresis_rl": 10e-3, "dc_motor_fault": 0.32}


# nonlinear nets: path under netlists/ -> stop time [s]
NONLINEAR = {"ev4wd_paper.net": 0.05, "ev4wd_paper_hysteresis.net": 2e-3,
             **{f"examples/validation/{p.name}": 0.02
                for p in sorted((NETLISTS / "examples" / "validation").glob("*.net"))}}
# a three-phase hysteresis controller with its switching instants located: the instants depend
# on the state continuously, and the phases' interplay amplifies a difference of rounding about
# 4.4 times a millisecond (measured: 1e-13 of the peak at 10 ms, 1.3e-7 at 20 ms between the
# backends; before, firing on the grid absorbed it until a decision flipped): 10 ms here
NONLINEAR["examples/validation/motor_hysteresis.net"] = 0.01


def _compare(net, stop, **kw):
    runs = {b: simulate(net, options=run_options(net, stop=stop, backend=b, **kw))
            for b in ("numpy", "numba")}
    return runs


@pytest.mark.parametrize("name", sorted(NONLINEAR))
def test_numba_agrees_with_numpy_on_nonlinear_nets(name):
    net = load_net(NETLISTS / name)
    step = net.analysis_dict.get("step")
    stop = max(NONLINEAR[name], 20 * step)
    stop = round(stop / step) * step
    runs = _compare(net, stop, rtol=1e-11, atol=1e-11)
    a, b = runs["numpy"], runs["numba"]
    assert b.meta["stepping"] == "compiled kernel"
    # columns that are zero in exact arithmetic (the lateral motion of a car driving straight,
    # the star point of a symmetric machine) carry rounding only: 1e-12 of the largest column
    floor = 1e-12 * max(np.max(np.abs(a[c])) for c in a.names if c != "time")
    for col in a.names:
        peak = max(np.max(np.abs(a[col])), 1e-300)
        err = np.max(np.abs(a[col] - b[col]))
        assert err <= 1e-9 * peak + floor, f"{name}.{col}: {err:.3g} vs peak {peak:.3g}"


@pytest.mark.parametrize("name", sorted(CASES))
def test_numba_agrees_with_numpy(name):
    path = EXAMPLES / f"{name}.net"
    if not path.exists():
        pytest.skip(f"{name}.net not present")
    net = load_net(path)
    stop = CASES[name]
    runs = _compare(net, stop)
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


@pytest.mark.parametrize("name", ["ev4wd_paper.net", "ev4wd_paper_hysteresis.net"])
def test_chunks_do_not_change_the_steps(name, monkeypatch):
    """The compiled run is cut into chunks whose length depends on the machine's speed; the
    kernel's factorisations and choices are kept across them, so chunks of 37 steps give the
    same steps (Newton iterations, factorisations) and the same numbers to the bit as one call."""
    from eleves_cir.stepping.solver import _CompiledRun
    net = load_net(NETLISTS / name)
    step = net.analysis_dict["step"]
    opts = run_options(net, stop=3000 * step, backend="numba")
    runs = []
    for first, seconds in ((37, 0.0), (10 ** 6, 0.2)):
        monkeypatch.setattr(_CompiledRun, "FIRST_CHUNK", first)
        monkeypatch.setattr(_CompiledRun, "CHUNK_SECONDS", seconds)
        runs.append(simulate(net, options=opts))
    a, b = runs
    for key in ("newton_iterations", "factorisations", "firings"):
        assert a.meta[key] == b.meta[key], key
    for col in a.names:
        assert np.array_equal(a[col], b[col]), col


def test_generated_lu_gives_the_kernels_numbers_to_the_bit(monkeypatch):
    """The kernel switches to the generated sparse LU after a chunk, when the cost model says it
    pays (over the paper's 35 s it does; here it is made free, so that 1 s of the run uses it
    from step 2,000 on); with it made too dear to compile, the run is the same to the bit."""
    from eleves_cir.stepping import solver
    net = load_net(NETLISTS / "ev4wd_paper.net")
    opts = run_options(net, stop=1.0, backend="numba")
    monkeypatch.setattr(solver, "LU_COMPILE_BASE", 0.0)
    monkeypatch.setattr(solver, "LU_COMPILE_PER_FLOP", 0.0)
    with_gen = simulate(net, options=opts)
    assert with_gen.meta["generated_lu_from_step"] == solver._CompiledRun.FIRST_CHUNK
    monkeypatch.setattr(solver, "LU_COMPILE_BASE", 1e9)
    without = simulate(net, options=opts)
    assert without.meta["generated_lu_from_step"] is None
    for key in ("newton_iterations", "factorisations"):
        assert with_gen.meta[key] == without.meta[key], key
    for col in with_gen.names:
        assert np.array_equal(with_gen[col], without[col]), col


@pytest.mark.parametrize("name", ["ev4wd_paper.net", "ev4wd_paper_hysteresis.net",
                                  "examples/buck_switched.net"])
def test_sparse_reference_agrees_with_the_kernel(name, monkeypatch):
    """Above solver.DENSE_LIMIT places the reference loop keeps its matrices sparse (the path of
    nets too large for the kernel); with the limit lowered, these nets take it: the nonlinear
    paper EV, its switched version (firings, re-initialisations) and the switched buck."""
    from eleves_cir.stepping import solver
    monkeypatch.setattr(solver, "DENSE_LIMIT", 4)
    net = load_net(NETLISTS / name)
    step = net.analysis_dict["step"]
    stop = round(max(NONLINEAR.get(name, 2e-3), 20 * step) / step) * step
    runs = _compare(net, stop, rtol=1e-11, atol=1e-11)
    a, b = runs["numpy"], runs["numba"]
    assert a.meta["stepping"].startswith("python") and b.meta["stepping"] == "compiled kernel"
    # the sparse Jacobian is the dense one: the same Newton iterations as the dense reference
    monkeypatch.setattr(solver, "DENSE_LIMIT", 10 ** 6)
    dense = simulate(net, options=run_options(net, stop=stop, backend="numpy", rtol=1e-11, atol=1e-11))
    assert dense.meta["newton_iterations"] == a.meta["newton_iterations"]
    floor = 1e-12 * max(np.max(np.abs(a[c])) for c in a.names if c != "time")
    for col in a.names:
        peak = max(np.max(np.abs(a[col])), 1e-300)
        err = np.max(np.abs(a[col] - b[col]))
        assert err <= 1e-9 * peak + floor, f"{name}.{col}: {err:.3g} vs peak {peak:.3g}"
