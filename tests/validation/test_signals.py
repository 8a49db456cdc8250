"""The signal-domain blocks of netlists/lib/signals.cir against their defining equations, on a
divider measured by its sensors: 10 V on R1 = 1 kΩ in series with R2 = 3 kΩ, so i = 2.5 mA and
the voltage across R2 is 7.5 V (relative 1e-12)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate

NET = """
.include "electrical.cir"
.include "signals.cir"
V1 in gnd vsource V=10
AM in a im current_sensor
R1 a b resistor R=1k
R2 b gnd resistor R=3k
VM b gnd vm voltage_sensor
K1 k signal_const value=2.5
S1 s signal_sine offset=0.5 amp=2 f=100 phase=0.3
SUM vm im e signal_sum ka=2 kb=-1000
G0 gnd ground
.output im = im
.output vm = vm
.output k = k
.output s = s
.output e = e
.output vb = b.v
.tran step=10u stop=20m
"""


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    path = tmp_path_factory.mktemp("signals") / "blocks.cir"
    path.write_text(NET, encoding="utf-8")
    c = compile_file(path)
    return simulate(c.net, options=run_options(c.net))


def test_current_sensor_reads_the_series_current(run):
    """y = p.i = V/(R1 + R2) = 2.5 mA, with no voltage drop."""
    assert np.allclose(run["im"], 10 / 4e3, rtol=1e-12)


def test_voltage_sensor_reads_without_loading(run):
    """y = p.v - n.v = V·R2/(R1 + R2) = 7.5 V, and the divider is not loaded by it."""
    assert np.allclose(run["vm"], 7.5, rtol=1e-12)
    assert np.allclose(run["vb"], 7.5, rtol=1e-12)


def test_signal_const(run):
    assert np.all(run["k"] == 2.5)


def test_signal_sine(run):
    """y = offset + amp·sin(2π·f·t + phase)."""
    t = run["time"]
    assert np.allclose(run["s"], 0.5 + 2 * np.sin(2 * math.pi * 100 * t + 0.3), rtol=0, atol=1e-12)


def test_signal_sum(run):
    """y = ka·a + kb·b = 2·7.5 - 1000·0.0025 = 12.5."""
    assert np.allclose(run["e"], 12.5, rtol=1e-12)
