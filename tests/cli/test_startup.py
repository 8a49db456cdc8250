"""Start-up (issue 13): the commands that need no compiled kernel do not import it, nor what it
needs.  Structure, not time: each command runs in a process of its own, as the ``elevesc``
command does (its exit handlers run before the process ends), and says which modules it loaded.
The times themselves are benchmarks/run.py's start-up row."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.conftest import EXAMPLES, NETLISTS, ROOT

RC = EXAMPLES / "rc_step.cir"

# what a command that does not step should not pay for (measured with python -X importtime,
# warm: numpy 0.05 s, scipy.sparse or scipy.linalg 0.17 s, numba 0.13 s); check and compile
# need scipy (its maximum matching and LU) when cold, and nothing of it once the compile cache
# holds the netlist; --help and lib need no arrays at all
KERNEL = ("numba", "llvmlite", "eleves_cir.stepping.kernel", "eleves_cir.stepping.solver",
          "eleves_cir.codegen.llvm")
ARRAYS = ("numpy", "scipy")
PLOTS = ("matplotlib", "pyarrow", "pandas")


def _loaded(*args: str, env: dict[str, str] | None = None
            ) -> tuple[list[str], subprocess.CompletedProcess]:
    """The modules a command loaded in a process of its own (``env``: added to this process's
    environment), and the process."""
    code = ("import atexit, json, sys\n"
            "atexit.register(lambda: print('MODULES ' + json.dumps(sorted(sys.modules)), "
            "file=sys.stderr))\n"
            f"sys.argv = ['elevesc'] + {list(args)!r}\n"
            "from eleves_cir.cli.main import main\n"
            "main()\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env={**os.environ, **(env or {})})
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("MODULES ")]
    assert lines, p.stderr
    return json.loads(lines[-1][len("MODULES "):]), p


def _imported(modules: list[str], names: tuple[str, ...]) -> list[str]:
    return [n for n in names if n in modules]


@pytest.mark.parametrize("args", [("--help",), ("lib",), ("lib", "inertia"), ("--version",)])
def test_help_and_lib_load_no_arrays(args):
    modules, p = _loaded(*args)
    assert p.returncode == 0, p.stderr
    assert _imported(modules, ARRAYS + KERNEL + PLOTS) == []
    if args[0] != "lib":  # lib reads the library's netlists
        assert "lark" not in modules


@pytest.mark.parametrize("model", [RC, NETLISTS / "ev4wd_paper.cir"], ids=["rc_step", "ev"])
def test_check_loads_no_stepping_code(model, tmp_path):
    """check: the compile, the structural analysis and the index reduction of every reachable
    marking (scipy's matching and LU), with no stepping code, numba or plotting; a second check
    of the unchanged netlist loads it all from the compile cache, with no numpy, scipy or
    parser (lark) at all."""
    env = {"ELEVES_CACHE": str(tmp_path / "cache")}
    modules, p = _loaded("check", str(model), env=env)  # cold: an empty cache
    assert p.returncode == 0 and ": ok (" in p.stdout, p.stderr
    assert _imported(modules, KERNEL + PLOTS) == []
    assert "scipy.sparse.csgraph" in modules  # the matching is scipy's
    warm, q = _loaded("check", str(model), env=env)
    assert (q.returncode, q.stdout) == (p.returncode, p.stdout), q.stderr
    assert _imported(warm, ARRAYS + KERNEL + PLOTS + ("lark",)) == []
    assert "eleves_cir.compiler.passes" not in warm
    off, r = _loaded("check", str(model), env={**env, "ELEVES_NO_COMPILE_CACHE": "1"})
    assert r.returncode == 0 and r.stdout == p.stdout, r.stderr
    assert "scipy.sparse.csgraph" in off and "lark" in off  # switched off: all done again


def test_compile_loads_no_stepping_code(tmp_path):
    modules, p = _loaded("compile", str(RC), "-o", str(tmp_path / "rc.net"),
                         env={"ELEVES_NO_COMPILE_CACHE": "1"})
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "rc.net").is_file()
    assert _imported(modules, KERNEL + PLOTS) == []


def test_a_structural_error_is_reported_without_the_kernel(tmp_path):
    """An over-determined net: the error names its relations as before, with no stepping code."""
    bad = ROOT / "tests" / "errors" / "cases" / "102_over_determined.cir"
    modules, p = _loaded("check", str(bad), env={"ELEVES_CACHE": str(tmp_path / "cache")})
    assert p.returncode == 1 and "over-determined" in p.stderr and "X1.e2" in p.stderr, p.stderr
    assert _imported(modules, KERNEL) == []


def test_a_short_run_loads_no_numba(tmp_path):
    """run of a net without events (rc_step): the native loop, loaded by llvmlite from the cache,
    steps it; neither numba nor the kernel nor the plotting is loaded (numba and the kernel's
    load were 0.3 s of a 0.6 s process). The first run of a machine makes the loop's code with
    numba (once): the second is the one a user meets every day."""
    first, p = _loaded("run", str(RC), "-o", str(tmp_path / "r.csv"), "--stop", "1m")
    assert p.returncode == 0, p.stderr
    modules, p = _loaded("run", str(RC), "-o", str(tmp_path / "r.csv"), "--stop", "1m")
    assert p.returncode == 0, p.stderr
    assert "eleves_cir.stepping.native" in modules and "llvmlite" in modules
    assert _imported(modules, ("numba", "eleves_cir.stepping.kernel",
                               "eleves_cir.stepping.native_loop") + PLOTS) == []


def test_run_of_a_net_with_events_loads_the_kernel_but_no_plotting(tmp_path):
    """The contrast: a net with events is the kernel's (numba), and still none of the plotting."""
    hyst = EXAMPLES / "hysteresis_rl.cir"
    modules, p = _loaded("run", str(hyst), "-o", str(tmp_path / "r.csv"), "--stop", "1m")
    assert p.returncode == 0, p.stderr
    assert "eleves_cir.stepping.kernel" in modules and "numba" in modules
    assert _imported(modules, PLOTS) == []
