"""The operating point and the small-signal response (issue 18) against ngspice's ``.op`` and
``.ac`` (tests/validation/ngspice.py: ``run_op``, ``run_ac``; skipped with the reason when
ngspice is not on PATH).

- ``ac_rlc`` (tests/validation/circuits/ac_rlc.cir, twin .sp): 10 ohm, L1 = 1 mH into a node that
  10 uF and 50 ohm hold, and a series L2-C2 notch at 3.2 kHz; 81 frequencies, 10 Hz to 100 kHz.
- an LC ladder of 40 sections (L = 1 mH, C = 1 uF: cut-off 10.07 kHz, Z0 = 31.6 ohm, matched
  at both ends), generated here for both programs; 20 points a decade, 10 Hz to 20 kHz: the
  voltage after sections 20 and 40 and the first inductor's current.  Beyond the cut-off the
  response falls steeply (-911 dB at 20 kHz after 40 sections): the comparison holds there too.
- ``op_diode``: a diode written as an exponential law behind 1 kohm from 5 V, beside a divider,
  against ngspice's diode model (the same law: Vt is ngspice's kT/q) and against a behavioural
  source with the law itself.  Our Newton from the initial values does not converge; the damped
  Newton does (the report says so).  ngspice needs its gmin stepping for the behavioural deck.

The tolerances are the issue's: magnitude within 0.01 dB, phase within 0.01 degree, the
operating point within 1e-6 relative.  Measured (numpy backend, this machine):

| case | magnitude | phase | operating point |
| --- | --- | --- | --- |
| ac_rlc (4 outputs) | 1.5e-13 dB | 2.1e-11 ° | |
| ladder, 40 sections (3 outputs, down to -911 dB) | 7.0e-13 dB | 1.6e-12 ° | |
| op_diode, diode model | | | 6.0e-12 (vd), 7.1e-13 (iv), 1e-16 (vm) |
| op_diode, behavioural source | | | the same |

Both programs solve the same linear equations with a direct LU: what differs is rounding.  A
1 % change of one element moves the answers by orders of magnitude more than the tolerance
(test_the_comparison_can_fail).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eleves_cir.analyses.ac import ac
from eleves_cir.analyses.op import operating_point
from eleves_cir.compiler.passes import compile_file

from . import ngspice

CIRCUITS = Path(__file__).parent / "circuits"
DB_TOL = 0.01       # dB
PHASE_TOL = 0.01    # degrees
OP_RTOL = 1e-6


@pytest.fixture(autouse=True)
def _ngspice():
    ngspice.require()


def errors(ours: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """The largest magnitude error [dB] and phase error [degrees, wrapped: the angle of the
    ratio] of ``ours`` against ``ref``."""
    ratio = ours / ref
    return (float(np.max(np.abs(20 * np.log10(np.abs(ratio))))),
            float(np.max(np.abs(np.degrees(np.angle(ratio))))))


def compile_text(tmp_path: Path, text: str):
    p = tmp_path / "c.cir"
    p.write_text(text, encoding="utf-8")
    return compile_file(p).net


RLC_VECTORS = {"vb": "v(b)", "il1": "i(L1)", "il2": "i(L2)", "vc2": "v(c)"}


def test_rlc_filter_against_ngspice_ac():
    net = compile_file(CIRCUITS / "ac_rlc.cir").net
    ref = ngspice.run_ac((CIRCUITS / "ac_rlc.sp").read_text(), RLC_VECTORS, 20, 10, 1e5)
    assert len(ref.freq) == 81
    r = ac(net, "V1", list(RLC_VECTORS), freq_hz=ref.freq)
    for k, name in enumerate(RLC_VECTORS):
        db, ph = errors(r.response[:, k], ref[name])
        assert db < DB_TOL and ph < PHASE_TOL, (name, db, ph)
    # the notch is there: |vb| at 3.18 kHz is 40 dB below its low-frequency value
    mag = r.mag_db()[:, 0]
    assert mag.min() < mag[0] - 40


def ladder(n: int, spice: bool) -> str:
    """An LC ladder of n sections (L = 1 mH series, C = 1 uF shunt) from a source behind
    31.6 ohm into 31.6 ohm: our .cir, or the ngspice deck's element lines."""
    z0 = "31.6227766"
    if spice:
        lines = ["V1 in 0 DC 0 AC 1", f"RS in n0 {z0}"]
        for k in range(1, n + 1):
            lines += [f"L{k} n{k - 1} n{k} 1m", f"C{k} n{k} 0 1u"]
        lines.append(f"RL n{n} 0 {z0}")
        return "\n".join(lines)
    lines = ['.include "electrical.cir"', "V1 in gnd vsource V=0", f"RS in n0 resistor R={z0}"]
    for k in range(1, n + 1):
        lines += [f"L{k} n{k - 1} n{k} inductor L=1m", f"C{k} n{k} gnd capacitor C=1u"]
    lines += [f"RL n{n} gnd resistor R={z0}", "G0 gnd ground",
              f".output vmid = n{n // 2}.v", f".output vout = n{n}.v", ".output i1 = L1.i",
              ".tran step=1u stop=1m"]
    return "\n".join(lines) + "\n"


def test_lc_ladder_of_40_sections_against_ngspice_ac(tmp_path):
    net = compile_text(tmp_path, ladder(40, spice=False))
    vectors = {"vmid": "v(n20)", "vout": "v(n40)", "i1": "i(L1)"}
    ref = ngspice.run_ac(ladder(40, spice=True), vectors, 20, 10, 2e4)
    r = ac(net, "V1", list(vectors), freq_hz=ref.freq)
    for k, name in enumerate(vectors):
        db, ph = errors(r.response[:, k], ref[name])
        assert db < DB_TOL and ph < PHASE_TOL, (name, db, ph)
    # matched: the pass band is flat at -6 dB, and the stop band falls far
    vout = r.mag_db()[:, 1]
    assert abs(vout[0] + 6.02) < 0.01
    assert vout[-1] < -100


OP_VECTORS = {"vd": "v(a)", "vm": "v(m)", "iv": "i(v1)"}


@pytest.mark.parametrize("deck", ["model", "behavioural"])
def test_diode_operating_point_against_ngspice_op(deck):
    net = compile_file(CIRCUITS / "op_diode.cir").net
    text = (CIRCUITS / "op_diode.sp").read_text()
    if deck == "behavioural":
        text = text.replace("D1 a 0 DX", "B1 a 0 I=1e-14*(exp(v(a)/0.025864917007157463)-1)")
    ref = ngspice.run_op(text, OP_VECTORS)
    op = operating_point(net)
    assert op.stage == "damped newton"  # plain Newton overshoots into exp(5 V / Vt)
    for name, v in ref.items():
        assert op[name] == pytest.approx(v, rel=OP_RTOL), name
    assert 0.69 < op["vd"] < 0.70


def test_the_comparison_can_fail(tmp_path):
    """A 1 % change of one element takes the comparisons far beyond their tolerances."""
    text = (CIRCUITS / "ac_rlc.cir").read_text().replace("L2 b c inductor L=2.5m",
                                                        "L2 b c inductor L=2.525m")
    net = compile_text(tmp_path, text)
    ref = ngspice.run_ac((CIRCUITS / "ac_rlc.sp").read_text(), RLC_VECTORS, 20, 10, 1e5)
    r = ac(net, "V1", ["vb"], freq_hz=ref.freq)
    db, ph = errors(r.response[:, 0], ref["vb"])
    assert db > 100 * DB_TOL and ph > 100 * PHASE_TOL
    op_text = (CIRCUITS / "op_diode.cir").read_text().replace("R1 in a resistor R=1k",
                                                              "R1 in a resistor R=1.01k")
    op = operating_point(compile_text(tmp_path, op_text))
    ref_op = ngspice.run_op((CIRCUITS / "op_diode.sp").read_text(), OP_VECTORS)
    assert abs(op["iv"] / ref_op["iv"] - 1) > 100 * OP_RTOL
