"""The drive cycles of netlists/cycles/: durations, distances, and NEDC generated from its
regulatory definition (4 x ECE-15 + EUDC, UNECE R101)."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file

from ..conftest import NETLISTS

CYCLES = NETLISTS / "cycles"

# file: (duration [s], distance [km] as stated in the cycles' README, max speed [km/h])
EXPECTED = {
    "udds": (1369, 11.990, 91.25),
    "hwfet": (765, 16.507, 96.40),
    "us06": (600, 12.888, 129.23),
    "wltc_3b": (1800, 23.266, 131.3),
    "nedc": (1180, 11.013, 120.0),
}


def load(name: str) -> np.ndarray:
    lines = (CYCLES / f"{name}.csv").read_text(encoding="utf-8").splitlines()
    assert lines[0] == "time_s,speed_mps"
    return np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_cycle_duration_distance_and_format(name):
    d = load(name)
    t, v = d[:, 0], d[:, 1]
    duration, km, vmax_kmh = EXPECTED[name]
    assert t[0] == 0 and t[-1] == duration
    assert np.all(np.diff(t) == 1.0), "1 Hz samples"
    assert np.all(v >= 0) and v[0] == 0 and v[-1] == 0
    distance = float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t)))
    assert distance / 1000 == pytest.approx(km, abs=0.0005)
    assert v.max() * 3.6 == pytest.approx(vmax_kmh, abs=0.05)


def _generator():
    spec = importlib.util.spec_from_file_location("make_nedc", CYCLES / "make_nedc.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_nedc_csv_is_the_generators_output():
    assert (CYCLES / "nedc.csv").read_text(encoding="utf-8") == _generator().csv_text()


def test_nedc_from_its_definition():
    gen = _generator()
    pts = gen.breakpoints()
    # 4 x ECE-15 (195 s) + EUDC (400 s)
    assert sum(d for d, _ in gen.ECE15) == 195
    assert sum(d for d, _ in gen.EUDC) == 400
    assert pts[-1][0] == 1180
    d = load("nedc")
    t, v = d[:, 0], d[:, 1]

    def dist(a, b):
        k = (t >= a) & (t <= b)
        return float(np.trapezoid(v[k], t[k]))

    # exact piecewise-linear distances (km/h·s summed by hand from the table / 3.6)
    ece = 3652.5 / 3.6
    eudc = 25037.5 / 3.6
    for k in range(4):
        assert dist(195 * k, 195 * (k + 1)) == pytest.approx(ece, abs=1e-3)
        assert np.array_equal(v[195 * k:195 * (k + 1) + 1], v[0:196])
    assert dist(780, 1180) == pytest.approx(eudc, abs=1e-3)
    total = dist(0, 1180)
    assert total == pytest.approx(11013.194, abs=0.01)   # the figure this definition gives
    # the regulation states 11.007 km (4 x 1.013 + 6.955, rounded part distances): 0.056 % off
    assert abs(total - 11007) / 11007 < 0.001
    # the nominal accelerations of the regulation, within their rounding (0.01-0.02 m/s^2)
    a = np.diff(v)
    assert a.max() == pytest.approx(1.04, abs=0.01)
    assert a.min() == pytest.approx(-1.39, abs=0.01)
    assert v.max() * 3.6 == pytest.approx(120.0, abs=1e-4)
    # average speed over the cycle: 33.6 km/h (R101)
    assert total / 1180 * 3.6 == pytest.approx(33.6, abs=0.05)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_cycle_reads_as_a_file_table(name, tmp_path):
    """Each cycle is a valid '.table ... file=' for the compiler (its points reach the .net)."""
    src = (f'.table cyc file="{(CYCLES / (name + ".csv")).as_posix()}" x=time_s y=speed_mps\n'
           ".state x = 0 [m]\nder(x) = lookup(cyc, time)\n"
           ".output v = lookup(cyc, time)\n.tran step=1 stop=2\n")
    (tmp_path / "cyc.cir").write_text(src, encoding="utf-8")
    net = compile_file(tmp_path / "cyc.cir").net
    (table,) = net.tables
    d = load(name)
    assert len(table.xs) == len(d)
    assert math.isclose(table.ys[-2], d[-2, 1])
