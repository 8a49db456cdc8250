"""The compile cache on the command line: a second ``check``, ``compile`` or ``run`` of an
unchanged netlist prints exactly what the first printed (standard output, standard error with
its warnings' source lines and carets, exit status), each in a process of its own as a user
starts them, with a cache of the test's own."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.circuits import PARALLEL_CAPACITORS
from tests.conftest import EXAMPLES, NETLISTS, ROOT

RC = EXAMPLES / "rc_step.cir"
WARNINGS = ROOT / "tests" / "errors" / "warnings" / "007_two_warnings.cir"
OVER = ROOT / "tests" / "errors" / "cases" / "102_over_determined.cir"
# two capacitors in parallel: the index reduction differentiates (the note of check)
PARALLEL = '.include "electrical.cir"' + PARALLEL_CAPACITORS


def elevesc(*args, cache, cwd=None, **env) -> subprocess.CompletedProcess:
    code = (f"import sys\nsys.argv = ['elevesc'] + {[str(a) for a in args]!r}\n"
            "from eleves_cir.cli.main import main\nmain()\n")
    environ = {k: v for k, v in os.environ.items() if k != "ELEVES_NO_COMPILE_CACHE"}
    environ.update(ELEVES_CACHE=str(cache), **env)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, env=environ, cwd=cwd)


def same_twice(*args, cache, cwd=None) -> subprocess.CompletedProcess:
    """Run the command twice (cold, then warm from the cache): identical outputs and status;
    then once with the cache switched off, identical too."""
    cold = elevesc(*args, cache=cache, cwd=cwd)
    warm = elevesc(*args, cache=cache, cwd=cwd)
    off = elevesc(*args, cache=cache, cwd=cwd, ELEVES_NO_COMPILE_CACHE="1")
    for p in (warm, off):
        assert (p.returncode, p.stdout, p.stderr) == (cold.returncode, cold.stdout, cold.stderr)
    return cold


def entries(cache) -> int:
    return len(list((cache / "compiled").glob("*.pickle")))


def test_check_with_warnings_prints_the_same_from_the_cache(tmp_path):
    """The warnings of a hit quote their source lines with carets, as a compile does."""
    cold = same_twice("check", WARNINGS, cache=tmp_path / "c", cwd=ROOT)
    assert cold.returncode == 0 and ": ok (" in cold.stdout
    assert "warning: node 'Gnd' has only one connection" in cold.stderr
    assert "    R1 a Gnd resistor R=1k" in cold.stderr and "^" in cold.stderr
    assert "no '.tran' analysis" in cold.stderr
    assert entries(tmp_path / "c") == 1


def test_check_of_an_index_reduced_net_prints_its_note_from_the_cache(tmp_path):
    (tmp_path / "par.cir").write_text(PARALLEL, encoding="utf-8")
    cold = same_twice("check", "par.cir", cache=tmp_path / "c", cwd=tmp_path)
    assert cold.returncode == 0
    assert "index reduced: 2 relation(s) differentiated" in cold.stdout


def test_a_structural_error_is_reported_each_time(tmp_path):
    cold = same_twice("check", OVER, cache=tmp_path / "c", cwd=ROOT)
    assert cold.returncode == 1 and "over-determined" in cold.stderr


def test_a_compile_error_is_reported_each_time_and_stores_nothing(tmp_path):
    (tmp_path / "bad.cir").write_text('.include "electrical.cir"\nR1 a gnd resistr R=1k\n',
                                      encoding="utf-8")
    cold = same_twice("check", "bad.cir", cache=tmp_path / "c", cwd=tmp_path)
    assert cold.returncode == 1 and "bad.cir:2:" in cold.stderr and "resistr" in cold.stderr
    assert entries(tmp_path / "c") == 0


@pytest.mark.parametrize("flags", [("--stats",), ("--explain",)], ids=["stats", "explain"])
def test_compile_prints_the_same_from_the_cache(tmp_path, flags):
    """--stats (the instances are in the entry) and --explain (the .net on standard output,
    the index reduction on standard error)."""
    cold = same_twice("compile", NETLISTS / "ev4wd_paper.cir", "-o", "-", *flags,
                      cache=tmp_path / "c", cwd=ROOT)
    assert cold.returncode == 0, cold.stderr
    if "--stats" in flags:
        assert "total" in cold.stdout and "VEH" in cold.stdout
    else:
        assert cold.stdout.startswith("eleves-net ") and "index reduction" in cold.stderr


def test_compile_writes_the_same_net_from_the_cache(tmp_path):
    cache = tmp_path / "c"
    for name in ("a.net", "b.net"):
        p = elevesc("compile", RC, "-o", tmp_path / name, cache=cache)
        assert p.returncode == 0, p.stderr
    assert (tmp_path / "a.net").read_bytes() == (tmp_path / "b.net").read_bytes()
    assert entries(cache) == 1


def test_run_gives_the_same_result_from_the_cache(tmp_path):
    cache = tmp_path / "c"
    outs = []
    for _ in range(2):
        p = elevesc("run", RC, "-o", "-", "--stop", "1m", cache=cache)
        assert p.returncode == 0, p.stderr
        outs.append(p.stdout)
    assert outs[0] == outs[1] and outs[0].count("\n") > 10
    assert entries(cache) == 1


def test_a_cache_that_is_a_file_is_no_error(tmp_path):
    blocker = tmp_path / "a file"
    blocker.write_text("in the way", encoding="utf-8")
    p = elevesc("check", RC, cache=blocker)
    assert p.returncode == 0 and ": ok (" in p.stdout, p.stderr
    assert blocker.read_text(encoding="utf-8") == "in the way"
