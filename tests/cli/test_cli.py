"""The elevesc command through click's CliRunner: compile, run to each format, --set, exit codes."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from eleves_cir.cli.main import main
from eleves_cir.results.formats import read_result

from ..conftest import EXAMPLES


@pytest.fixture
def runner():
    return CliRunner()


def test_compile_writes_the_net(runner, tmp_path):
    out = tmp_path / "m.net"
    r = runner.invoke(main, ["compile", str(EXAMPLES / "rc_step.cir"), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert out.read_text().startswith("eleves-net 2\n")
    assert out.read_text() == (EXAMPLES / "rc_step.net").read_text()


def test_compile_check_reports_a_stale_net(runner, tmp_path):
    net = tmp_path / "m.net"
    text = (EXAMPLES / "rc_step.net").read_text()
    net.write_text(text.replace("C1.C | tau/1000", "C1.C | tau/2000"))
    r = runner.invoke(main, ["compile", str(EXAMPLES / "rc_step.cir"), "-o", str(net), "--check"])
    assert r.exit_code == 1
    assert "-C1.C | tau/2000" in r.output and "+C1.C | tau/1000" in r.output
    net.write_text(text)
    r = runner.invoke(main, ["compile", str(EXAMPLES / "rc_step.cir"), "-o", str(net), "--check"])
    assert r.exit_code == 0, r.output


def test_compile_stats(runner, tmp_path):
    r = runner.invoke(main, ["compile", str(EXAMPLES / "dc_motor.cir"), "-o", str(tmp_path / "x.net"),
                             "--stats"])
    assert r.exit_code == 0
    assert "M1" in r.output and "dc_motor" in r.output
    row = next(ln for ln in r.output.splitlines() if ln.startswith("dc_motor"))
    assert row.split() == ["dc_motor", "1", "3"]


@pytest.mark.parametrize("suffix", [".csv", ".npz", ".mat", ".parquet"])
def test_run_to_each_format(runner, tmp_path, suffix):
    out = tmp_path / f"r{suffix}"
    r = runner.invoke(main, ["run", str(EXAMPLES / "rc_step.net"), "-o", str(out), "--backend", "numpy",
                             "--stop", "0.002"])
    assert r.exit_code == 0, r.output
    res = read_result(out)
    assert res.names == ["time", "vc", "i"]  # the order of the .output lines, not sorted
    assert res.meta["complete"] is True
    assert res["time"][-1] == pytest.approx(0.002)
    assert res["vc"][-1] == pytest.approx(10 * (1 - np.exp(-2)), rel=1e-5)


def test_run_a_cir_with_set(runner, tmp_path):
    out = tmp_path / "r.csv"
    r = runner.invoke(main, ["run", str(EXAMPLES / "rc_step.cir"), "-o", str(out), "--backend", "numpy",
                             "--set", "V=20", "--set", "tau=2m", "--stop", "0.002"])
    assert r.exit_code == 0, r.output
    res = read_result(out)
    assert res["vc"][-1] == pytest.approx(20 * (1 - np.exp(-1)), rel=1e-5)


def test_set_with_a_unit_word_is_checked(runner, tmp_path):
    out = tmp_path / "r.csv"
    ok = runner.invoke(main, ["run", str(EXAMPLES / "rc_step.cir"), "-o", str(out), "--backend",
                              "numpy", "--set", "V=20V", "--stop", "0.001"])
    assert ok.exit_code == 0, ok.output
    bad = runner.invoke(main, ["run", str(EXAMPLES / "rc_step.cir"), "-o", str(out), "--set",
                               "V=20H", "--stop", "0.001"])
    assert bad.exit_code == 2
    assert "does not match" in bad.output


def test_usage_errors_exit_2(runner, tmp_path):
    r = runner.invoke(main, ["run"])
    assert r.exit_code == 2
    r = runner.invoke(main, ["run", str(EXAMPLES / "rc_step.net"), "--set", "Vx=1"])
    assert r.exit_code == 2
    assert "did you mean 'V'" in r.output
    r = runner.invoke(main, ["run", str(EXAMPLES / "rc_step.net"), "-o", str(tmp_path / "r.txt")])
    assert r.exit_code == 2
    r = runner.invoke(main, ["compile", str(tmp_path / "missing.cir")])
    assert r.exit_code == 2
    r = runner.invoke(main, ["frobnicate"])
    assert r.exit_code == 2


def test_model_error_exits_1_with_position(runner, tmp_path):
    bad = tmp_path / "bad.cir"
    bad.write_text('.include "electrical.cir"\nR1 a gnd resistr R=1\nG0 gnd ground\n'
                   '.tran step=1u stop=1m\n')
    r = runner.invoke(main, ["compile", str(bad), "-o", str(tmp_path / "bad.net")])
    assert r.exit_code == 1
    assert "bad.cir:2:10: error: unknown component 'resistr'" in r.output
    assert "did you mean 'resistor'" in r.output
    assert "    R1 a gnd resistr R=1\n" in r.output and "^~~~~~~" in r.output
    assert "Traceback" not in r.output
    assert not (tmp_path / "bad.net").exists()


def test_check_command(runner):
    r = runner.invoke(main, ["check", str(EXAMPLES / "dc_motor.cir")])
    assert r.exit_code == 0, r.output
    assert "ok" in r.output


def test_lib_lists_and_shows(runner):
    r = runner.invoke(main, ["lib"])
    assert r.exit_code == 0
    assert "resistor" in r.output and "dc_motor" in r.output
    r = runner.invoke(main, ["lib", "dc_motor"])
    assert r.exit_code == 0
    assert "armature resistance" in r.output and "[V*s/rad]" in r.output
    r = runner.invoke(main, ["lib", "dc_motr"])
    assert r.exit_code == 2 and "did you mean 'dc_motor'" in r.output


def test_csv_metadata_goes_in_the_sidecar(runner, tmp_path):
    out = tmp_path / "r.csv"
    r = runner.invoke(main, ["run", str(EXAMPLES / "rl_step.net"), "-o", str(out), "--backend", "numpy"])
    assert r.exit_code == 0
    assert "metadata in r.csv.json" in r.output
    first = out.read_text().splitlines()[0]
    assert first.split(",")[0] == "time" and not first.startswith("#")
    side = json.loads((tmp_path / "r.csv.json").read_text())
    assert side["meta"]["complete"] is True
    assert side["table"] == "r.csv" and side["columns"] == first.split(",")
