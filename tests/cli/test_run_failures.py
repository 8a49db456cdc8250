"""Run-time failures: a clear error naming the relation and its line, the result up to the last
good step written (atomically, marked incomplete), exit status 1 — on both backends."""

import pytest
from click.testing import CliRunner

from eleves_cir.cli import main as cli
from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import RunError
from eleves_cir.results.formats import read_result
from eleves_cir.stepping.solver import run_options, simulate

from ..conftest import EXAMPLES, ROOT

DATA = ROOT / "tests" / "data"


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_newton_failure_names_time_step_and_relation(backend):
    net = compile_file(DATA / "newton_fail.cir").net
    with pytest.raises(RunError) as exc:
        simulate(net, options=run_options(net, backend=backend))
    msg = str(exc.value)
    assert "Newton did not converge at t = 0.001" in msg
    assert "step 10" in msg and "iterations" in msg and "residual norm" in msg
    assert "'X1.e1' (newton_fail.cir:5)" in msg
    part = exc.value.partial
    assert part.meta["complete"] is False
    assert part["time"][-1] == pytest.approx(0.9e-3)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_nan_stops_the_run_naming_the_relation(backend):
    net = compile_file(DATA / "nan_run.cir").net
    with pytest.raises(RunError) as exc:
        simulate(net, options=run_options(net, backend=backend))
    msg = str(exc.value)
    # the solver computes X1.y from the source (it is not part of the solved system): the error
    # names the place where it went bad; had it been solved, the relation that produced the NaN
    assert ("place 'X1.y' (nan_run.cir:4) became nan at t = 0.00085" in msg
            or ("is not a number" in msg and "'X1.e1' (nan_run.cir:5)" in msg)), msg
    assert exc.value.partial.meta["complete"] is False


def test_cli_writes_the_partial_result_and_exits_1(tmp_path):
    out = tmp_path / "r.csv"
    r = CliRunner().invoke(cli.main, ["run", str(DATA / "newton_fail.cir"), "-o", str(out),
                                      "--backend", "numpy"])
    assert r.exit_code == 1
    assert "Newton did not converge" in r.output and "Traceback" not in r.output
    res = read_result(out)
    assert res.meta["complete"] is False and "Newton" in res.meta["error"]
    assert res["time"][-1] < 1e-3
    assert not list(tmp_path.glob(".*tmp")), "no temporary file left behind"


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_ctrl_c_keeps_the_result_so_far(tmp_path, monkeypatch, backend):
    def interrupt(self, fraction):
        if fraction < 1.0:  # Ctrl-C at the first progress report before the end
            raise KeyboardInterrupt

    monkeypatch.setattr(cli._Progress, "__call__", interrupt)
    out = tmp_path / "r.npz"
    r = CliRunner().invoke(cli.main, ["run", str(EXAMPLES / "dc_motor.net"), "-o", str(out),
                                      "--backend", backend, "--progress"])
    assert r.exit_code == 1
    assert "interrupted" in r.output
    res = read_result(out)
    assert res.meta["complete"] is False
    assert 0 < res["time"][-1] < 0.5
