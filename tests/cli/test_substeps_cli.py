"""The run line counts the grid steps taken in sub-steps after a failed Newton (issue 18), and
only when there are some."""

import pytest
from click.testing import CliRunner

from eleves_cir.cli import main as cli
from eleves_cir.results.formats import read_result

from ..conftest import EXAMPLES
from ..validation.test_substeps import DIODE, STEP_INTO_DIODE


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_the_run_line_says_how_many_steps_were_substepped(tmp_path, backend):
    src = tmp_path / "step_into_diode.cir"
    src.write_text(STEP_INTO_DIODE.format(diode=DIODE, source="R1 in d resistor R=1k"),
                   encoding="utf-8")
    out = tmp_path / "r.csv"
    r = CliRunner().invoke(cli.main, ["run", str(src), "-o", str(out), "--backend", backend])
    assert r.exit_code == 0, r.output
    assert "20 steps (1 of them in 8 sub-steps, where Newton failed at the full step)" in r.output
    meta = read_result(out).meta
    assert meta["substepped_steps"] == 1 and meta["substeps"] == 8


def test_a_run_without_substeps_does_not_mention_them(tmp_path):
    out = tmp_path / "r.csv"
    r = CliRunner().invoke(cli.main, ["run", str(EXAMPLES / "rc_step.cir"), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "sub-step" not in r.output
    assert read_result(out).meta["substeps"] == 0
