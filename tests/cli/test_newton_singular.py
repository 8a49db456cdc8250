"""A step whose Newton iterate makes the matrix singular, in a net whose relations are regular,
is said to be that, not "dependent relations" (found by an outside check).

A half-wave rectifier of an exponential-law diode (Is = 1e-14 A, Vt = 25 mV) at 1 ms steps of a
50 Hz sine: the first Newton iterate puts the source's 3.09 V on the diode, whose conductance
there (1.9e41 S) swamps the 1 ohm and the capacitor's 0.2 S in rounding, and the factorisation
fails. The message used to say that relations 'CL.e2' and 'Rs.e1' were dependent ("a node that
nothing holds, ideal sources in conflict"), naming the smallest singular vector of the
initialisation's matrix, which is regular (its singular values' ratio 0.99999). Since the
sub-steps (a grid step whose Newton fails is taken again in halves), that net runs: its first
step in 7 sub-steps. The message is for what ten halvings do not rescue: the same diode with
Vt = 100 uV (an exponential 250 times steeper), in the compiled kernel.
"""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from eleves_cir.cli import main as cli
from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import RunError
from eleves_cir.stepping.solver import run_options, simulate
from tests.circuits import DEXP, HALFWAVE_DEXP

HALFWAVE = ("* half-wave rectifier, exponential-law diode, RC load\n"
            '.include "electrical.cir"\n' + DEXP + HALFWAVE_DEXP + ".tran step=1m stop=20m\n")


@pytest.fixture(scope="module")
def halfwave(tmp_path_factory):
    path = tmp_path_factory.mktemp("halfwave") / "halfwave.cir"
    path.write_text(HALFWAVE, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def steep(tmp_path_factory):
    """The same rectifier with Vt = 100 uV: no sub-step of the first step converges."""
    path = tmp_path_factory.mktemp("steep") / "steep.cir"
    path.write_text(HALFWAVE.replace("Vt = 25m", "Vt = 100u"), encoding="utf-8")
    return path


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_the_rectifier_runs_at_1ms_in_sub_steps(halfwave, backend):
    """At 1 ms the first step's Newton fails and sub-steps take it; the run reaches its end,
    the capacitor charged to the source's peak less the diode's drop, within 2 % of a run at
    0.1 ms where no step needs sub-steps."""
    net = compile_file(halfwave).net
    r = simulate(net, options=run_options(net, backend=backend))
    assert r.meta["complete"] is True and r.meta["substepped_steps"] >= 1
    fine = simulate(net, options=run_options(net, backend=backend, step=1e-4, interval=1e-3))
    assert fine.meta["substepped_steps"] == 0
    assert abs(r["vk"].max() - fine["vk"].max()) < 0.02 * fine["vk"].max()


def test_singular_newton_iterate_is_not_called_dependent_relations(steep):
    """The compiled kernel (chord Newton) finds no sub-step that converges; the numpy
    reference (full Newton) takes the first step in 1024 sub-steps and runs."""
    backend = "numba"
    net = compile_file(steep).net
    with pytest.raises(RunError) as exc:
        simulate(net, options=run_options(net, backend=backend))
    msg = str(exc.value)
    assert "singular system at t = " in msg and "halved 10 times" in msg
    assert "Newton iteration" in msg and "initialisation's matrix is regular" in msg, msg
    assert "dependent" not in msg and "CL.e2" not in msg, msg
    assert "smaller step" in (exc.value.diagnostics[0].hint or "")
    assert exc.value.partial.meta["complete"] is False


def test_the_same_net_runs_at_a_smaller_step(halfwave):
    """What the hint says holds: at 0.2 ms the same net runs to its end."""
    net = compile_file(halfwave).net
    r = simulate(net, options=run_options(net, backend="numba", step=2e-4))
    assert r.meta["complete"] is True
    assert 8.0 < r["vk"].max() < 10.0  # the capacitor charged to the peak less the diode's drop


def test_cli_reports_it_without_a_traceback(steep, tmp_path):
    r = CliRunner().invoke(cli.main, ["run", str(steep), "-o", str(tmp_path / "r.csv")])
    assert r.exit_code == 1
    assert "Traceback" not in r.output
    assert "hint: a smaller step" in r.output
