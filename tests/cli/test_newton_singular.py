"""A step whose Newton iterate makes the matrix singular, in a net whose relations are regular,
is said to be that, not "dependent relations" (found by an outside check).

A half-wave rectifier of an exponential-law diode (Is = 1e-14 A, Vt = 25 mV) at 1 ms steps of a
50 Hz sine: the first Newton iterate puts the source's 3.09 V on the diode, whose conductance
there (1.9e41 S) swamps the 1 ohm and the capacitor's 0.2 S in rounding, and the factorisation
fails. The message used to say that relations 'CL.e2' and 'Rs.e1' were dependent ("a node that
nothing holds, ideal sources in conflict"), naming the smallest singular vector of the
initialisation's matrix, which is regular (its singular values' ratio 0.99999). Both backends.
"""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from eleves_cir.cli import main as cli
from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import RunError
from eleves_cir.stepping.solver import run_options, simulate

HALFWAVE = """* half-wave rectifier, exponential-law diode, RC load
.include "electrical.cir"
.component dexp (p n : electrical)
  .param Is = 1e-14 [A]
  .param Vt = 25m [V]
  p.i = Is*(exp((p.v - n.v)/Vt) - 1)
  n.i = -p.i
.ends
V1 s 0 vsine VA=10 f=50
Rs s a resistor R=1
D1 a k dexp
RL k 0 resistor R=1k
CL k 0 capacitor C=100u
.output vk = k.v
.tran step=1m stop=20m
"""


@pytest.fixture(scope="module")
def halfwave(tmp_path_factory):
    path = tmp_path_factory.mktemp("halfwave") / "halfwave.cir"
    path.write_text(HALFWAVE, encoding="utf-8")
    return path


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_singular_newton_iterate_is_not_called_dependent_relations(halfwave, backend):
    net = compile_file(halfwave).net
    with pytest.raises(RunError) as exc:
        simulate(net, options=run_options(net, backend=backend))
    msg = str(exc.value)
    assert "singular system at t = 0.001 s" in msg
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


def test_cli_reports_it_without_a_traceback(halfwave, tmp_path):
    r = CliRunner().invoke(cli.main, ["run", str(halfwave), "-o", str(tmp_path / "r.csv")])
    assert r.exit_code == 1
    assert "Traceback" not in r.output
    assert "hint: a smaller step" in r.output
