"""netlists/ev_udds.cir: a battery EV (pmsm_dq with field-oriented control, 9:1 gear, 1600 kg)
following the UDDS cycle (1369 s at 1 ms steps, numba backend), and its energy summary.

Shown here, each against something independent of the part it checks:
- tracking: the speed follows the cycle within 0.5 m/s at every recorded sample (0.1 s);
- energy balance: the energy out of the battery (its EMF) less the energy back equals the
  road loads + the sum of the components' losses (each from its own physical formula: R0·I²,
  1.5·Rs·|i|², the gear's efficiency, brake torque × speed, tyre force × slip speed, the
  inverter's loss model) + the change of kinetic energy, within 0.1 %;
- the positive energy at the tyres equals the road-load integral computed directly from the
  cycle table, (M·a + ½·ρ·Cd·A·v² + Crr·M·g)·v where positive, within 1 %;
- levels agree: the same car with a motor_map built from pmsm_dq's own losses (copper, inverter
  conduction and switching, field weakening) draws the battery energy of the pmsm_dq run within 2 %;
- the summary (elevesc run --summary) and its metadata.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from click.testing import CliRunner

from eleves_cir.cli.main import main
from eleves_cir.compiler.passes import compile_file
from eleves_cir.results.formats import read_result
from eleves_cir.results.summary import format_summary, summarize
from eleves_cir.stepping.solver import Result, param_values, run_options, simulate

from ..conftest import NETLISTS

pytestmark = pytest.mark.slow

EV = NETLISTS / "ev_udds.cir"
CYCLE = NETLISTS / "cycles" / "udds.csv"


def _run(net):
    return simulate(net, options=run_options(net, backend="numba"))


@pytest.fixture(scope="module")
def net():
    return compile_file(EV).net


@pytest.fixture(scope="module")
def udds(net):
    return _run(net)


def map_variant(text: str, values: dict[str, float]) -> str:
    """ev_udds.cir with its drive (between the '>>> drive' and '<<< drive' marks) replaced by a
    motor_map whose loss model is built from the pmsm_dq drive's own parameters (motor_map.cir):
    kc = (Rs + Ron)/(1.5·K²), kt = ksw·Vdc/(1.5·K), kfw = 1.5·(Rs + Ron)·(ψm/Ld)², wfw =
    mfw·Vdc/(√3·K), with Vdc the pack's open-circuit voltage at the initial state of charge."""
    v = values
    K, Rs, Ron, ksw, Ls, p = v["K"], v["Rs"], v["Ron"], v["ksw"], v["Ls"], v["p"]
    mfw = v["REF.mfw"]
    vdc = v["ns"] * 4.05  # ocv table at soc0 = 0.9
    assert v["soc0"] == 0.9
    kc = (Rs + Ron) / (1.5 * K ** 2)
    kt = ksw * vdc / (1.5 * K)
    kfw = 1.5 * (Rs + Ron) * (K / p / Ls) ** 2
    wfw = mfw * vdc / (math.sqrt(3) * K)
    drive = (f"* >>> drive: motor_map level\n"
             ".include \"motor_map.cir\"\n"
             f"MM bus gnd shm tcmd motor_map Tmax=Tmax Pmax=Pmax kc={kc:.9g} kt={kt:.9g} "
             f"kfw={kfw:.9g} wfw={wfw:.9g}\n"
             "der(e_lmot) = MM.Ploss\n"
             "der(e_linv) = 0\n"
             ".output Tm = MM.Tm\n"
             "* <<< drive\n")
    new, n = re.subn(r"\* >>> drive.*?\* <<< drive\n", lambda m: drive, text, flags=re.S)
    assert n == 1
    cycle = CYCLE.as_posix()
    new, n = re.subn(r'file="cycles/udds.csv"', f'file="{cycle}"', new)
    assert n == 1
    return new


@pytest.fixture(scope="module")
def udds_map(net, tmp_path_factory):
    text = map_variant(EV.read_text(encoding="utf-8"), param_values(net))
    path = tmp_path_factory.mktemp("map") / "ev_udds_map.cir"
    path.write_text(text, encoding="utf-8")
    return _run(compile_file(path).net)


def test_run_is_complete(udds):
    assert udds.meta["complete"]
    assert udds["time"][-1] == pytest.approx(1369.0)


def test_tracking_within_half_a_metre_per_second(udds):
    err = np.abs(udds["v"] - udds["v_ref"])
    assert err.max() < 0.5, f"worst error {err.max():.3f} m/s at t = {udds['time'][err.argmax()]}"
    # the reference is the cycle table itself, at every sample
    d = np.loadtxt(CYCLE, delimiter=",", skiprows=1)
    assert np.allclose(udds["v_ref"], np.interp(udds["time"], d[:, 0], d[:, 1]), atol=1e-9)
    # and the distance is the cycle's (11.990 km) within 0.1 %
    assert udds["x"][-1] == pytest.approx(11990.4, rel=1e-3)


def test_energy_balance_closes(udds):
    out = udds["E_batt_out"][-1] - udds["E_batt_out"][0]
    back = udds["E_batt_in"][-1] - udds["E_batt_in"][0]
    losses = {n[len("E_loss_"):]: udds[n][-1] - udds[n][0] for n in udds.names
              if n.startswith("E_loss_")}
    assert set(losses) == {"battery", "motor", "inverter", "gear", "brake", "tyre"}
    assert all(e >= 0 for e in losses.values())
    road = udds["E_road"][-1]
    dkin = udds["E_kin"][-1] - udds["E_kin"][0]
    lhs = out - back
    rhs = road + sum(losses.values()) + dkin
    assert abs(lhs - rhs) < 1e-3 * out, (lhs, rhs)
    # regeneration took back a good part of the braking energy at the tyres
    assert 0.5 < back / udds["E_wheel_in"][-1] < 1.0


def road_load_from_table(M=1600.0, Cd=0.29, A=2.2, Crr=0.009, rho=1.2, g=9.81, n=1000):
    """∫ max((M·a + ½ρ·Cd·A·v² + Crr·M·g)·v, 0) dt over the cycle table (linear between its 1 Hz
    points, a constant on each second), by the midpoint rule with n points a second."""
    d = np.loadtxt(CYCLE, delimiter=",", skiprows=1)
    t, v = d[:, 0], d[:, 1]
    a = np.diff(v) / np.diff(t)
    tm = (np.arange(int(t[-1]) * n) + 0.5) / n
    k = np.minimum(tm.astype(int), len(a) - 1)
    vm = np.interp(tm, t, v)
    F = M * a[k] + 0.5 * rho * Cd * A * vm ** 2 + Crr * M * g * (vm > 0)
    return float(np.sum(np.maximum(F * vm, 0.0)) / n)


def test_positive_wheel_energy_is_the_road_load_of_the_table(udds, net):
    pv = param_values(net)
    assert (pv["M"], pv["Cd"], pv["Af"], pv["Crr"]) == (1600, 0.29, 2.2, 0.009)
    expected = road_load_from_table()
    got = udds["E_wheel_out"][-1]
    assert got == pytest.approx(expected, rel=0.01)


def test_motor_map_level_agrees_with_pmsm_dq(udds, udds_map):
    assert udds_map.meta["complete"]
    e_dq = udds["E_batt_out"][-1] - udds["E_batt_in"][-1]
    e_map = udds_map["E_batt_out"][-1] - udds_map["E_batt_in"][-1]
    assert e_map == pytest.approx(e_dq, rel=0.02)
    # the motor and inverter losses of the map stand for the pmsm_dq drive's
    loss_dq = udds["E_loss_motor"][-1] + udds["E_loss_inverter"][-1]
    assert udds_map["E_loss_motor"][-1] == pytest.approx(loss_dq, rel=0.1)
    assert np.abs(udds_map["v"] - udds_map["v_ref"]).max() < 0.5


def test_summary_figures(udds):
    s = summarize(udds)
    assert s["distance_m"] == pytest.approx(11990.4, rel=1e-3)
    assert s["battery_net_J"] == pytest.approx(s["battery_out_J"] - s["battery_in_J"])
    assert s["Wh_per_km"] == pytest.approx(s["battery_net_J"] / 3600 / 11.9904, rel=1e-3)
    assert 40 < s["Wh_per_km"] < 250
    assert s["soc_start"] == 0.9 and 0.85 < s["soc_end"] < 0.9
    # the state of charge fell by the charge drawn: Q·Δsoc = ∫I dt, whose energy at the EMF is
    # between the open-circuit voltages at the start and at the end
    de = s["battery_net_J"]
    dq = (s["soc_start"] - s["soc_end"]) * 171.4 * 3600
    assert 96 * 4.0 < de / dq < 96 * 4.06
    assert s["speed_error_max_mps"] < 0.5
    assert abs(s["balance_residual_rel"]) < 1e-3
    text = format_summary(s)
    for word in ("distance", "Wh/km", "state of charge", "tracking", "battery", "gear"):
        assert word in text


def test_summary_from_power_columns_matches_the_integrators(udds):
    """The summary integrates P_batt from the samples when the cumulative columns are missing:
    at 0.1 s samples that is close to the net's own integral."""
    cols = {k: udds[k] for k in ("time", "v", "v_ref", "P_batt", "soc")}
    s = summarize(Result(cols, {}))
    assert s["sources"]["battery"] == "integrated from the samples"
    assert s["battery_out_J"] == pytest.approx(udds["E_batt_out"][-1], rel=0.01)
    assert s["distance_m"] == pytest.approx(udds["x"][-1], rel=1e-3)


def test_cli_summary_prints_and_stores_it(tmp_path, udds):
    out = tmp_path / "r.csv"
    r = CliRunner().invoke(main, ["run", str(EV), "--stop", "60", "--summary", "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "Wh/km" in r.output and "worst speed-tracking error" in r.output
    res = read_result(out)
    s = res.meta["summary"]
    assert s["distance_m"] == pytest.approx(res["x"][-1] - res["x"][0])
    assert set(s["losses_J"]) == {"battery", "motor", "inverter", "gear", "brake", "tyre"}
    json.dumps(s)
