"""First contact (issue 13, part 2): what the filesystem, memory, a bad option or an odd file can
do to each command.  Each gives a one-line error naming the path (or the position) and why, with
exit status 1 (model or run) or 2 (usage), never a traceback; a destination that cannot be
written is refused before any work, and a result whose destination fails at the end is kept
where the message says.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile

import pytest
from click.testing import CliRunner

from eleves_cir.cli import main as cli
from eleves_cir.errors import RunError, UsageError
from eleves_cir.results.formats import read_result

from ..conftest import EXAMPLES, ROOT

RC = EXAMPLES / "rc_step.cir"
DATA = ROOT / "tests" / "data"
ROOT_USER = hasattr(os, "geteuid") and os.geteuid() == 0
# a folder no one can create a file in, root included (permission bits do not stop root)
UNWRITABLE = "/proc"


@pytest.fixture
def runner():
    return CliRunner()


def _error_line(r, code: int, *words: str) -> str:
    """The run failed with ``code``, without a traceback, and its first error line (one line)
    holds each of ``words``."""
    assert r.exit_code == code, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert "Traceback" not in r.output
    errs = [ln for ln in r.output.splitlines()
            if ln.startswith(("error:", "Error:")) or ": error:" in ln]
    assert errs, r.output
    for w in words:
        assert w in errs[0], (w, errs[0])
    return errs[0]


@pytest.fixture
def no_work(monkeypatch):
    """Compiling, loading or running fails the test: the command must stop before them."""
    def started(*a, **k):
        raise AssertionError("the work started before the arguments were checked")
    for target in ("eleves_cir.compiler.passes.compile_file", "eleves_cir.net.load_net",
                   "eleves_cir.stepping.solver.simulate", "eleves_cir.stepping.solver.build_system",
                   "eleves_cir.compiler.builder.build_netlist"):
        monkeypatch.setattr(target, started)


@pytest.fixture
def kept_dir(tmp_path, monkeypatch):
    """The temporary folder where a result that could not be written is kept."""
    d = tmp_path / "tmp"
    d.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(d))
    return d


def _unwritable_folder(tmp_path):
    if not ROOT_USER:
        d = tmp_path / "ro"
        d.mkdir()
        d.chmod(0o500)
        return d
    return UNWRITABLE


# ---------------------------------------------------------------------------------------------
# run: the destinations, before the work

def _destination(tmp_path, kind: str, suffix: str = ".csv"):
    """(the -o path, the words its error must hold)."""
    out, words = _destination_csv(tmp_path, kind, suffix)
    return str(out).replace(".csv", suffix), [w.replace(".csv", suffix) for w in words]


def _destination_csv(tmp_path, kind: str, suffix: str):
    if kind == "missing folder":
        return tmp_path / "nodir" / "r.csv", ["nodir", "does not exist"]
    if kind == "a folder":
        (tmp_path / "adir").mkdir()
        return tmp_path / "adir", ["adir", "is a folder"]
    if kind == "a folder, with a slash":
        (tmp_path / "adir").mkdir()
        return f"{tmp_path / 'adir'}/", ["adir", "is a folder"]
    if kind == "inside a file":
        (tmp_path / "f.txt").write_text("x")
        return tmp_path / "f.txt" / "r.csv", ["f.txt", "is a file, not a folder"]
    if kind == "a pipe":
        os.mkfifo(tmp_path / f"p{suffix}")
        return tmp_path / "p.csv", ["p.csv", "not a regular file"]
    if kind == "unwritable folder":
        d = _unwritable_folder(tmp_path)
        return f"{d}/r.csv", [f"{d}/r.csv", "cannot create a file"]
    if kind == "its metadata is a folder":
        (tmp_path / "r.csv.json").mkdir()
        return tmp_path / "r.csv", ["r.csv.json", "is a folder"]
    raise ValueError(kind)


DESTINATIONS = ["missing folder", "a folder", "a folder, with a slash", "inside a file", "a pipe",
                "unwritable folder", "its metadata is a folder"]


@pytest.mark.parametrize("kind", DESTINATIONS)
def test_run_refuses_a_destination_before_the_run(runner, tmp_path, no_work, kind):
    out, words = _destination(tmp_path, kind)
    r = runner.invoke(cli.main, ["run", str(RC), "-o", str(out)])
    _error_line(r, 2, "cannot write", *words)


@pytest.mark.parametrize("kind", ["inside a file", "unwritable folder"])
def test_run_refuses_a_figure_folder_before_the_run(runner, tmp_path, no_work, kind):
    if kind == "inside a file":
        (tmp_path / "f.txt").write_text("x")
        figs, words = tmp_path / "f.txt" / "figs", ["f.txt", "is a file, not a folder"]
    else:
        figs, words = f"{_unwritable_folder(tmp_path)}/figs", ["figs", "cannot create a file"]
    r = runner.invoke(cli.main, ["run", str(RC), "-o", str(tmp_path / "r.csv"), "--plot", str(figs)])
    _error_line(r, 2, *words)


def _vanishing(monkeypatch, folder, fail: bool = False):
    """simulate() that removes ``folder`` when the run ends: the write fails after the run."""
    from eleves_cir.stepping import solver
    real = solver.simulate

    def simulate(*a, **k):
        try:
            return real(*a, **k)
        finally:
            shutil.rmtree(folder)
    monkeypatch.setattr(solver, "simulate", simulate)


def _kept(line: str):
    m = re.search(r"it is kept in '([^']+)'", line)
    assert m, line
    return m.group(1)


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_a_result_whose_destination_fails_at_the_end_is_kept(runner, tmp_path, monkeypatch,
                                                              kept_dir, suffix):
    folder = tmp_path / "out"
    folder.mkdir()
    out = folder / f"r{suffix}"
    _vanishing(monkeypatch, folder)
    r = runner.invoke(cli.main, ["run", str(RC), "-o", str(out), "--backend", "numpy",
                                 "--stop", "0.002"])
    line = _error_line(r, 1, "cannot write the result", str(out), "kept in")
    kept = _kept(line)
    assert kept.startswith(str(kept_dir)) and kept.endswith(suffix)
    res = read_result(kept)
    assert res.meta["complete"] is True
    assert res["time"][-1] == pytest.approx(0.002)
    assert set(res.names) == {"time", "vc", "i"}


def test_a_partial_result_whose_destination_fails_is_kept(runner, tmp_path, monkeypatch, kept_dir):
    folder = tmp_path / "out"
    folder.mkdir()
    _vanishing(monkeypatch, folder)
    r = runner.invoke(cli.main, ["run", str(DATA / "newton_fail.cir"), "-o", str(folder / "r.csv"),
                                 "--backend", "numpy"])
    _error_line(r, 1, "cannot write the result", "kept in")
    kept = _kept(r.output)
    assert f"to {kept} (marked incomplete)" in r.output
    assert "Newton did not converge" in r.output
    assert read_result(kept).meta["complete"] is False


def test_when_nothing_can_be_written_it_says_so(runner, tmp_path, monkeypatch):
    folder = tmp_path / "out"
    folder.mkdir()
    _vanishing(monkeypatch, folder)
    monkeypatch.setattr(tempfile, "tempdir", UNWRITABLE if ROOT_USER else str(_unwritable_folder(
        tmp_path)))
    r = runner.invoke(cli.main, ["run", str(RC), "-o", str(folder / "r.csv"), "--backend", "numpy",
                                 "--stop", "0.001"])
    _error_line(r, 1, "cannot write the result", "the result is lost")


# ---------------------------------------------------------------------------------------------
# run: the size of the analysis, before allocating

def test_a_run_too_large_for_memory_is_refused_with_its_numbers(runner, tmp_path, monkeypatch):
    from eleves_cir.stepping import solver

    def started(*a, **k):
        raise AssertionError("the net was built")
    monkeypatch.setattr(solver, "build_system", started)
    r = runner.invoke(cli.main, ["run", str(RC), "-o", str(tmp_path / "r.csv"),
                                 "--step", "1e-12", "--stop", "1e6"])
    line = _error_line(r, 2, "does not fit in memory", "1e+18 steps", "samples", "bytes")
    assert "hint:" in r.output and "--interval" in r.output and "--step" in r.output, r.output
    assert line.count("\n") == 0


@pytest.mark.parametrize("via", ["cli", "simulate"])
def test_the_memory_limit_is_the_memory_available(runner, tmp_path, monkeypatch, via):
    """1001 samples fit in 1 MB, 10,001 do not: the threshold follows the memory available,
    on the command line and in the solver (for a library caller)."""
    from eleves_cir.compiler.passes import compile_file
    from eleves_cir.stepping import limits
    from eleves_cir.stepping.solver import run_options, simulate
    monkeypatch.setattr(limits, "available_memory", lambda: 1_000_000)
    if via == "cli":
        ok = runner.invoke(cli.main, ["run", str(RC), "-o", str(tmp_path / "a.csv"),
                                      "--backend", "numpy"])
        assert ok.exit_code == 0, ok.output
        r = runner.invoke(cli.main, ["run", str(RC), "-o", str(tmp_path / "b.csv"),
                                     "--backend", "numpy", "--interval", "1e-6"])
        _error_line(r, 2, "does not fit in memory", "10,001 samples")
        return
    net = compile_file(RC).net
    simulate(net, options=run_options(net, backend="numpy"))
    with pytest.raises(UsageError, match="does not fit in memory"):
        simulate(net, options=run_options(net, backend="numpy", interval=1e-6))


@pytest.mark.parametrize("args, words", [
    (["--step", "1e-30", "--stop", "1e6", "--interval", "1"], ["1e+36 steps", "count"]),
    (["--step", "1e-12", "--stop", "1e6", "--interval", "0.05"], ["step 1e-12 s is too fine"]),
    (["--stop", "inf"], ["--stop", "inf"]),
    (["--stop", "nan"], ["--stop", "nan"]),
    (["--stop", "-1"], ["--stop"]),
    (["--step", "0"], ["--step"]),
    (["--step", "inf"], ["--step", "inf"]),
    (["--interval", "inf"], ["--interval", "inf"]),
    (["--stop", "1e400"], ["--stop", "1e400", "too large"]),
    (["--stop", "ten"], ["--stop"]),
    (["--backend", "fortran"], ["--backend"]),
    (["--set", "nosuch"], ["--set", "NAME=VALUE"]),
])
def test_bad_analysis_options_are_usage_errors(runner, tmp_path, monkeypatch, args, words):
    from eleves_cir.stepping import solver
    monkeypatch.setattr(solver, "simulate", lambda *a, **k: pytest.fail("the run started"))
    r = runner.invoke(cli.main, ["run", str(RC), "-o", str(tmp_path / "r.csv"), *args])
    _error_line(r, 2, *words)


def test_an_analysis_in_the_netlist_that_cannot_run_is_refused(runner, tmp_path):
    src = tmp_path / "huge.cir"
    src.write_text(RC.read_text().replace("step=1u stop=10m interval=10u", "step=1p stop=1e6"))
    r = runner.invoke(cli.main, ["run", str(src), "-o", str(tmp_path / "r.csv")])
    _error_line(r, 2, "does not fit in memory")


# ---------------------------------------------------------------------------------------------
# inputs: every command that reads a netlist

def _input(tmp_path, kind: str, suffix: str):
    """(a path of this kind, the exit status, the words of its error)."""
    p = tmp_path / f"m{suffix}"
    if kind == "missing":
        return p, 2, ["m" + suffix]
    if kind == "a folder":
        p.mkdir()
        return p, 2, ["m" + suffix, "directory"]
    if kind == "not UTF-8":
        p.write_bytes(b"R1 a b resistor R=1\n\xff\xfe\x00garbage\x80\n")
        return p, 1, [f"m{suffix}:2:", "not UTF-8"]
    if kind == "binary":
        p.write_bytes(bytes(range(256)) * 4)
        return p, 1, [f"m{suffix}:"]
    if kind == "empty":
        p.write_bytes(b"")
        return p, 1, [f"m{suffix}:1:"]
    if kind == "NUL characters":
        p.write_text("R1 a b resistor R=1\x00\x00\n")
        return p, 1, [f"m{suffix}:1:"]
    if kind == "unreadable":
        if ROOT_USER:  # root reads any mode: a file the kernel refuses to read
            p.symlink_to("/proc/self/mem")
        else:
            p.write_text("G0 gnd ground\n")
            p.chmod(0)
        return p, 1, [f"m{suffix}", "cannot read"]
    raise ValueError(kind)


INPUTS = ["missing", "a folder", "not UTF-8", "binary", "empty", "NUL characters", "unreadable"]


@pytest.mark.parametrize("suffix", [".cir", ".net"])
@pytest.mark.parametrize("kind", INPUTS)
@pytest.mark.parametrize("command", ["run", "check", "compile"])
def test_odd_inputs_give_one_line_errors(runner, tmp_path, monkeypatch, command, kind, suffix):
    from eleves_cir.stepping import solver
    monkeypatch.setattr(solver, "simulate", lambda *a, **k: pytest.fail("the run started"))
    if command == "compile" and suffix == ".net":
        suffix = ".cir"
    path, code, words = _input(tmp_path, kind, suffix)
    args = [command, str(path)]
    if command == "run":
        args += ["-o", str(tmp_path / "r.csv")]
    elif command == "compile":
        args += ["-o", str(tmp_path / "out.net")]
    if kind == "missing" and command == "compile":
        code = 2
    _error_line(runner.invoke(cli.main, args), code, *words)


@pytest.mark.parametrize("suffix", [".txt", ".csv", ""])
def test_a_model_of_another_kind_is_a_usage_error(runner, tmp_path, suffix):
    p = tmp_path / f"model{suffix}"
    p.write_text("hello\n")
    r = runner.invoke(cli.main, ["run", str(p), "-o", str(tmp_path / "r.csv")])
    _error_line(r, 2, f"model{suffix}", ".cir")


# ---------------------------------------------------------------------------------------------
# compile and new: their destinations, before the work

@pytest.mark.parametrize("kind", ["missing folder", "a folder", "inside a file", "a pipe",
                                  "unwritable folder"])
def test_compile_refuses_a_destination_before_compiling(runner, tmp_path, no_work, kind):
    out, words = _destination(tmp_path, kind, ".net")
    r = runner.invoke(cli.main, ["compile", str(RC), "-o", str(out)])
    _error_line(r, 2, "cannot write the .net", *words)


def test_compile_check_against_a_folder(runner, tmp_path):
    (tmp_path / "adir").mkdir()
    r = runner.invoke(cli.main, ["compile", str(RC), "--check", "-o", str(tmp_path / "adir")])
    _error_line(r, 2, "adir", "cannot read")


@pytest.mark.parametrize("kind", ["missing folder", "inside a file", "unwritable folder"])
def test_new_refuses_a_destination_before_building(runner, tmp_path, no_work, kind):
    out, words = _destination(tmp_path, kind, ".cir")
    r = runner.invoke(cli.main, ["new", out])
    _error_line(r, 2, "cannot write the netlist", *words)
    assert not os.path.exists(out)


@pytest.mark.parametrize("target, words", [("adir", ["adir", "directory"]),
                                           ("x.txt", ["x.txt", ".cir"]),
                                           ("exists.cir", ["exists.cir", "exists"])])
def test_new_refuses_odd_targets(runner, tmp_path, target, words):
    (tmp_path / "adir").mkdir()
    (tmp_path / "exists.cir").write_text("* mine\n")
    r = runner.invoke(cli.main, ["new", str(tmp_path / target)])
    _error_line(r, 2, *words)
    assert (tmp_path / "exists.cir").read_text() == "* mine\n"


# ---------------------------------------------------------------------------------------------
# plot: odd result files and destinations

@pytest.fixture(scope="module")
def result_csv(tmp_path_factory):
    out = tmp_path_factory.mktemp("res") / "r.csv"
    r = CliRunner().invoke(cli.main, ["run", str(RC), "-o", str(out), "--backend", "numpy",
                                      "--stop", "0.001"])
    assert r.exit_code == 0, r.output
    return out


@pytest.mark.parametrize("kind, content", [
    ("header only", b"time,vc\n"),
    ("not a table", b"hello\n"),
    ("empty", b""),
    ("binary", bytes(range(256)) * 8),
    ("ragged", b"time,vc\n0,1\n1\n2,3,4\n"),
    ("not numbers", b"time,vc\n0,one\n"),
])
@pytest.mark.parametrize("suffix", [".csv", ".npz", ".mat", ".parquet"])
def test_plot_of_an_odd_result_file(runner, tmp_path, kind, content, suffix):
    p = tmp_path / f"odd{suffix}"
    p.write_bytes(content)
    r = runner.invoke(cli.main, ["plot", str(p), "-o", str(tmp_path / "figs")])
    _error_line(r, 2, f"odd{suffix}")
    assert not (tmp_path / "figs").exists() or not any((tmp_path / "figs").iterdir())


def test_plot_of_a_folder_or_nothing(runner, tmp_path):
    _error_line(runner.invoke(cli.main, ["plot", str(tmp_path), "-o", str(tmp_path / "f")]), 2,
                "directory")
    _error_line(runner.invoke(cli.main, ["plot", str(tmp_path / "none.csv"), "-o",
                                         str(tmp_path / "f")]), 2, "none.csv")


@pytest.mark.parametrize("kind", ["missing folder", "inside a file", "unwritable folder"])
def test_plot_refuses_a_destination_before_drawing(runner, tmp_path, monkeypatch, result_csv, kind):
    from eleves_cir.results import plot
    for name in ("plot_columns", "plot_result", "plot_stack"):
        monkeypatch.setattr(plot, name, lambda *a, **k: pytest.fail("drawing started"))
    out, words = _destination(tmp_path, kind, ".png")
    r = runner.invoke(cli.main, ["plot", str(result_csv), "-o", out])
    _error_line(r, 2, *words)
    r = runner.invoke(cli.main, ["plot", str(result_csv), "-y", "vc", "-o", out])
    _error_line(r, 2, *words)


def test_plot_of_an_unknown_column(runner, tmp_path, result_csv):
    r = runner.invoke(cli.main, ["plot", str(result_csv), "-y", "vcc", "-o", str(tmp_path / "f.png")])
    _error_line(r, 2, "vcc")


# ---------------------------------------------------------------------------------------------
# lib, and what the machine does to any command

@pytest.mark.parametrize("name", ["nosuch", "", "../lib", "a b", "\x00"])
def test_lib_of_an_odd_name(runner, name):
    _error_line(runner.invoke(cli.main, ["lib", name]), 2, "no component")


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_an_unusable_cache_folder_does_not_stop_a_run(runner, tmp_path, monkeypatch, backend):
    """ELEVES_CACHE naming a file: the generated code and the parser go elsewhere (or nowhere)."""
    from eleves_cir.language import parser
    (tmp_path / "afile").write_text("")
    monkeypatch.setenv("ELEVES_CACHE", str(tmp_path / "afile"))
    parser._lark.cache_clear()
    try:
        # a parameter value of its own: generated code that no cache holds yet
        r = runner.invoke(cli.main, ["run", str(RC), "-o", str(tmp_path / "r.csv"), "--backend",
                                     backend, "--stop", "0.001", "--set", "V=10.123456789"])
    finally:
        parser._lark.cache_clear()
    assert r.exit_code == 0, r.output
    assert read_result(tmp_path / "r.csv")["vc"][-1] > 6


@pytest.mark.parametrize("exc, code, words", [
    (MemoryError(), 1, ["out of memory"]),
    (PermissionError(13, "Permission denied", "/some/file"), 1, ["'/some/file'", "Permission denied"]),
    (OSError(28, "No space left on device"), 1, ["No space left on device"]),
    (RunError("a run error"), 1, ["a run error"]),
])
def test_what_the_machine_does_is_one_line(runner, tmp_path, monkeypatch, exc, code, words):
    from eleves_cir.stepping import solver

    def simulate(*a, **k):
        raise exc
    monkeypatch.setattr(solver, "simulate", simulate)
    r = runner.invoke(cli.main, ["run", str(RC), "-o", str(tmp_path / "r.csv")])
    _error_line(r, code, *words)


# ---------------------------------------------------------------------------------------------
# the command's own process: it ends without the interpreter's teardown, but with its exit
# status, its whole output and its exit handlers

def _command(*args, cwd=None):
    import subprocess
    import sys
    return subprocess.run([sys.executable, "-m", "eleves_cir.cli.main", *args], capture_output=True,
                          text=True, timeout=300, cwd=cwd)


def test_the_command_process_keeps_its_status_and_output(runner, tmp_path):
    p = _command("lib")
    assert p.returncode == 0, p.stderr
    assert p.stdout == runner.invoke(cli.main, ["lib"]).output  # every line, flushed
    assert _command("run", str(tmp_path / "none.cir")).returncode == 2
    bad = tmp_path / "bad.cir"
    bad.write_bytes(b"\xff\xfe")
    p = _command("check", str(bad))
    assert p.returncode == 1 and "not UTF-8" in p.stderr and "Traceback" not in p.stderr
    p = _command("run", str(RC), "-o", str(tmp_path / "r.csv"), "--stop", "0.001")
    assert p.returncode == 0, p.stderr
    assert read_result(tmp_path / "r.csv")["time"][-1] == pytest.approx(0.001)


def test_the_command_process_runs_its_exit_handlers(tmp_path):
    import subprocess
    import sys
    mark = tmp_path / "ran"
    code = ("import atexit, sys\n"
            f"atexit.register(lambda: open({str(mark)!r}, 'w').write('ran'))\n"
            "sys.argv = ['elevesc', 'lib', 'nosuch']\n"
            "from eleves_cir.cli.main import main\n"
            "main()\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "no component 'nosuch'" in p.stderr
    assert mark.read_text() == "ran"


def test_commands_that_need_no_kernel_do_not_import_it(tmp_path):
    """--help and lib load none of numpy, scipy, numba, llvmlite, matplotlib; check and compile
    none of numba, llvmlite, matplotlib (start-up time: what a command does not use)."""
    import json
    import subprocess
    import sys
    code = f"""
import json, sys
from eleves_cir.cli.main import main
HEAVY = ("numpy", "scipy", "numba", "llvmlite", "matplotlib", "pyarrow")
out = {{}}
for args in (["--help"], ["lib"], ["lib", "inertia"], ["check", {str(RC)!r}],
             ["compile", {str(RC)!r}, "-o", {str(tmp_path / "m.net")!r}]):
    try:
        main(args=args, standalone_mode=False)
    except SystemExit:
        pass
    out[" ".join(args[:1])] = sorted(m for m in HEAVY if m in sys.modules)
print(json.dumps(out))
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    loaded = json.loads(p.stdout.strip().splitlines()[-1])
    assert loaded["--help"] == [] and loaded["lib"] == [], loaded
    for cmd in ("check", "compile"):
        assert not {"numba", "llvmlite", "matplotlib", "pyarrow"} & set(loaded[cmd]), loaded
