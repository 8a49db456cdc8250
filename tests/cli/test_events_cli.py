"""What ``elevesc run`` says about located events (issue 17): the run's line counts the firings
and the instants located within a step, the result's metadata holds both counts, and
``.options locate_events=0`` travels through the ``.net`` to the run."""

from __future__ import annotations

import json

from click.testing import CliRunner

from eleves_cir.cli.main import main
from eleves_cir.results.formats import read_result

from ..conftest import EXAMPLES

BUCK = """.include "electrical.cir"
.include "signals.cir"
.include "switching.cir"
V1 in gnd vsource V=48
DUTY d signal_const value=0.37
PWM1 d gate pwm f=23.7k
S1 in sw gate switch
D1 gnd sw diode
L1 sw out inductor L=100u
C1 out gnd capacitor C=100u
R1 out gnd resistor R=2
G0 gnd ground
.output vout = out.v
.tran step=1u stop=1m
{options}
"""


def test_the_run_line_counts_the_located_instants(tmp_path):
    out = tmp_path / "r.csv"
    r = CliRunner().invoke(main, ["run", str(EXAMPLES / "hysteresis_rl.cir"), "-o", str(out),
                                  "--step", "10u", "--stop", "10m"])
    assert r.exit_code == 0, r.output
    res = read_result(out)
    n = res.meta["events_located"]
    assert n > 50 and res.meta["part_steps"] == n  # one rest of a step after each instant
    assert f"({res.meta['firings']} firings, {n} of their instants located within a step)" \
        in r.output
    meta = json.loads((tmp_path / "r.csv.json").read_text(encoding="utf-8"))
    assert meta["meta"]["events_located"] == n


def test_locate_events_travels_through_the_net(tmp_path):
    """Compiled with .options locate_events=0, the .net says so and its run fires on the grid;
    without, the same buck locates its pwm edges (23.7 kHz at 1 us: none on the grid)."""
    runner = CliRunner()
    counts = {}
    for name, options in (("grid", ".options locate_events=0"), ("located", "")):
        cir = tmp_path / f"{name}.cir"
        cir.write_text(BUCK.format(options=options), encoding="utf-8")
        net = tmp_path / f"{name}.net"
        r = runner.invoke(main, ["compile", str(cir), "-o", str(net)])
        assert r.exit_code == 0, r.output
        text = net.read_text(encoding="utf-8")
        assert ("options | locate_events | 0" in text) == (name == "grid")
        out = tmp_path / f"{name}.csv"
        r = runner.invoke(main, ["run", str(net), "-o", str(out)])
        assert r.exit_code == 0, r.output
        counts[name] = read_result(out).meta["events_located"]
    assert counts["grid"] == 0 and counts["located"] > 40
