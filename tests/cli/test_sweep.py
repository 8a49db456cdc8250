"""`elevesc sweep`: every row is the run `elevesc run --set` makes of the same values, bit for
bit; `--jobs 2` gives the table `--jobs 1` gives; failed runs are rows; a journal makes a sweep
resumable; every bad input is refused before any run, with the tool's errors; the table's
formats, metadata and plots; the Python API."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

import eleves_cir
from eleves_cir.analyses.sweep import journal_path, read_study
from eleves_cir.cli.main import main
from eleves_cir.results.formats import read_result

from ..circuits import RC_SWEPT
from ..conftest import NETLISTS
from ..tables import assert_same_study

RC = ("* an RC step, two parameters, its own metrics\n" + RC_SWEPT +
      ".metric t63 = time_to(vc, 0.632*V) [s]\n.tran step=10u stop=5m interval=20u\n")
METRICS = ["q=integral(i) [C]", "i_mean=mean(i, 1m, 4m)", "vmax=max(vc)"]
GRID = ["--grid", "V=5,10V,20", "--grid", "tau=0.5m:2m:3"]

# a root of a sine: it fails (NaN) when the offset lets the sine go below zero
FAILING = """* sqrt of a sine plus an offset: NaN once it goes negative
.include "electrical.cir"
.param off = 2 [V]
.component root (p n : electrical)
  .param off [V]
  .var y [V]
  y = sqrt(p.v - n.v + off)
  p.i = 0
  n.i = 0
.ends
V1 a gnd vsine VA=1 f=500 phase=0.5
X1 a gnd root off=off
G0 gnd ground
.output y = X1.y
.metric y_end = final(y)
.tran step=10u stop=2m
"""


@pytest.fixture(scope="module")
def rc(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    p = d / "rc.cir"
    p.write_text(RC, encoding="utf-8")
    return p


def _sweep(args, ok=(0,)):
    r = CliRunner().invoke(main, ["sweep", *map(str, args)])
    assert r.exit_code in ok, r.output
    return r


@pytest.fixture(scope="module")
def study(rc, tmp_path_factory):
    """The reference study: jobs 1 (in this process), with the series."""
    d = tmp_path_factory.mktemp("study")
    out, series = d / "s.parquet", d / "series"
    r = _sweep([rc, *GRID, *sum((["--metric", m] for m in METRICS), []), "-o", out,
                "--series", series, "--jobs", "1"])
    df, meta = read_study(out)
    return df, meta, series, r


def test_the_table_has_a_row_a_run_in_the_plan_order(study):
    df, meta, _, r = study
    assert list(df.columns) == ["run_id", "model", "V", "tau", "q", "i_mean", "vmax", "v_end",
                                "t63", "status", "steps", "wall_s"]
    assert len(df) == 9 and df["run_id"].is_unique
    assert list(df["V"]) == [5.0] * 3 + [10.0] * 3 + [20.0] * 3  # the first --grid outermost
    assert list(df["tau"][:3]) == [0.0005, 0.00125, 0.002]       # LO:HI:N, ends included
    assert set(df["status"]) == {"ok"} and set(df["steps"]) == {500}
    assert meta["units"]["V"] == "V" and meta["units"]["tau"] == "s"
    assert meta["units"]["q"] == "C" and meta["units"]["t63"] == "s" and meta["units"]["vmax"] == "V"
    assert meta["metrics"]["t63"] == {"rc": "time_to(vc, 0.632*V)"}
    assert "9 runs (9 run now, 0 from the journal)" in r.output
    # a physical check: the charge through R is C·V(1 - e^(-T/τ)), within the trapezoidal error
    for _, row in df.iterrows():
        want = row["tau"] / 1e3 * row["V"] * (1 - math.exp(-5e-3 / row["tau"]))
        assert row["q"] == pytest.approx(want, rel=2e-3)


def test_every_row_is_the_run_of_the_same_values_bit_for_bit(study, rc, tmp_path):
    df, _, series, _ = study
    for k in (0, 4, 8):
        row = df.iloc[k]
        out = tmp_path / f"run{k}.parquet"
        r = CliRunner().invoke(main, ["run", str(rc), "--set", f"V={float(row['V'])!r}", "--set",
                                      f"tau={float(row['tau'])!r}", "-o", str(out), "--summary"])
        assert r.exit_code == 0, r.output
        res = read_result(out)
        own = res.meta["summary"]["metrics"]  # the net's metrics, computed by `run --summary`
        assert own["v_end"] == row["v_end"] and own["t63"] == row["t63"]
        kept = read_result(series / f"{row['run_id']}.parquet")  # --series keeps the same result
        assert kept.names == res.names
        for c in res.names:
            assert np.array_equal(kept[c], res[c]), c
        from eleves_cir.analyses import metrics as M
        for m in METRICS:
            mm = M.parse_option(m)
            assert M.evaluate(mm, res, {"V": row["V"], "tau": row["tau"]}) == row[mm.name]
        assert kept.meta["run_id"] == row["run_id"] and kept.meta["model"] == "rc"


def test_two_jobs_give_the_table_of_one(study, rc, tmp_path):
    out = tmp_path / "two.csv"
    _sweep([rc, *GRID, *sum((["--metric", m] for m in METRICS), []), "-o", out, "--jobs", "2"])
    df, meta = read_study(out)
    assert_same_study(df, study[0])
    assert meta["units"] == study[1]["units"]
    side = json.loads((tmp_path / "two.csv.json").read_text())
    assert side["table"] == "two.csv" and side["rows"] == 9 and side["meta"]["kind"] == "study"


def test_the_same_command_again_runs_nothing(study, rc, tmp_path):
    out = tmp_path / "again.parquet"
    args = [rc, "--grid", "V=5,10", "-o", out, "--jobs", "1"]
    _sweep(args)
    first = read_study(out)[0]
    out.unlink()  # the table lost, its journal kept
    r = _sweep(args)
    assert "(0 run now, 2 from the journal)" in r.output
    assert_same_study(read_study(out)[0], first)
    # one more value: only its run is made
    r = _sweep([rc, "--grid", "V=5,10,15", "-o", out, "--jobs", "1"])
    assert "(1 run now, 2 from the journal)" in r.output
    # other metrics: the runs are made again (a record is kept for its metrics)
    r = _sweep([rc, "--grid", "V=5,10", "--metric", "vmax=max(vc)", "-o", out, "--jobs", "1"])
    assert "(2 run now, 0 from the journal)" in r.output


def test_a_torn_journal_line_is_skipped(rc, tmp_path):
    out = tmp_path / "torn.parquet"
    args = [rc, "--grid", "V=5,10,20", "-o", out, "--jobs", "1"]
    _sweep(args)
    j = journal_path(out)
    lines = j.read_text().splitlines(True)
    j.write_text("".join(lines[:-1]) + lines[-1][:25])  # the last record cut in the middle
    r = _sweep(args)
    assert "(1 run now, 2 from the journal)" in r.output
    df = read_study(out)[0]
    assert df["run_id"].is_unique and len(df) == 3
    lines = j.read_text().splitlines()[1:]
    assert lines[2] == lines[-2][:25]  # the torn line is left, alone on its line
    recs = [json.loads(ln) for k, ln in enumerate(lines) if k != 2]
    assert sorted(r["run_id"] for r in recs) == sorted(df["run_id"])


def test_failed_runs_are_rows_and_the_exit_status_says_how_many(tmp_path):
    p = tmp_path / "root.cir"
    p.write_text(FAILING, encoding="utf-8")
    out = tmp_path / "f.parquet"
    r = _sweep([p, "--grid", "off=0.5,2,0.2", "-o", out, "--jobs", "1"], ok=(1,))
    assert "2 of 3 runs failed" in r.output
    df = read_study(out)[0]
    assert list(df["status"] == "ok") == [False, True, False]
    assert "'X1.y'" in df["status"][0] and "became nan" in df["status"][0]
    assert math.isnan(df["y_end"][0]) and df["y_end"][1] == pytest.approx(math.sqrt(2 + math.sin(
        2 * math.pi * 500 * 2e-3 + 0.5)), rel=1e-9)
    assert 0 < df["steps"][0] < 200 and df["steps"][1] == 200  # the steps made before it failed


@pytest.mark.parametrize("args, message, hint", [
    (["--grid", "Vv=1,2"], "--grid Vv: 'X' has no parameter 'Vv'", "did you mean 'V'"),
    (["--grid", "V=1A,2A"], "--grid V: '1A'", "the parameter's unit is V"),
    (["--grid", "V=2:1:3"], "a reversed range (HI = 1 is below LO = 2)", None),
    (["--grid", "V=1:1:3"], "an empty range (LO = HI = 1)", None),
    (["--grid", "V=1:2:0"], "an empty range (N = 0)", None),
    (["--grid", "V=1:2"], "--grid V: '1:2': a range is LO:HI:N or LO:HI:N:log", None),
    (["--grid", "V=1:2:3:lin"], "a range is LO:HI:N or LO:HI:N:log", None),
    (["--grid", "V="], "--grid V: no values", None),
    (["--sample", "V=3:1", "--samples", "4"], "a reversed range", None),
    (["--sample", "V=1:2:3", "--samples", "4"], "--sample V: '1:2:3': a box is LO:HI or "
     "LO:HI:log", None),
    (["--sample", "V=1:3"], "--sample needs --samples N", None),
    (["--grid", "V=1,2", "--set", "V=3"], "'V' is already given by --grid", None),
    (["--set", "tauu=1m"], "--set tauu: 'X' has no parameter 'tauu'", "did you mean 'tau'"),
    (["--metric", "m=mean(ii, 1m, 2m)"], "--metric m:1:6: error: metric 'm': unknown column "
     "or parameter 'ii'", "did you mean 'i'"),
    (["--metric", "m=avg(vc)"], "--metric m:1:1: error: unknown function 'avg'", None),
    (["--metric", "m=vc*2"], "the column 'vc' stands outside a reduction", None),
    (["--metric", "V=final(vc)", "--grid", "V=1,2"], "the metric 'V' has the name of a swept", None),
])
def test_bad_input_is_refused_before_any_run(rc, tmp_path, args, message, hint):
    out = tmp_path / "bad.parquet"
    r = CliRunner().invoke(main, ["sweep", str(rc), *args, "-o", str(out)])
    assert r.exit_code == 2, r.output
    text = r.output.replace(str(rc), "X")
    assert message in text, text
    if hint:
        assert hint in text
    assert "Traceback" not in text
    assert not out.exists() and not journal_path(out).exists()  # nothing ran


def test_a_metric_error_shows_the_expression_with_a_caret(rc, tmp_path):
    r = CliRunner().invoke(main, ["sweep", str(rc), "--metric", "t5=time_to(vcc, 5)", "-o",
                                  str(tmp_path / "x.csv")])
    assert r.exit_code == 2
    lines = r.output.splitlines()
    k = next(i for i, ln in enumerate(lines) if "unknown column or parameter 'vcc'" in ln)
    assert lines[k].startswith("--metric t5:1:9: error:")
    assert lines[k + 1].strip() == "time_to(vcc, 5)" and lines[k + 2].strip() == "^~~"


def test_a_parameter_that_one_model_lacks_is_named_with_the_model(rc, tmp_path):
    other = tmp_path / "rl.cir"
    other.write_text((NETLISTS / "examples" / "rl_step.cir").read_text(), encoding="utf-8")
    r = CliRunner().invoke(main, ["sweep", str(rc), str(other), "--grid", "tau=1m,2m", "-o",
                                  str(tmp_path / "x.csv")])
    assert r.exit_code == 2
    assert f"--grid tau: '{other}' has no parameter 'tau' (the other models have it)" in r.output


def test_several_models_are_one_more_axis(rc, tmp_path):
    a = tmp_path / "rc_a.cir"
    a.write_text(RC.replace("R=1k", "R=2k"), encoding="utf-8")
    out = tmp_path / "m.parquet"
    _sweep([rc, a, "--grid", "V=5,10", "-o", out, "--jobs", "1"])
    df, meta = read_study(out)
    assert list(df["model"]) == ["rc", "rc", "rc_a", "rc_a"]
    assert set(meta["models"]) == {"rc", "rc_a"}
    assert df["t63"][2] == pytest.approx(2 * df["t63"][0], rel=1e-3)  # twice the resistance


def test_samples_are_repeatable_and_inside_their_box(rc, tmp_path):
    tables = []
    for k, method in enumerate(("sobol", "sobol", "lhs", "random")):
        out = tmp_path / f"q{k}.parquet"
        _sweep([rc, "--sample", "V=1:20", "--sample", "tau=0.5m:2m:log", "--samples", "4",
                "--method", method, "--seed", "7", "-o", out, "--jobs", "1"])
        tables.append(read_study(out)[0])
    assert_same_study(tables[0], tables[1])  # the same seed, the same points, the same runs
    for df in tables:
        assert len(df) == 4 and df["V"].between(1, 20).all() and df["tau"].between(5e-4, 2e-3).all()
    assert not np.array_equal(tables[0]["V"], tables[2]["V"])
    assert not np.array_equal(tables[2]["V"], tables[3]["V"])


def test_no_progress_bar_off_a_terminal_and_one_when_asked(rc, tmp_path):
    r = _sweep([rc, "--grid", "V=5,10", "-o", tmp_path / "a.csv", "--jobs", "1"])
    assert "\r[" not in r.output
    r = _sweep([rc, "--grid", "V=5,10", "-o", tmp_path / "b.csv", "--jobs", "1", "--progress"])
    assert "\r[###############...............] 1/2 runs, 0 failed, 1 to go" in r.output
    assert "2/2 runs, 0 failed, 0 to go" in r.output


def test_plots_of_a_study(study, tmp_path):
    from eleves_cir.analyses.sweep import write_table
    src = tmp_path / "s.csv"
    write_table(study[0], src, study[1])
    for args in (["-x", "V", "-y", "t63"], ["-x", "tau", "-y", "q", "--hue", "V"],
                 ["-x", "V", "-y", "tau", "-z", "q"]):
        fig = tmp_path / f"{args[1]}_{args[3]}.png"
        r = CliRunner().invoke(main, ["plot", str(src), *args, "-o", str(fig)])
        assert r.exit_code == 0, r.output
        assert fig.read_bytes()[:4] == b"\x89PNG"
    r = CliRunner().invoke(main, ["plot", str(src), "-x", "V", "-y", "tt63", "-o",
                                  str(tmp_path / "x.png")])
    assert r.exit_code == 2 and "no column 'tt63'" in r.output and "'t63'" in r.output
    r = CliRunner().invoke(main, ["plot", str(src), "-x", "V", "-y", "q", "-z", "t63", "-o",
                                  str(tmp_path / "x.png")])
    assert r.exit_code == 2 and "-y q is not one" in r.output


def test_the_python_api_returns_the_table(study, rc):
    df = eleves_cir.sweep(str(rc), grid={"V": [5, 10.0, 20], "tau": "0.5m:2m:3"},
                          metrics=dict(m.split("=", 1) for m in METRICS), jobs=1)
    assert_same_study(df, study[0])
    assert df.attrs["failed"] == 0


@pytest.mark.slow
def test_a_paper_ev_row_is_its_run(tmp_path):
    """The paper's EV over its first second: each row is the run of its Iref, bit for bit."""
    cir = NETLISTS / "ev4wd_paper.cir"
    out = tmp_path / "ev.parquet"
    _sweep([cir, "--grid", "Iref=80,120A", "--stop", "1", "--metric", "v1=final(vx)",
            "--metric", "t2=time_to(vx, 2)", "--metric", "E=integral(P_batt) [J]", "-o", out,
            "--series", tmp_path / "series", "--jobs", "2"])
    df = read_study(out)[0]
    for _, row in df.iterrows():
        run = tmp_path / f"{row['Iref']:g}.parquet"
        r = CliRunner().invoke(main, ["run", str(cir), "--set", f"Iref={float(row['Iref'])!r}", "--stop",
                                      "1", "-o", str(run)])
        assert r.exit_code == 0, r.output
        res, kept = read_result(run), read_result(tmp_path / "series" / f"{row['run_id']}.parquet")
        for c in res.names:
            assert np.array_equal(res[c], kept[c]), c
        assert row["v1"] == res["vx"][-1]
    assert df["t2"][1] < df["t2"][0]  # more current, a faster start


def test_run_summary_prints_the_nets_metrics(rc, tmp_path):
    r = CliRunner().invoke(main, ["run", str(rc), "-o", str(tmp_path / "r.csv"), "--summary"])
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    k = lines.index("  metrics")
    assert lines[k + 1].split()[0] == "v_end" and lines[k + 1].endswith(" V")
    assert lines[k + 2].split()[0] == "t63" and lines[k + 2].endswith(" s")
    meta = read_result(tmp_path / "r.csv").meta["summary"]
    assert meta["metric_units"] == {"v_end": "V", "t63": "s"}


def test_a_compiled_net_carries_its_metrics_to_the_sweep(study, rc, tmp_path):
    net = tmp_path / "rc.net"
    r = CliRunner().invoke(main, ["compile", str(rc), "-o", str(net)])
    assert r.exit_code == 0, r.output
    assert "[metrics]" in net.read_text()
    out = tmp_path / "n.parquet"
    _sweep([net, *GRID, *sum((["--metric", m] for m in METRICS), []), "-o", out, "--jobs", "1"])
    df = read_study(out)[0]
    assert_same_study(df, study[0])  # the same run ids too: the .net is the model, not its file


def test_a_parameter_no_model_has(rc, tmp_path):
    a = tmp_path / "rc_b.cir"
    a.write_text(RC.replace("R=1k", "R=2k"), encoding="utf-8")
    r = CliRunner().invoke(main, ["sweep", str(rc), str(a), "--grid", "Vx=1,2", "-o",
                                  str(tmp_path / "x.csv")])
    assert r.exit_code == 2
    assert "--grid Vx: none of the models has a parameter 'Vx'" in r.output and "'V'" in r.output
