"""The paper's system (netlists/ev4wd_paper.cir) against the independent implementation of the
spec (tests/validation/ev4wd_reference.py, scipy solve_ivp LSODA, rtol = atol = 1e-8), and the
shape of the paper's results.

Tolerances are the spec's ("What agreement means", level avg): vx and w1..w4 within 0.5 % of
their peak, vy and r within 2 % of their peak, X and Y within 0.5 m.  The reference is compared
on the first REF_STOP seconds here (12 s: the start, the plateau and the start of the turn; set
ELEVES_FULL=1 for the whole 35 s); the full comparison is also a command:
``python -m tests.validation.compare_ev4wd``.
"""

import os

import numpy as np
import pytest

from eleves_cir.net import load_net
from eleves_cir.stepping.solver import run_options, simulate

from ..conftest import NETLISTS
from .ev4wd_reference import fit_circle
from .ev4wd_reference import simulate as reference_simulate

FULL = os.environ.get("ELEVES_FULL") == "1"
REF_STOP = 35.0 if FULL else 12.0
SPEC_COLUMNS = (["time", "vx", "vy", "r", "X", "Y", "psi", "delta"]
                + [f"{k}{i}" for k in ("w", "Ft", "Tm", "Tr") for i in range(1, 5)]
                + ["ia1", "ib1", "ic1", "P_batt", "Nf", "Nr"])


@pytest.fixture(scope="module")
def avg():
    net = load_net(NETLISTS / "ev4wd_paper.net")
    return simulate(net, options=run_options(net, backend="numba"))


@pytest.fixture(scope="module")
def reference(avg):
    t = avg["time"]
    return reference_simulate(t_end=REF_STOP, t_eval=t[t <= REF_STOP + 1e-9])


def _window(res, t0, t1):
    t = res["time"]
    return (t >= t0 - 1e-9) & (t <= t1 + 1e-9)


def test_result_has_the_spec_columns(avg):
    assert set(SPEC_COLUMNS) <= set(avg.names)
    assert avg["time"][-1] == pytest.approx(35.0)
    assert avg.meta["step"] == pytest.approx(1e-4)


@pytest.mark.parametrize("column,tol", [("vx", 0.005), ("w1", 0.005), ("w2", 0.005), ("w3", 0.005),
                                        ("w4", 0.005), ("vy", 0.02), ("r", 0.02)])
def test_agrees_with_the_independent_reference(avg, reference, column, tol):
    n = len(reference["time"])
    ours = avg[column][:n]
    peak = np.max(np.abs(reference[column]))
    err = np.max(np.abs(ours - reference[column]))
    assert err <= tol * peak, f"{column}: {err:.4g} > {tol:.1%} of peak {peak:.4g}"


@pytest.mark.parametrize("column", ["X", "Y"])
def test_path_agrees_with_the_reference(avg, reference, column):
    n = len(reference["time"])
    err = np.max(np.abs(avg[column][:n] - reference[column]))
    assert err <= 0.5, f"{column}: {err:.3f} m"


def test_vx_rises_and_levels_off_before_7s(avg):
    t, vx = avg["time"], avg["vx"]
    assert np.all(np.diff(vx[t <= 7.0]) > -1e-9), "vx rises monotonically until 7 s"
    k7 = np.argmin(np.abs(t - 7.0))
    accel = (vx[k7 + 1] - vx[k7 - 1]) / (t[k7 + 1] - t[k7 - 1])
    assert accel < 0.5, "levelled off: acceleration below 0.5 m/s² at 7 s"
    assert vx[np.argmin(np.abs(t - 1.0))] == pytest.approx(6.1, abs=0.2)
    assert vx[k7] == pytest.approx(13.0, abs=0.2)
    assert vx[np.argmin(np.abs(t - 8.0))] == pytest.approx(13.3, abs=0.2)
    assert vx[-1] == pytest.approx(13.05, abs=0.2)
    assert vx[-1] < vx[np.argmin(np.abs(t - 8.0))], "slightly lower through the turn"


def test_turn_right_wheels_faster_yaw_rate_and_circle(avg):
    m = _window(avg, 20.0, 35.0)
    w1, w2, w3, w4 = (avg[f"w{i}"][m] for i in range(1, 5))
    assert np.all(np.minimum(w1, w2) > np.maximum(w3, w4)), "outer (right) wheels faster"
    split = (w1 + w2).mean() / (w3 + w4).mean() - 1
    assert split == pytest.approx(0.04, abs=0.01)
    assert avg["r"][m].mean() == pytest.approx(0.37, abs=0.02)
    xc, yc, radius = fit_circle(avg["X"][m], avg["Y"][m])
    assert radius == pytest.approx(35.0, abs=1.5)
    resid = np.hypot(avg["X"][m] - xc, avg["Y"][m] - yc) - radius
    assert np.max(np.abs(resid)) < 0.5, "the path is a circle"


def test_straight_run_is_symmetric(avg):
    m = _window(avg, 0.0, 7.0)
    assert np.max(np.abs(avg["w1"][m] - avg["w3"][m])) < 1e-6
    assert np.max(np.abs(avg["Y"][m])) < 1e-6


HYST_STOP = 35.0 if FULL else 2.0


@pytest.fixture(scope="module")
def hysteresis_vs_avg(avg):
    """Both levels over the first HYST_STOP seconds (the switching run takes 5 µs steps).

    The first 2 s hold the largest difference between the levels: the averaged controller loses
    torque as the electrical frequency grows (spec table: -6 % at 15 rad/s), until both saturate
    on the bus voltage near 20 rad/s and converge again.
    """
    net = load_net(NETLISTS / "ev4wd_paper_hysteresis.net")
    hyst = simulate(net, options=run_options(net, stop=HYST_STOP, backend="numba"))
    return avg, hyst


@pytest.mark.parametrize("column,tol", [("vx", 0.03), ("w1", 0.03), ("w2", 0.03), ("w3", 0.03),
                                        ("w4", 0.03)])
def test_hysteresis_level_agrees_with_avg(hysteresis_vs_avg, column, tol):
    """Spec, the two levels against each other: within 3 % of the peak of the whole run."""
    a, h = hysteresis_vs_avg
    n = len(h["time"])
    assert np.allclose(a["time"][:n], h["time"])
    peak = np.max(np.abs(a[column]))  # over the whole 35 s run
    err = np.max(np.abs(a[column][:n] - h[column]))
    assert err <= tol * peak, f"{column}: {err:.4g} > {tol:.0%} of peak {peak:.4g}"


def test_hysteresis_tracks_tighter_near_start(hysteresis_vs_avg):
    """The band tracks the reference more tightly than the P controller: more torque early on."""
    a, h = hysteresis_vs_avg
    k = np.argmin(np.abs(h["time"] - 0.5))
    assert h["vx"][k] > a["vx"][k]
    assert h["Tm1"][(h["time"] > 0.1) & (h["time"] < 0.5)].mean() == pytest.approx(797, abs=8)
