"""A non-editable install works: build the wheel, install it into a fresh virtual environment,
and from a folder outside the repository compile and run a netlist that includes the library.
The wheel carries numba's cache of the stepping kernel (hatch_build.py): the installed package
loads it instead of compiling it (15-35 s) on its first run."""

import json
import os
import subprocess
import sys
import venv

import pytest

from .conftest import ROOT

NETLIST = """* a netlist outside the repository, using the installed library
.include "electrical.cir"
.include "motor_dc.cir"
.include "rotational.cir"
V1 s gnd vstep V1=12
M1 s gnd sh dc_motor R=0.5 L=1.5mH K=0.05
J1 sh inertia J=2.5e-4
G0 gnd ground
.output w = sh.w
.tran step=1m stop=0.05
"""


@pytest.mark.slow
def test_wheel_installs_and_runs_outside_the_repo(tmp_path):
    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(ROOT)],
                   check=True)
    wheels = list(dist.glob("eleves_cir-*.whl"))
    assert len(wheels) == 1
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / ("Scripts" if os.name == "nt" else "bin") / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", str(wheels[0])], check=True)
    work = tmp_path / "elsewhere"
    work.mkdir()
    (work / "motor.cir").write_text(NETLIST)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "ELEVES_PATH")}
    where = subprocess.run([str(py), "-c", "import eleves_cir; print(eleves_cir.__file__)"], cwd=work,
                           env=env, check=True, capture_output=True, text=True).stdout
    assert str(env_dir) in where and str(ROOT) not in where
    elevesc = env_dir / "bin" / "elevesc"
    c = subprocess.run([str(elevesc), "compile", "motor.cir"], cwd=work, env=env, capture_output=True,
                       text=True)
    assert c.returncode == 0, c.stderr
    assert "lib/motor_dc.cir" in (work / "motor.net").read_text()
    r = subprocess.run([str(elevesc), "run", "motor.net", "-o", "out.csv", "--backend", "numpy"], cwd=work,
                       env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rows = (work / "out.csv").read_text().splitlines()
    assert rows[0] == "time,w"  # a plain table: header, then numbers (metadata in out.csv.json)
    assert len(rows) == 1 + 51
    assert (work / "out.csv.json").exists()
    w_end = float(rows[-1].split(",")[1])
    assert 0 < w_end < 0.05 * 12 / (0.05 * 0.05)
    # the kernel's cache came with the wheel, and the installed package finds it: its first
    # compiled run loads the kernel (numba's own count of compilations says so), and says nothing
    import zipfile
    names = zipfile.ZipFile(wheels[0]).namelist()
    assert any(n.startswith("eleves_cir/stepping/__pycache__/kernel.kernel-") and n.endswith(".nbi")
               for n in names), names
    check = ("from eleves_cir.stepping import jitcache; cached = jitcache.kernel_cached(); "
             "from eleves_cir.stepping import kernel; "
             "print(cached, sum(kernel.kernel.stats.cache_misses.values()))")
    got = subprocess.run([str(py), "-c", check], cwd=work, env=env, check=True, capture_output=True,
                         text=True).stdout.split()
    assert got == ["True", "0"], got
    r = subprocess.run([str(elevesc), "run", "motor.net", "-o", "out2.csv", "--backend", "numba"],
                       cwd=work, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "compiling the stepping kernel" not in r.stderr
    # the native loop's IR came with the wheel too: a first run of the net without events, with
    # an empty cache, steps in the native loop without making it (nor loading numba)
    assert "eleves_cir/stepping/__pycache__/native_loop.ll" in names
    fresh = dict(env, ELEVES_CACHE=str(tmp_path / "fresh-cache"))
    code = ("import sys, atexit; atexit.register(lambda: print('NUMBA', 'numba' in sys.modules, "
            "file=sys.stderr)); sys.argv = ['elevesc', 'run', 'motor.net', '-o', 'out3.csv']; "
            "from eleves_cir.cli.main import main; main()")
    r = subprocess.run([str(py), "-c", code], cwd=work, env=fresh, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "making the native stepping loop" not in r.stderr and "NUMBA False" in r.stderr, r.stderr
    meta = json.loads((work / "out3.csv.json").read_text())["meta"]
    assert meta["stepping"] == "native loop"
