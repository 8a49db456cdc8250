"""elevesc op, linearize and ac (issue 18) through click's CliRunner: what they print and write,
and the exit status of each bad input (1: the model has no answer, 2: the command line is wrong)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from eleves_cir.cli.main import main

from ..conftest import EXAMPLES

CIRCUITS = Path(__file__).parent.parent / "validation" / "circuits"
RLC = CIRCUITS / "ac_rlc.cir"


@pytest.fixture
def runner():
    return CliRunner()


def run(runner, *args):
    return runner.invoke(main, [str(a) for a in args])


def test_op_prints_places_by_instance_and_writes_json(runner, tmp_path):
    out = tmp_path / "op.json"
    r = run(runner, "op", CIRCUITS / "op_diode.cir", "-o", out)
    assert r.exit_code == 0, r.output
    assert "damped newton" in r.output and "\n  D1\n" in r.output
    assert "a.v" in r.output and " V" in r.output and " A" in r.output
    d = json.loads(out.read_text())
    assert d["places"]["a.v"]["value"] == pytest.approx(0.6928875986, rel=1e-9)
    assert d["outputs"]["vd"] == d["places"]["a.v"]["value"]


def test_op_set_and_time(runner, tmp_path):
    r = run(runner, "op", EXAMPLES / "dc_motor.cir", "--set", "V=24", "--time", "1m")
    assert r.exit_code == 0, r.output
    w = float(next(ln.split()[1] for ln in r.output.splitlines() if ln.strip().startswith("w ")))
    assert w == pytest.approx(0.05 * 24 / (0.5 * 1e-4 + 0.05 ** 2), rel=1e-9)


def test_op_without_equilibrium_exits_1(runner, tmp_path):
    p = tmp_path / "free.cir"
    p.write_text('.include "rotational.cir"\nJ1 s inertia J=0.5\nT1 s torque_source T=2\n'
                 ".tran step=1m stop=1\n")
    r = run(runner, "op", p)
    assert r.exit_code == 1
    assert "no equilibrium" in r.output and "'J1.w' cannot settle" in r.output
    assert "Traceback" not in r.output


def test_op_bad_output_suffix_exits_2(runner, tmp_path):
    r = run(runner, "op", RLC, "-o", tmp_path / "op.csv")
    assert r.exit_code == 2 and ".json" in r.output


def test_linearize_prints_modes_and_writes_npz(runner, tmp_path):
    out = tmp_path / "lin.npz"
    r = run(runner, "linearize", EXAMPLES / "dc_motor.cir", "--in", "Vs", "--out", "w,ia", "-o", out)
    assert r.exit_code == 0, r.output
    assert "2 states, 1 input, 2 outputs" in r.output and "damping" in r.output
    z = np.load(out)
    poles = np.roots([1.5e-3 * 2.5e-4, 1.5e-3 * 1e-4 + 0.5 * 2.5e-4, 0.5 * 1e-4 + 0.05 ** 2])
    assert np.allclose(np.sort(z["eigenvalues"].real), np.sort(poles), rtol=1e-9)
    assert list(z["outputs"]) == ["w", "ia"]


def test_linearize_at_a_time(runner, tmp_path):
    r = run(runner, "linearize", RLC, "--in", "V1", "--out", "vb", "--at", "0.2m",
            "-o", tmp_path / "lin.mat")
    assert r.exit_code == 0, r.output
    assert "the state at t = 0.0002 s of the transient" in r.output
    assert (tmp_path / "lin.mat").exists()


@pytest.mark.parametrize("args, message", [
    (["--in", "R1", "--out", "vb"], "not an independent source"),
    (["--in", "V9", "--out", "vb"], "no source instance or parameter"),
    (["--in", "V1", "--out", "vbb"], "did you mean 'vb'"),
    (["--in", "V1", "--out", "vb", "--at", "later"], "--at"),
    (["--in", "V1", "--out", "vb", "-o", "lin.csv"], ".npz or .mat"),
])
def test_linearize_bad_input_exits_2(runner, tmp_path, args, message):
    r = runner.invoke(main, ["linearize", str(RLC)] + [a if a != "lin.csv" else str(tmp_path / a)
                                                       for a in args])
    assert r.exit_code == 2, r.output
    assert message in r.output


def test_ac_from_the_netlist_directive(runner, tmp_path):
    out = tmp_path / "ac.csv"
    r = run(runner, "ac", RLC, "-o", out, "--plot", tmp_path / "bode")
    assert r.exit_code == 0, r.output
    lines = out.read_text().splitlines()
    assert lines[0] == ("freq_hz,vb_mag_db,vb_phase_deg,vb_re,vb_im,"
                        "il1_mag_db,il1_phase_deg,il1_re,il1_im")
    assert len(lines) == 1 + 81  # .ac dec 20 10 100k
    assert sorted(p.name for p in (tmp_path / "bode").iterdir()) == ["bode_il1.png", "bode_vb.png"]
    meta = json.loads((tmp_path / "ac.csv.json").read_text())
    assert meta["input"] == "V1" and meta["points"] == 81


def test_ac_options_override_the_directive(runner, tmp_path):
    out = tmp_path / "ac.csv"
    r = run(runner, "ac", RLC, "--in", "V1", "--out", "vc2", "--from", "1k", "--to", "10kHz",
            "--points-per-decade", "4", "-o", out)
    assert r.exit_code == 0, r.output
    lines = out.read_text().splitlines()
    assert lines[0].startswith("freq_hz,vc2_mag_db") and len(lines) == 1 + 5
    assert float(lines[1].split(",")[0]) == 1000.0


@pytest.mark.parametrize("args, message", [
    (["--from", "10k", "--to", "1k"], "reversed"),
    (["--from", "0", "--to", "1k"], "positive"),
    (["--from", "1V", "--to", "1k"], "not a unit of Hz"),
    (["--points-per-decade", "0"], "at least 1"),
    (["--in", "R1"], "not an independent source"),
    (["--out", "nothing"], "no output or place"),
    (["-o", "ac.txt"], ".csv"),
])
def test_ac_bad_input_exits_2(runner, tmp_path, args, message):
    r = runner.invoke(main, ["ac", str(RLC), "-o", str(tmp_path / "a.csv")]
                      + [a if a != "ac.txt" else str(tmp_path / a) for a in args])
    assert r.exit_code == 2, r.output
    assert message in r.output


def test_ac_without_a_range_exits_2(runner, tmp_path):
    r = run(runner, "ac", EXAMPLES / "rc_step.cir", "--in", "V1", "--out", "vc",
            "-o", tmp_path / "a.csv")
    assert r.exit_code == 2 and "--from" in r.output


def test_run_from_op(runner, tmp_path):
    out = tmp_path / "r.csv"
    r = run(runner, "run", EXAMPLES / "dc_motor.cir", "--from-op", "--stop", "0.01", "-o", out,
            "--backend", "numpy")
    assert r.exit_code == 0, r.output
    w = np.loadtxt(out, delimiter=",", skiprows=1, usecols=2)
    assert np.allclose(w, 0.05 * 12 / (0.5 * 1e-4 + 0.05 ** 2), rtol=1e-9)
    meta = json.loads((tmp_path / "r.csv.json").read_text())["meta"]
    assert meta["initial_point"].startswith("the operating point")
