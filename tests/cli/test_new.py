"""elevesc new: every combination of --config, --motor, --supply and --body writes a netlist that
compiles and runs its whole default profile (25 s) as written (3 x 3 x 4 x 2 = 72), and the
command's usage errors.

The runs take the default compiled backend at the netlist's own step (1 ms, 25,000 steps), as a
user's first `elevesc run` would.  What a combination costs is its net's native code (0.3-1.8 s);
the 25 s of stepping take 0.02-0.2 s of it (measured on the loaded 2-core machine: the 72 runs in
about 80 s, of which 6 s of stepping), so every combination runs its whole profile in CI.  The
profile (0 to 12 m/s in 8 s, held, back to rest at 23 s) has the load dump at 8 s where the 12
fuel-cell combinations with a PMSM or a DC motor used to stop (Newton cycling on the fuel cell's
clamped polarisation curve, netlists/lib/supplies.cir).
"""

from __future__ import annotations

import ctypes
import glob
import os

import numpy as np
import pytest
from click.testing import CliRunner

from eleves_cir.cli.main import main
from eleves_cir.compiler.builder import BODIES, CONFIGS, MOTORS, SUPPLIES, all_combinations, build_netlist
from eleves_cir.compiler.passes import compile_file
from eleves_cir.results.summary import summarize
from eleves_cir.stepping.solver import run_options, simulate

from ..conftest import ROOT


@pytest.fixture(scope="module", autouse=True)
def _one_blas_thread():
    """Small dense LU factorisations run many times faster on one OpenBLAS thread, above all on
    a loaded machine; restore the setting afterwards."""
    import scipy
    handles = []
    pattern = os.path.join(os.path.dirname(scipy.__file__), os.pardir, "scipy.libs",
                           "libscipy_openblas*.so")
    for path in glob.glob(pattern):
        try:
            lib = ctypes.CDLL(path)
            get, put = lib.scipy_openblas_get_num_threads, lib.scipy_openblas_set_num_threads
        except (OSError, AttributeError):
            continue
        handles.append((put, get()))
        put(1)
    yield
    for put, n in handles:
        put(n)


def _id(combo):
    return "-".join(combo)


# what the README promises of every combination (test_readme_says_what_is_checked reads it there)
PROFILE_S = 25.0          # the whole default profile
TRACK_AFTER_S = 1.0       # the speed follows the profile within TRACK_MPS after this
TRACK_MPS = 0.1
BALANCE = 1e-3            # the energy balance closes within 0.1 % of the energy out


@pytest.mark.parametrize("combo", all_combinations(), ids=_id)
def test_new_runs_its_whole_profile(tmp_path, combo):
    config, motor, supply, body = combo
    path = tmp_path / "my_ev.cir"
    r = CliRunner().invoke(main, ["new", str(path), "--config", config, "--motor", motor,
                                  "--supply", supply, "--body", body])
    assert r.exit_code == 0, r.output
    text = path.read_text(encoding="utf-8")
    assert f"--config {config} --motor {motor} --supply {supply} --body {body}" in text
    assert ".tran step=1m stop=25 interval=0.1" in text
    net = compile_file(path).net
    res = simulate(net, options=run_options(net, backend="numba"))  # the netlist's own analysis
    assert res.meta["stepping"] == "compiled kernel"
    assert res.meta["complete"] and res.meta["t_end"] == pytest.approx(PROFILE_S)
    assert res.meta["steps"] == 25000
    t, v, vref = res["time"], res["v"], res["v_ref"]
    assert t[-1] == pytest.approx(PROFILE_S) and len(t) == 251
    for name in res.names:
        assert np.all(np.isfinite(res[name])), name
    assert np.max(vref) == pytest.approx(12.0) and vref[-1] == 0.0
    late = t >= TRACK_AFTER_S
    assert np.max(np.abs(v[late] - vref[late])) < TRACK_MPS, "the vehicle follows the profile"
    assert np.max(np.abs(v - vref)) < 0.5  # the start (an induction motor builds its flux first)
    assert abs(v[-1]) < 0.05, "at rest at the end"
    assert res["x"][-1] == pytest.approx(180.0, abs=0.5)  # the area under the profile
    s = summarize(res)
    assert abs(s["balance_residual_rel"]) < BALANCE, "the energy balance closes"
    assert res["E_batt_out"][-1] > res["E_wheel_out"][-1] > 0
    assert any(n.startswith("E_loss_") for n in res.names)
    if supply == "fuel_cell":
        assert res["E_batt_in"][-1] < 1.0, "the stack takes (almost) no charge back: it blocks"


def test_readme_says_what_is_checked():
    """The README's sentence on the builder states what test_new_runs_its_whole_profile checks."""
    text = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
    sentence = next(s for s in text.split(". ") if "the 72 combinations" in s)
    assert f"whole {PROFILE_S:g} s profile" in sentence
    assert "compiled kernel" in sentence and "its own 1 ms step" in sentence
    assert f"within {TRACK_MPS:g} m/s after the first second" in sentence
    assert f"within {100 * BALANCE:g} %" in sentence
    assert "tests/cli/test_new.py" in sentence


def test_new_netlist_is_readable_and_parameters_come_first():
    text = build_netlist("my_ev.cir", "integral", "pmsm", "battery", "planar")
    lines = text.splitlines()
    assert lines[0].startswith("* my_ev.cir: an electric vehicle written by `elevesc new`")
    first_instance = next(k for k, ln in enumerate(lines) if ln.startswith("G0 "))
    params = [k for k, ln in enumerate(lines) if ln.startswith(".param ")]
    assert params and max(params) < first_instance, "every parameter before the first element"
    for ln in lines:
        if ln.startswith(".param "):
            assert '"' in ln and "[" in ln, f"a parameter without unit or description: {ln}"
    # one drive per driven wheel: four motors for integral traction, two otherwise
    assert sum(ln.startswith("M") and " pmsm_dq " in ln for ln in lines) == 4
    two = build_netlist("x.cir", "propulsion", "dc", "battery", "longitudinal")
    assert [ln.split()[0] for ln in two.splitlines() if " dc_motor " in ln] == ["M2", "M4"]
    front = build_netlist("x.cir", "traction", "induction", "battery", "longitudinal")
    assert [ln.split()[0] for ln in front.splitlines() if " induction_dq " in ln] == ["M1", "M3"]


def test_new_fuel_cell_alone_has_no_regeneration():
    text = build_netlist("x.cir", "traction", "pmsm", "fuel_cell", "longitudinal")
    assert ".param regen = 0 [1]" in text
    assert ".param regen = 1 [1]" in build_netlist("x.cir", "traction", "pmsm",
                                                   "fuel_cell+ultracapacitor", "longitudinal")


def test_new_refuses_to_overwrite_and_bad_choices(tmp_path):
    runner = CliRunner()
    path = tmp_path / "a.cir"
    assert runner.invoke(main, ["new", str(path)]).exit_code == 0
    r = runner.invoke(main, ["new", str(path)])
    assert r.exit_code == 2 and "exists" in r.output
    assert runner.invoke(main, ["new", str(path), "--force"]).exit_code == 0
    r = runner.invoke(main, ["new", str(tmp_path / "b.cir"), "--motor", "stepper"])
    assert r.exit_code == 2
    r = runner.invoke(main, ["new", str(tmp_path / "b.txt")])
    assert r.exit_code == 2 and ".cir" in r.output


def test_choices_match_the_cli():
    assert len(all_combinations()) == len(CONFIGS) * len(MOTORS) * len(SUPPLIES) * len(BODIES) == 72
    from eleves_cir.cli.main import new_cmd
    choices = {p.name: tuple(p.type.choices) for p in new_cmd.params if hasattr(p.type, "choices")}
    assert choices == {"config": CONFIGS, "motor": MOTORS, "supply": SUPPLIES, "body": BODIES}
