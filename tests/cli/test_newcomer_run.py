"""What a newcomer tripped on in ``elevesc run`` (issue 13, part 5), through click's CliRunner.

- ``--stop``, ``--step`` and ``--interval`` take the netlist's number syntax (``10m``, ``5ms``),
  unit words checked as times;
- a stop time that is not a whole number of steps ends on a shorter last step, exactly at the
  stop time (both backends, against the trapezoidal recurrence written out), and says so; an
  interval that is not is rounded to a whole number of steps, and says so;
- the result records the model file (path as given, SHA-256) and the --set overrides (as given,
  value, unit) in the metadata of every format, failed runs included;
- ``run -o -`` writes the CSV table to standard output and its metadata to standard error;
- the first run that compiles the stepping kernel says so before and after
  (:mod:`eleves_cir.stepping.jitcache`, checked against a real numba cache).

(The fuel-cell combinations of ``elevesc new`` are in test_new.py and
tests/validation/test_lib_supplies.py.)
"""

from __future__ import annotations

import hashlib
import importlib
import json
import math
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

from eleves_cir.cli.main import main, parse_seconds
from eleves_cir.errors import UsageError
from eleves_cir.results.formats import read_result
from eleves_cir.stepping import jitcache, native

from ..conftest import EXAMPLES, ROOT

RC = EXAMPLES / "rc_step.cir"  # 10 V step into 1 kohm and 1 uF; .tran step=1u stop=10m interval=10u


@pytest.fixture
def runner():
    return CliRunner()


def _run(runner, *args):
    return runner.invoke(main, ["run", str(RC), *args])


def rc_trapezoidal(steps: list[float], V=10.0, tau=1e-3) -> float:
    """vc of rc_step after the given steps of the trapezoidal rule (vc(0) = 0, the step at 0)."""
    v = 0.0
    for h in steps:
        a = h / (2 * tau)
        v = (v * (1 - a) + 2 * a * V) / (1 + a)
    return v


# ---------------------------------------------------------------------------------------------
# numbers of the command line

@pytest.mark.parametrize("text, seconds", [
    ("10m", 0.01), ("5ms", 0.005), ("10u", 1e-5), ("10us", 1e-5), ("2.5e-3", 2.5e-3), ("1/200", 0.005),
    ("0.5", 0.5), ("1k", 1000.0), ("3e-6", 3e-6), ("100ns", 1e-7)])
def test_seconds_in_the_netlists_syntax(text, seconds):
    assert parse_seconds(text) == pytest.approx(seconds, rel=1e-15)


@pytest.mark.parametrize("text, words", [
    ("10V", "'V' is not a unit of time"), ("2kohm", "'ohm' is not a unit of time"),
    ("10M", "ambiguous"), ("5xyz", "unknown suffix 'xyz'"), ("abc", "must be a constant"),
    ("2*3ms", "allowed only on a bare value"), ("1 +", "")])
def test_seconds_refused_with_a_reason(runner, text, words):
    with pytest.raises(UsageError) as exc:
        parse_seconds(text, "--stop")
    assert words in exc.value.diagnostics[0].message
    r = _run(runner, "-o", "x.csv", "--stop", text)
    assert r.exit_code == 2, r.output
    assert "Invalid value for '--stop'" in r.output and f"'{text}'" in r.output
    assert "Traceback" not in r.output


def test_stop_step_interval_with_suffixes(runner, tmp_path):
    plain = tmp_path / "plain.csv"
    si = tmp_path / "si.csv"
    r = _run(runner, "-o", str(plain), "--stop", "0.002", "--step", "2e-6", "--interval", "0.0001")
    assert r.exit_code == 0, r.output
    r = _run(runner, "-o", str(si), "--stop", "2ms", "--step", "2u", "--interval", "0.1m")
    assert r.exit_code == 0, r.output
    a, b = read_result(plain), read_result(si)
    assert b.meta["stop"] == 0.002 and b.meta["step"] == 2e-6 and b.meta["steps"] == 1000
    assert b.meta["sample_every_steps"] == 50
    for name in a.names:
        assert np.array_equal(a[name], b[name]), name


# ---------------------------------------------------------------------------------------------
# a stop time or an interval that is not a whole number of steps

@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_stop_not_a_whole_number_of_steps_ends_on_a_shorter_last_step(runner, tmp_path, backend):
    out = tmp_path / "r.csv"
    r = _run(runner, "-o", str(out), "--step", "3e-6", "--stop", "5m", "--backend", backend)
    assert r.exit_code == 0, r.output
    assert ("warning: the stop time 0.005 s is not a whole number of steps of 3e-06 s: 1666 steps "
            "of 3e-06 s, then a last step of 2e-06 s, ending at 0.005 s") in r.stderr
    res = read_result(out)
    t = res["time"]
    assert t[-1] == 0.005, "the run ends at the stop time exactly"
    assert res.meta["t_end"] == 0.005 and res.meta["steps"] == 1667
    assert res.meta["last_step"] == pytest.approx(2e-6, rel=1e-9)
    assert any("a last step of 2e-06 s" in w for w in res.meta["warnings"])
    # the samples: the .tran's 10 us is not a whole number of 3 us steps either
    assert res.meta["sample_every_steps"] == 3
    assert any("a sample every 3 steps (9e-06 s)" in w for w in res.meta["warnings"])
    assert np.allclose(np.diff(t[:-1]), 9e-6, rtol=1e-9, atol=0)
    assert t[-2] == pytest.approx(1665 * 3e-6)
    # the last step really is 2 us long: the trapezoidal recurrence of the RC, written out
    want = rc_trapezoidal([3e-6] * 1666 + [2e-6])
    assert res["vc"][-1] == pytest.approx(want, rel=1e-12)
    assert abs(rc_trapezoidal([3e-6] * 1667) - want) > 1e-6 * want  # what a full last step gives


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_remainder_below_a_thousandth_of_a_step_lengthens_the_last_step(runner, tmp_path, backend):
    out = tmp_path / "r.csv"
    r = _run(runner, "-o", str(out), "--step", "1e-4", "--stop", "5.00001e-3", "--interval", "1e-4",
             "--backend", backend)
    assert r.exit_code == 0, r.output
    assert "50 steps, the last lengthened to 0.00010001 s" in r.stderr
    res = read_result(out)
    assert res["time"][-1] == 5.00001e-3 and res.meta["steps"] == 50
    assert res["vc"][-1] == pytest.approx(rc_trapezoidal([1e-4] * 49 + [1.0001e-4]), rel=1e-12)


SWITCHED = """
.include "electrical.cir"
.include "signals.cir"
.component sw_ideal (p n : electrical, ctrl : signal in)
  .mode on off = off
  .fire off -> on when ctrl > 0.5
  .in on: p.v = n.v
  .in off: p.i = 0
  n.i = -p.i
.ends
.component ctl (y : signal out)
  y = if(time >= 1m, 1, 0)
.ends
K1 k ctl
C1 a gnd capacitor C=1u v0=10
C2 b gnd capacitor C=3u
R1 a gnd resistor R=1k
S1 a b k sw_ideal
G0 gnd ground
.output va = a.v
.output vb = b.v
.tran step=1u stop=3m interval=10u
"""


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_switch_closing_at_the_end_of_the_shorter_last_step(runner, tmp_path, backend):
    """333 steps of 3 us reach 0.999 ms, the last step of 1.5 us ends at 1.0005 ms, past the
    closing at 1 ms: the closing is located within that step (1 us of it, trapezoidal), the
    switch ties the two capacitors there (a new system, the run restarted at 1 ms within the
    step), and the rest of the step (0.5 us, backward Euler after the firing) ends at the stop
    time, where the last sample holds the shared charge decaying into R1 (tau 4 ms)."""
    net = tmp_path / "sw.cir"
    net.write_text(SWITCHED, encoding="utf-8")
    out = tmp_path / "r.csv"
    r = runner.invoke(main, ["run", str(net), "-o", str(out), "--step", "3u", "--stop", "1.0005m",
                             "--interval", "3u", "--backend", backend])
    assert r.exit_code == 0, r.output
    res = read_result(out)
    assert res.meta["restructures"] == 1 and res.meta["steps"] == 334
    assert res.meta["restructured_at"] == [1e-3] and res.meta["events_located"] == 1
    assert res["time"][-1] == 1.0005e-3 and res["time"][-2] == pytest.approx(0.999e-3)
    open_ = 10.0
    for h in [3e-6] * 333 + [1e-6]:  # C1 into R1 (tau 1 ms), the trapezoidal rule
        a = h / 2e-3
        open_ *= (1 - a) / (1 + a)
    assert res["va"][-2] == pytest.approx(10 * ((1 - 1.5e-3) / (1 + 1.5e-3)) ** 333, rel=1e-12)
    # 1 uF of charge over 4 uF, then a backward-Euler step of 0.5 us into R1
    shared = open_ / 4 / (1 + 0.5e-6 / 4e-3)
    assert res["va"][-1] == pytest.approx(shared, rel=1e-9)
    assert res["vb"][-1] == pytest.approx(shared, rel=1e-9)


def test_a_step_longer_than_the_run(runner, tmp_path):
    out = tmp_path / "r.csv"
    r = _run(runner, "-o", str(out), "--step", "10m", "--stop", "5m")
    assert r.exit_code == 0, r.output
    assert "one step of 0.005 s, ending at 0.005 s" in r.stderr
    res = read_result(out)
    assert list(res["time"]) == [0.0, 0.005]
    assert res["vc"][-1] == pytest.approx(rc_trapezoidal([5e-3]), rel=1e-12)


def test_whole_grids_say_nothing(runner, tmp_path):
    r = _run(runner, "-o", str(tmp_path / "r.csv"), "--stop", "1m")
    assert r.exit_code == 0, r.output
    assert "warning" not in r.stderr
    res = read_result(tmp_path / "r.csv")
    assert res.meta["last_step"] == 1e-6 and res.meta["sample_every_steps"] == 10
    assert res.meta["warnings"] == []


# ---------------------------------------------------------------------------------------------
# which file ran, and its overrides, in every format

@pytest.mark.parametrize("suffix", [".csv", ".npz", ".mat", ".parquet"])
def test_the_model_and_the_overrides_are_recorded_in_every_format(runner, tmp_path, suffix):
    out = tmp_path / f"r{suffix}"
    r = _run(runner, "-o", str(out), "--stop", "1m", "--set", "V=24V", "--set", "tau = 2ms",
             "--set", "R1.R=2k", "--set", "tau=500us")
    assert r.exit_code == 0, r.output
    meta = read_result(out).meta
    assert meta["model"] == {"path": str(RC), "sha256": hashlib.sha256(RC.read_bytes()).hexdigest()}
    assert meta["overrides"] == {
        "V": {"given": "24V", "value": 24.0, "unit": "V"},
        "tau": {"given": "500us", "value": pytest.approx(5e-4, rel=1e-15), "unit": "s"},  # the last
        "R1.R": {"given": "2k", "value": 2000.0, "unit": "ohm"}}


def test_two_runs_with_other_overrides_are_told_apart(runner, tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    assert _run(runner, "-o", str(a), "--stop", "1m").exit_code == 0
    assert _run(runner, "-o", str(b), "--stop", "1m", "--set", "V=12").exit_code == 0
    ma, mb = read_result(a).meta, read_result(b).meta
    assert ma["overrides"] == {} and mb["overrides"] == {"V": {"given": "12", "value": 12.0,
                                                               "unit": "V"}}
    assert ma["model"] == mb["model"]


def test_the_model_as_given_and_its_content(runner, tmp_path, monkeypatch):
    """A relative path stays relative; the digest follows the file's content, not its name."""
    monkeypatch.chdir(tmp_path)
    text = RC.read_text(encoding="utf-8")  # its .include is found in the library
    (tmp_path / "m.cir").write_text(text, encoding="utf-8")
    assert _run(runner, "-o", "a.csv", "--stop", "1m").exit_code == 0  # rc_step itself
    r = runner.invoke(main, ["run", "m.cir", "-o", "b.csv", "--stop", "1m"])
    assert r.exit_code == 0, r.output
    mb = read_result(tmp_path / "b.csv").meta["model"]
    assert mb == {"path": "m.cir", "sha256": hashlib.sha256(text.encode()).hexdigest()}
    (tmp_path / "m.cir").write_text(text + "* edited\n", encoding="utf-8")
    assert runner.invoke(main, ["run", "m.cir", "-o", "c.csv", "--stop", "1m"]).exit_code == 0
    assert read_result(tmp_path / "c.csv").meta["model"]["sha256"] != mb["sha256"]


def test_a_failed_run_records_them_too(runner, tmp_path):
    bad = ROOT / "tests" / "data" / "nan_run.cir"
    out = tmp_path / "r.parquet"
    r = runner.invoke(main, ["run", str(bad), "-o", str(out), "--set", "V1.VA=2V"])
    assert r.exit_code == 1, r.output
    meta = read_result(out).meta
    assert meta["complete"] is False
    assert meta["model"]["path"] == str(bad)
    assert meta["overrides"] == {"V1.VA": {"given": "2V", "value": 2.0, "unit": "V"}}


# ---------------------------------------------------------------------------------------------
# run -o -

def test_run_to_standard_output(runner, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = _run(runner, "-o", "-", "--stop", "1m", "--set", "V=5")
    assert r.exit_code == 0, r.output
    assert not list(tmp_path.iterdir()), "nothing written beside: no file, no sidecar"
    lines = r.stdout.splitlines()
    assert lines[0] == "time,vc,i" and len(lines) == 1 + 101
    # the same table as a file run
    assert _run(runner, "-o", "f.csv", "--stop", "1m", "--set", "V=5").exit_code == 0
    assert (tmp_path / "f.csv").read_text(encoding="utf-8") == r.stdout
    # the metadata: one line on standard error, the JSON of the file run's (but the wall time)
    metas = [ln for ln in r.stderr.splitlines() if ln.startswith("# eleves-cir ")]
    assert len(metas) == 1
    meta = json.loads(metas[0][len("# eleves-cir "):])
    side = read_result(tmp_path / "f.csv").meta
    for m in (meta, side):
        m.pop("wall_time_s")
    assert meta == json.loads(json.dumps(side))
    assert meta["overrides"]["V"]["value"] == 5.0
    assert "wrote standard output: 101 samples of 2 columns" in r.stderr
    # the line read back in front of the table gives the result with its metadata
    (tmp_path / "joined.csv").write_text(metas[0] + "\n" + r.stdout, encoding="utf-8")
    back = read_result(tmp_path / "joined.csv")
    assert back.meta["model"] == meta["model"] and np.array_equal(back["vc"], read_result(
        tmp_path / "f.csv")["vc"])


def test_a_failed_run_to_standard_output(runner, tmp_path):
    r = runner.invoke(main, ["run", str(ROOT / "tests" / "data" / "nan_run.cir"), "-o", "-"])
    assert r.exit_code == 1, r.output
    assert r.stdout.splitlines()[0] == "time,y"
    rows = r.stdout.splitlines()[1:]
    assert rows and all(math.isfinite(float(x)) for row in rows for x in row.split(","))
    meta = json.loads(next(ln for ln in r.stderr.splitlines()
                           if ln.startswith("# eleves-cir "))[len("# eleves-cir "):])
    assert meta["complete"] is False
    assert "to standard output (marked incomplete)" in r.stderr


def test_run_help_says_where_the_metadata_goes(runner):
    r = runner.invoke(main, ["run", "--help"])
    text = " ".join(r.output.split())
    assert "'-' writes the CSV table to standard output, with no sidecar" in text
    assert "standard error as one line '# eleves-cir {...}'" in text


def test_run_to_standard_output_takes_csv_only(runner):
    r = _run(runner, "-o", "-", "--stop", "1m")
    assert r.exit_code == 0 and r.stdout.startswith("time,")


# ---------------------------------------------------------------------------------------------
# the first run's compile of the stepping kernel

MINI = '''import numba


@numba.njit("float64(float64)", cache=True)
def twice(x):
    return 2.0 * x
'''


def test_kernel_cached_reads_numbas_cache(tmp_path, monkeypatch):
    """kernel_cached against numba's real cache: a module of one cached function, compiled in a
    fresh cache folder (False before, True once imported, False again when its source changes)."""
    import numba
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "cache"))
    src = tmp_path / "mini_eleves_jit.py"
    src.write_text(MINI, encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    index = jitcache.index_path(src, "twice")
    assert index is not None and str(index).startswith(str(tmp_path / "cache"))
    assert index.name == f"mini_eleves_jit.twice-4.py{sys.version_info[0]}{sys.version_info[1]}.nbi"
    assert not jitcache.kernel_cached(src, "twice")
    mod = importlib.import_module("mini_eleves_jit")
    try:
        assert mod.twice(2.0) == 4.0
        assert index.is_file()
        assert jitcache.kernel_cached(src, "twice")
        assert sum(mod.twice.stats.cache_misses.values()) == 1
        src.write_text(MINI.replace("2.0 * x", "x + x"), encoding="utf-8")
        assert not jitcache.kernel_cached(src, "twice"), "a changed source is compiled again"
    finally:
        sys.modules.pop("mini_eleves_jit", None)


def test_the_stepping_kernel_is_where_numba_caches_it():
    index = jitcache.index_path()
    assert index is not None and index.name.startswith("kernel.kernel-")
    line = int(index.name.split("-")[1].split(".")[0])
    assert jitcache.KERNEL_FILE.read_text(encoding="utf-8").splitlines()[line].startswith(
        "def kernel(")


def _fake_kernel(misses: int):
    stats = SimpleNamespace(cache_misses={"sig": misses} if misses else {},
                            cache_hits={} if misses else {"sig": 1})
    return SimpleNamespace(kernel=SimpleNamespace(stats=stats))


def test_first_run_says_it_compiles_the_kernel(runner, tmp_path, monkeypatch):
    answers = iter([False, True])  # not in the cache before the import, in it after
    monkeypatch.setattr(jitcache, "_loaded", lambda: False)
    monkeypatch.setattr(jitcache, "kernel_cached", lambda *a: next(answers))
    monkeypatch.setattr(jitcache, "_import_kernel", lambda: _fake_kernel(1))
    r = _run(runner, "-o", str(tmp_path / "r.csv"), "--stop", "1m", "--backend", "numba")
    assert r.exit_code == 0, r.output
    err = r.stderr.splitlines()
    assert err[0] == jitcache.BEFORE
    assert err[1].startswith("compiled the stepping kernel once in ")
    assert err[1].endswith(" s; later runs load it")
    assert r.stdout.startswith("wrote "), "the run itself goes on as usual"


def test_a_kernel_numba_cannot_keep_is_said(runner, tmp_path, monkeypatch):
    monkeypatch.setattr(jitcache, "_loaded", lambda: False)
    monkeypatch.setattr(jitcache, "kernel_cached", lambda *a: False)
    monkeypatch.setattr(jitcache, "_import_kernel", lambda: _fake_kernel(1))
    r = _run(runner, "-o", str(tmp_path / "r.csv"), "--stop", "1m", "--backend", "numba")
    assert r.exit_code == 0, r.output
    assert "numba could not keep it in its cache" in r.stderr and "every run compiles it" in r.stderr


def test_the_first_native_loop_is_said(runner, tmp_path, monkeypatch):
    """The native loop's machine code is made once per machine (numba, a few seconds): said
    before it is made, and not again."""
    monkeypatch.setenv("ELEVES_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(native, "SHIPPED", tmp_path / "none.ll")  # (a wheel build's, here)
    monkeypatch.setattr(native, "_LOADED", [])
    r = _run(runner, "-o", str(tmp_path / "r.csv"), "--stop", "1m")
    assert r.exit_code == 0, r.output
    assert r.stderr.splitlines()[0] == native.BEFORE
    monkeypatch.setattr(native, "_LOADED", [])
    r = _run(runner, "-o", str(tmp_path / "r.csv"), "--stop", "1m")
    assert r.exit_code == 0 and native.BEFORE not in r.stderr, r.output


@pytest.mark.parametrize("args", [["--backend", "numba"], ["--backend", "numpy"], []])
def test_a_cached_kernel_says_nothing(runner, tmp_path, monkeypatch, args):
    monkeypatch.setattr(jitcache, "_loaded", lambda: False)
    monkeypatch.setattr(jitcache, "kernel_cached", lambda *a: True)
    monkeypatch.setattr(jitcache, "_import_kernel", lambda: _fake_kernel(0))
    r = _run(runner, "-o", str(tmp_path / "r.csv"), "--stop", "1m", *args)
    assert r.exit_code == 0, r.output
    assert "stepping kernel" not in r.stderr
