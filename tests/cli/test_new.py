"""elevesc new: every combination of --config, --motor, --supply and --body writes a netlist that
compiles and runs 1 s as written (3 x 3 x 4 x 2 = 72), and the command's usage errors.

The runs take the default compiled backend at the netlist's own step, as a user's first
`elevesc run` would (a net's native code compiles in a fraction of a second).  The driver's speed
profile starts moving at t = 0, so the second exercises traction through every motor and supply.
"""

from __future__ import annotations

import ctypes
import glob
import os

import numpy as np
import pytest
from click.testing import CliRunner

from eleves_cir.builder import BODIES, CONFIGS, MOTORS, SUPPLIES, all_combinations, build_netlist
from eleves_cir.cli import main
from eleves_cir.compiler import compile_file
from eleves_cir.solver import run_options, simulate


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


@pytest.mark.parametrize("combo", all_combinations(), ids=_id)
def test_new_compiles_and_runs_one_second(tmp_path, combo):
    config, motor, supply, body = combo
    path = tmp_path / "my_ev.cir"
    r = CliRunner().invoke(main, ["new", str(path), "--config", config, "--motor", motor,
                                  "--supply", supply, "--body", body])
    assert r.exit_code == 0, r.output
    text = path.read_text(encoding="utf-8")
    assert f"--config {config} --motor {motor} --supply {supply} --body {body}" in text
    net = compile_file(path).net
    res = simulate(net, options=run_options(net, stop=1.0, interval=0.1, backend="numba"))
    assert res.meta["stepping"] == "compiled kernel"
    assert res.meta["complete"]
    v, vref = res["v"], res["v_ref"]
    assert vref[-1] == pytest.approx(1.5)               # the profile: 12 m/s at 8 s
    assert abs(v[-1] - vref[-1]) < 0.1, "the vehicle follows the profile"
    for name in ("E_batt_out", "E_wheel_out", "E_road", "E_kin", "P_batt", "x"):
        assert np.all(np.isfinite(res[name]))
    assert res["E_batt_out"][-1] > res["E_wheel_out"][-1] > 0
    assert any(n.startswith("E_loss_") for n in res.names)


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
    from eleves_cir.cli import new_cmd
    choices = {p.name: tuple(p.type.choices) for p in new_cmd.params if hasattr(p.type, "choices")}
    assert choices == {"config": CONFIGS, "motor": MOTORS, "supply": SUPPLIES, "body": BODIES}
