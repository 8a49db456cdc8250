"""pmsm_abc (netlists/lib/motors_ac.cir) against the analytic solution.

netlists/examples/validation/pmsm_sine.cir feeds the motor from three balanced sine voltage
sources synchronous with the rotor (Vk = V·sin(θe + φ - k·2π/3), θe = p·ω·t) at a constant speed.
The star point then stays at 0 V and each phase is an R-L circuit with the EMF +K·ω·sin(θk) of
eq. 13, so from zero current the exact solution is the forced phasor response plus the natural
mode e^{-t·Rs/Ls}:
    ik(t) = Im(I·e^{j·θk}) - Im(I·e^{-j·k·2π/3})·e^{-t·Rs/Ls},  I = (V·e^{jφ} + K·ω)/(Rs + j·ωe·Ls)
and the torque is Tm = -K·Σ ik·sin θk (eq. 14), -1.5·K·|I|·cos(arg I) in steady state.
Tolerances: the phasor (least-squares fit of the run) within 0.5 % in amplitude and 5 mrad in
phase; the whole waveforms of the currents and the torque within 0.1 % of their peak; vn = 0.
"""

import math

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import run_options, simulate

from ..conftest import EXAMPLES

LS, RS, K, P = 10.4e-3, 0.15, 5.318, 16
V, PHI = 100.0, 1.2
SHIFTS = {"ia": 0.0, "ib": 2 * math.pi / 3, "ic": 4 * math.pi / 3}


@pytest.fixture(scope="module")
def net():
    return compile_file(EXAMPLES / "validation" / "pmsm_sine.cir").net


def analytic(t, W):
    we = P * W
    I = (V * np.exp(1j * PHI) + K * W) / (RS + 1j * we * LS)
    cur = {}
    for name, sh in SHIFTS.items():
        cur[name] = (np.imag(I * np.exp(1j * (we * t - sh)))
                     - np.imag(I * np.exp(-1j * sh)) * np.exp(-t * RS / LS))
    tm = -K * sum(cur[n] * np.sin(we * t - sh) for n, sh in SHIFTS.items())
    return I, cur, tm


def fit_phasor(t, x, we, sh):
    """Least-squares fit of x = Im(I·e^{j(we·t - sh)}) + c·e^{-t·Rs/Ls}; returns I."""
    th = we * t - sh
    A = np.column_stack([np.sin(th), np.cos(th), np.exp(-t * RS / LS)])
    coef, *_ = np.linalg.lstsq(A, x, rcond=None)
    return complex(coef[0], coef[1])  # Im((a + jb)·e^{jθ}) = a·sin θ + b·cos θ


@pytest.mark.parametrize("W", [2.0, 10.0])
def test_pmsm_abc_sine_supply_matches_analytic(net, W):
    r = simulate(net, overrides={"W": W}, options=run_options(net, step=1e-4, stop=0.25))
    t = r["time"]
    I, cur, tm = analytic(t, W)
    for name, sh in SHIFTS.items():
        got = fit_phasor(t, r[name], P * W, sh)
        err = np.max(np.abs(r[name] - cur[name])) / np.max(np.abs(cur[name]))
        print(f"W = {W}: {name} |I| = {abs(got):.4f} A (analytic {abs(I):.4f}), arg = "
              f"{np.angle(got):.5f} rad ({np.angle(I):.5f}), waveform error {err:.2e} of peak")
        assert abs(abs(got) / abs(I) - 1) < 5e-3
        assert abs(np.angle(got / I)) < 5e-3
        assert err < 1e-3
    terr = np.max(np.abs(r["Tm"] - tm)) / np.max(np.abs(tm))
    tss = -1.5 * K * abs(I) * math.cos(np.angle(I))
    print(f"W = {W}: torque at 0.25 s {r['Tm'][-1]:.3f} N·m (analytic {tm[-1]:.3f}, steady "
          f"{tss:.3f}), waveform error {terr:.2e} of peak")
    assert terr < 1e-3
    assert np.max(np.abs(r["vn"])) < 1e-6 * V
    assert r["theta"][-1] == pytest.approx(P * W * 0.25, rel=1e-9)
