"""Ordinary connections (issue 14) against ngspice: parallel capacitors, series inductors, a
capacitor straight across a voltage source.

Each circuit is written twice under ``tests/validation/circuits/``: as an eleves-cir ``.cir``
(library components only) and as an ngspice deck ``.sp`` (run by ``tests/validation/ngspice.py``:
trapezoidal, maximum step 1/20 of ours, reltol 1e-6, UIC from the same zero state). Each column
is compared at our samples. The error is max |ours - ngspice| over the peak of ngspice's column.

Each deck is first checked on its own against the exact solution of its linear circuit: the
matrix exponential over each interval of constant input, or the phasor plus the decaying
homogeneous part for a sine. The decks agree with it within 1.3e-5 (measured). What the
comparison measures is therefore ours: the step-halving tests show it is the trapezoidal rule's
second-order error (the error ratio is 4).

- (a) ``dclink_esr``: a DC link of 470 uF / 50 mohm, 10 uF / 5 mohm and 1 uF / 0.5 ohm in
  parallel, a 20 A, 20 kHz chopped current (a current source and two complementary switches
  driven by ``pwm``), and a 2 ohm bleed resistor. The step is 25 ns, fine enough for the bank's
  0.39 and 0.69 us modes. No reduction is needed.
  The brief suggested a 1 uF / 1 mohm ceramic. Beside the film it shares current in 5.5 ns, far
  below any practical fixed step. Within the first microseconds after each edge, its current
  then errs by 6e-2 of its peak at 25 ns (5.7e-1 at 0.1 us) with the default backward-Euler
  damping steps. With damp_steps=0 the undamped stiff mode rings: 0.35 of its peak at 25 ns,
  9.3 times its peak at 0.1 us. More than 5 us after an edge it agrees within 1e-5 either way.
  So the third branch here is a 0.5 ohm damping branch, which the step resolves.
  Switching instants fall on the grid, and our sample there holds the value just after the
  switch. ngspice's current edge is a 1 ns ramp centred on the instant, so those 1-in-250 samples
  are compared with the exact solution's right limit instead of with ngspice.
- (b) ``dclink_ideal``: the same bank with the film and the ceramic without ESR, truly in
  parallel. The index reduction differentiates the two capacitor relations and keeps 2 states.
- (c) ``lcl_series``: a 100 V, 500 Hz sine into L1 = 1 mH, then L1b = 0.5 mH directly in series,
  then 10 uF + 2 ohm to ground, then L2 = 0.5 mH and a 10 ohm load, at a 5 us step. The
  reduction differentiates the junction between L1 and L1b and keeps 3 states.
- (d) ``cap_across_sine``: 10 uF straight across a 10 V, 1 kHz sine, beside 100 ohm. The
  reduction makes the capacitor's voltage algebraic, 0 states. Its current C·dv/dt is compared
  with the analytic value, t = 0 included, and with ngspice.

Measured (numpy backend; numba gives the same numbers within 3e-13 of the peak):

| case | column: against ngspice (tolerance) |
| --- | --- |
| (a) damp_steps=0 | vbus 1.1e-5 (5e-5), ic1 6.4e-5 (2e-4), ic2 1.0e-4 (3e-4), ic3 3.7e-4 (1e-3) |
| (a) default | vbus 2.9e-4 (5e-4), ic1 1.7e-3 (3e-3), ic2 2.6e-3 (4e-3), ic3 7.7e-3 (1e-2) |
| (b) damp_steps=0 | vbus 1.2e-5, ic1 7.0e-5, ic2 8.2e-5, ic3 8.2e-5 (as (a)) |
| (b) default | vbus 3.2e-4, ic1 1.8e-3, ic2 2.1e-3, ic3 2.1e-3 (as (a)) |
| (c) | i1 = i1b 3.2e-5, vc 4.2e-5, vb 3.9e-5, i2 4.4e-5 (1e-4 each) |
| (d) | ic 2.4e-6, iv 2.3e-6 (1e-5): ngspice's own error; against the analytic 0 and 2e-16 (1e-9) |

The default damp_steps=2 takes two backward-Euler steps after each firing, 20 per ms here. They
make the error 20 times larger, still of second order. At the switching instants the error is
3e-7, which is the leak of the open 1 Mohm switches that the exact solution leaves out (4e-11
with Roff = 1e12). A 1 % change of one component of our netlist takes its most affected column
9 to 1000 times past its tolerance (test_comparison_can_fail).
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sl

from eleves_cir.compiler.passes import compile_file
from eleves_cir.stepping.solver import param_values, run_options, simulate

from . import ngspice

CIRCUITS = Path(__file__).parent / "circuits"

# our column -> ngspice vector, per circuit
VECTORS = {
    "dclink_esr": {"vbus": "v(bus)", "ic1": "i(VS1)", "ic2": "i(VS2)", "ic3": "i(VS3)"},
    "dclink_ideal": {"vbus": "v(bus)", "ic1": "i(VS1)", "ic2": "i(VS2)", "ic3": "i(VS3)"},
    "lcl_series": {"i1": "i(L1)", "i1b": "i(L1B)", "vc": "v(d)", "vb": "v(b)", "i2": "i(L2)"},
    "cap_across_sine": {"ic": "i(VS)", "iv": "i(V1)", "vc": "v(in)"},
}


@functools.cache
def _net(name: str):
    return compile_file(CIRCUITS / f"{name}.cir").net


def ours(name: str, backend: str = "numpy", **kw):
    """Our run of ``circuits/<name>.cir`` at its own ``.tran`` unless ``kw`` overrides it."""
    net = _net(name)
    res = simulate(net, options=run_options(net, backend=backend, **kw))
    assert res.meta.get("complete", True), res.meta
    return res


@functools.cache
def _spice(name: str) -> ngspice.Waves:
    a = _net(name).analysis_dict
    return ngspice.run((CIRCUITS / f"{name}.sp").read_text(encoding="utf-8"), VECTORS[name],
                       step=a["step"], stop=a["stop"])


def spice(name: str) -> ngspice.Waves:
    ngspice.require()
    return _spice(name)


def errors(res, ref, mask=None) -> dict[str, float]:
    """Per column, max |ours - ref| over the peak of ref, at the samples in ``mask``.

    ``ref`` is a Waves (interpolated at our times) or a dict of arrays at our samples.
    """
    t = res["time"]
    if mask is None:
        mask = np.ones(t.shape, dtype=bool)
    out = {}
    for col in (ref.columns if isinstance(ref, ngspice.Waves) else ref):
        r = ref.at(col, t[mask]) if isinstance(ref, ngspice.Waves) else ref[col][mask]
        out[col] = ngspice.peak_error(res[col][mask], r)
    return out


def within(err: dict[str, float], tol: dict[str, float]) -> bool:
    return all(err[c] <= tol[c] for c in tol)


def fmt(err: dict[str, float]) -> str:
    return ", ".join(f"{c} {e:.3g}" for c, e in err.items())


# ---------------------------------------------------------------------------------------------
# exact solutions of the linear circuits (the decks' check, and the switching instants)


def pwc_response(A, B, Cy, Dy, u, h):
    """Outputs y_k = Cy·x_k + Dy·u_k of x' = A·x + B·u from x_0 = 0 at t_k = k·h, the input
    held at u_k over [t_k, t_k+1) (exact: the matrix exponential of the augmented system)."""
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A
    M[:n, n] = B
    E = sl.expm(M * h)
    phi, gam = E[:n, :n], E[:n, n]
    x = np.zeros(n)
    ys = np.empty((len(u), Cy.shape[0]))
    for k, uk in enumerate(u):
        ys[k] = Cy @ x + Dy * uk
        x = phi @ x + gam * uk
    return ys


def chopped(name: str, t: np.ndarray) -> np.ndarray:
    """The chopped current at our samples t = k·h, right-continuous (I from k/fs for D/fs, else
    0), and which samples are switching instants."""
    p = param_values(_net(name))
    h = t[1] - t[0]
    per, on = round(1 / (p["fs"] * h)), round(p["D"] / (p["fs"] * h))
    k = np.rint(t / h).astype(int) % per
    return np.where(k < on, p["I"], 0.0), (k == 0) | (k == on)


def dclink_esr_exact(t):
    R = np.array([50e-3, 5e-3, 0.5])
    C = np.array([470e-6, 10e-6, 1e-6])
    g, gb = 1 / R, 1 / 2.0
    gs = g.sum() + gb
    # v_bus = (u + g·v)/gs, C_k v_k' = g_k (v_bus - v_k)
    A = (g / C)[:, None] * (g[None, :] / gs - np.eye(3))
    B = (g / C) / gs
    Cy = np.vstack([g / gs, C[:, None] * A])
    Dy = np.concatenate([[1 / gs], C * B])
    u, _ = chopped("dclink_esr", t)
    y = pwc_response(A, B, Cy, Dy, u, t[1] - t[0])
    return dict(zip(("vbus", "ic1", "ic2", "ic3"), y.T))


def dclink_ideal_exact(t):
    R1, C1, C2, C3, gb = 50e-3, 470e-6, 10e-6, 1e-6, 1 / 2.0
    g1, cp = 1 / R1, C2 + C3
    # x = (v1, v_bus): C1 v1' = g1 (vb - v1), (C2 + C3) vb' = u - gb vb - g1 (vb - v1)
    A = np.array([[-g1 / C1, g1 / C1], [g1 / cp, -(g1 + gb) / cp]])
    B = np.array([0.0, 1 / cp])
    Cy = np.vstack([[0, 1], C1 * A[0], C2 * A[1], C3 * A[1]])
    Dy = np.array([0, 0, C2 * B[1], C3 * B[1]])
    u, _ = chopped("dclink_ideal", t)
    y = pwc_response(A, B, Cy, Dy, u, t[1] - t[0])
    return dict(zip(("vbus", "ic1", "ic2", "ic3"), y.T))


def lcl_exact(t):
    VA, w = 100.0, 2 * math.pi * 500
    L, Rd, C, L2, RL = 1.5e-3, 2.0, 10e-6, 0.5e-3, 10.0
    # x = (i1, vC, i2), v_b = vC + Rd (i1 - i2)
    A = np.array([[-Rd / L, -1 / L, Rd / L],
                  [1 / C, 0, -1 / C],
                  [Rd / L2, 1 / L2, -(Rd + RL) / L2]])
    B = np.array([VA / L, 0, 0])
    X = np.linalg.solve(1j * w * np.eye(3) - A, B)  # particular: Im(X e^{jwt}) for sin(wt)
    lam, V = np.linalg.eig(A)
    c = np.linalg.solve(V, -X.imag)  # homogeneous part from x(0) = 0
    xp = (X[:, None] * np.exp(1j * w * t)[None, :]).imag
    xh = (V @ (c[:, None] * np.exp(lam[:, None] * t[None, :]))).real
    x = xp + xh
    vb = x[1] + Rd * (x[0] - x[2])
    return {"i1": x[0], "i1b": x[0], "vc": x[1], "vb": vb, "i2": x[2]}


def cap_exact(t):
    VA, w, C, R = 10.0, 2 * math.pi * 1e3, 10e-6, 100.0
    v = VA * np.sin(w * t)
    ic = C * VA * w * np.cos(w * t)
    return {"ic": ic, "iv": -(ic + v / R), "vc": v}


EXACT = {"dclink_esr": dclink_esr_exact, "dclink_ideal": dclink_ideal_exact,
         "lcl_series": lcl_exact, "cap_across_sine": cap_exact}


def sample_times(name: str) -> np.ndarray:
    a = _net(name).analysis_dict
    h = a.get("interval", a["step"])
    return np.arange(round(a["stop"] / h) + 1) * h


# ---------------------------------------------------------------------------------------------
# the decks alone


@pytest.mark.parametrize("name", sorted(VECTORS))
def test_ngspice_deck_is_exact(name):
    """Each ngspice deck against its circuit's exact solution, within 1e-4 of each column's peak
    (measured at most 1.3e-5, on the DC link's currents: the 1 ns ramps of its edges). Samples at
    the switching instants are left out (a jump there); so is t = 0 (ngspice 39 stores no t = 0
    point under UIC)."""
    w = spice(name)
    t = sample_times(name)
    ex = EXACT[name](t)
    keep = w.covers(t)
    if name.startswith("dclink"):
        keep &= ~chopped(name, t)[1]
    err = {c: ngspice.peak_error(w.at(c, t[keep]), ex[c][keep]) for c in VECTORS[name]}
    assert all(e <= 1e-4 for e in err.values()), f"{name}: ngspice against exact: {fmt(err)}"


def test_require_skips_with_a_visible_reason(monkeypatch):
    """Without ngspice on PATH the comparisons are skipped, saying how to install it."""
    monkeypatch.setattr(ngspice.shutil, "which", lambda _name: None)
    with pytest.raises(pytest.skip.Exception, match="ngspice not on PATH: apt-get install -y ngspice"):
        ngspice.require()


def test_a_bad_deck_raises():
    """ngspice exits 0 on a loop of two voltage sources, warning of a singular matrix: the
    harness raises instead of returning its numbers."""
    ngspice.require()
    with pytest.raises(ngspice.NgspiceError, match="singular matrix"):
        ngspice.run("V1 a 0 DC 1\nV2 a 0 DC 2", {"v": "v(a)"}, step=1e-6, stop=1e-5)


# ---------------------------------------------------------------------------------------------
# (a), (b) the DC link: three capacitors behind their ESRs (no reduction needed), then the film
# and the ceramic without ESR (truly parallel: the index reduction)

TOL_TRAP = {"vbus": 5e-5, "ic1": 2e-4, "ic2": 3e-4, "ic3": 1e-3}  # damp_steps=0, step 25 ns
TOL_DAMPED = {"vbus": 5e-4, "ic1": 3e-3, "ic2": 4e-3, "ic3": 1e-2}  # default damp_steps=2
DCLINKS = ["dclink_esr", "dclink_ideal"]


def dclink_errors(name, res):
    """Errors against ngspice off the switching instants, against the exact solution on them."""
    t = res["time"]
    edge = chopped(name, t)[1]
    on = errors(res, EXACT[name](t), edge)
    w = spice(name)
    off = errors(res, w, w.covers(t) & ~edge)
    return off, on


@pytest.mark.parametrize("name", DCLINKS)
def test_dclink_against_ngspice(name):
    """Pure trapezoidal (damp_steps=0), numpy backend: each column within TOL_TRAP of its peak.
    Measured: (a) vbus 1.1e-5, ic1 6.4e-5, ic2 1.0e-4, ic3 3.7e-4; (b) vbus 1.2e-5, ic1 7.0e-5,
    ic2 8.2e-5, ic3 8.2e-5. At the switching instants our sample holds the value just after the
    switch, within 1e-6 of the exact one (measured 3e-7: the leak of the open 1 Mohm switches,
    which the exact solution leaves out)."""
    res = ours(name, damp_steps=0)
    off, on = dclink_errors(name, res)
    assert within(off, TOL_TRAP), f"{name} against ngspice: {fmt(off)}"
    assert all(e <= 1e-6 for e in on.values()), f"{name} at the switching instants: {fmt(on)}"


def test_dclink_ideal_parallel_currents_share_by_capacitance():
    """Truly parallel, the film and the ceramic carry currents in the ratio C2/C3 = 10 at every
    sample, within 1e-9 of the peak (measured 8e-14)."""
    res = ours("dclink_ideal", damp_steps=0)
    err = ngspice.peak_error(res["ic3"] * 10, res["ic2"])
    assert err <= 1e-9, f"ic2 against 10·ic3: {err:.3g}"


@pytest.mark.parametrize("name", DCLINKS)
def test_dclink_error_is_second_order(name):
    """Halving the step (50 ns -> 25 ns) divides the difference from ngspice by 4 ± 0.5 in
    every column (measured 4.00 in every column of both): it is our trapezoidal truncation error, not
    ngspice's."""
    w = spice(name)
    e = {}
    for h in (50e-9, 25e-9):
        res = ours(name, damp_steps=0, step=h)
        t = res["time"]
        e[h] = errors(res, w, w.covers(t) & ~chopped(name, t)[1])
    ratios = {c: e[50e-9][c] / e[25e-9][c] for c in e[25e-9]}
    assert all(3.5 <= r <= 4.5 for r in ratios.values()), f"{name}: {fmt(ratios)}"


@pytest.mark.parametrize("name", DCLINKS)
def test_dclink_default_options_numba(name):
    """The default numba backend with the default damp_steps=2: within TOL_DAMPED. Measured:
    (a) vbus 2.9e-4, ic1 1.7e-3, ic2 2.6e-3, ic3 7.7e-3; (b) vbus 3.2e-4, ic1 1.8e-3, ic2 2.1e-3,
    ic3 2.1e-3. The backward-Euler steps after each firing cost accuracy on the resolved
    0.4-0.7 us modes."""
    fast = ours(name, backend="numba")
    off, on = dclink_errors(name, fast)
    assert within(off, TOL_DAMPED), f"{name} against ngspice: {fmt(off)}"
    assert all(e <= 1e-6 for e in on.values()), f"{name} at the switching instants: {fmt(on)}"


# ---------------------------------------------------------------------------------------------
# (c) the LCL filter with two inductors in series

TOL_LCL = {"i1": 1e-4, "i1b": 1e-4, "vc": 1e-4, "vb": 1e-4, "i2": 1e-4}


def test_lcl_series_against_ngspice():
    """numpy backend at 5 us: each column within 1e-4 of its peak (measured i1 = i1b 3.2e-5,
    vc 4.2e-5, vb 3.9e-5, i2 4.4e-5), and the two series inductors carry one current (i1 = i1b
    within 1e-12 of the peak, measured 0)."""
    res = ours("lcl_series")
    same = ngspice.peak_error(res["i1b"], res["i1"])
    assert same <= 1e-12, f"i1b against i1: {same:.3g}"
    t = res["time"]
    w = spice("lcl_series")
    err = errors(res, w, w.covers(t))
    assert within(err, TOL_LCL), f"against ngspice: {fmt(err)}"


def test_lcl_series_error_is_second_order():
    """Halving the step (10 us -> 5 us) divides the difference from ngspice by 4 ± 0.5 in
    every column (measured 4.00-4.01)."""
    w = spice("lcl_series")
    e = {}
    for h in (10e-6, 5e-6):
        res = ours("lcl_series", step=h, interval=h)
        e[h] = errors(res, w, w.covers(res["time"]))
    ratios = {c: e[10e-6][c] / e[5e-6][c] for c in e[5e-6]}
    assert all(3.5 <= r <= 4.5 for r in ratios.values()), fmt(ratios)


# ---------------------------------------------------------------------------------------------
# (d) a capacitor straight across a sine source


def test_cap_across_sine_current_is_c_dv_dt():
    """The capacitor's current against C·VA·2·pi·f·cos(2·pi·f·t) at every sample, t = 0
    included (consistent initialisation), within 1e-9 of the peak (measured 0, and 2e-16 on the
    source's current). The reduction differentiates the source's expression, so the current is
    exact at any step: 10 us gives the same. A trapezoidal differentiation would err by
    (w·h)²/12 = 8.2e-5 at 5 us. The capacitor's voltage is the source's. Against ngspice, within
    1e-5 (measured 2.4e-6: ngspice's own error, see test_ngspice_deck_is_exact)."""
    for h in (5e-6, 10e-6):
        res = ours("cap_across_sine", step=h, interval=h)
        t = res["time"]
        err = errors(res, cap_exact(t))
        assert all(e <= 1e-9 for e in err.values()), f"step {h:g}: against the analytic: {fmt(err)}"
    res = ours("cap_across_sine")
    t = res["time"]
    w = spice("cap_across_sine")
    err = errors(res, w, w.covers(t))
    assert err["ic"] <= 1e-5 and err["iv"] <= 1e-5, f"against ngspice: {fmt(err)}"


# ---------------------------------------------------------------------------------------------
# every case: the default backend, and a comparison that can fail


@pytest.mark.parametrize("backend", ["numba", "auto"])
@pytest.mark.parametrize("name", sorted(VECTORS))
def test_numba_matches_numpy(name, backend):
    """The kernel (numba) and the command's default (auto: the native loop for the nets without
    events) give numpy's numbers within 1e-9 of each column's peak (measured at most 2.5e-13)."""
    fast, ref = ours(name, backend=backend), ours(name, backend="numpy")
    err = errors(fast, {c: ref[c] for c in VECTORS[name]})
    assert all(e <= 1e-9 for e in err.values()), f"{name}: {backend} against numpy: {fmt(err)}"


PERTURBED = {  # a 1 % change of one of our components, and the tolerance it must break
    "dclink_esr": ({"C2.C": 10.1e-6}, TOL_TRAP, {"damp_steps": 0}),
    "dclink_ideal": ({"C3.C": 1.01e-6}, TOL_TRAP, {"damp_steps": 0}),
    "lcl_series": ({"L1B.L": 0.505e-3}, TOL_LCL, {}),
    "cap_across_sine": ({"C1.C": 10.1e-6}, {"ic": 1e-5, "iv": 1e-5}, {}),
}


@pytest.mark.parametrize("name", sorted(PERTURBED))
def test_comparison_can_fail(name):
    """A 1 % change of one component of our netlist (not of the deck) leaves the tolerance.
    Measured: C2 in (a) vbus 6.7e-4, ic1 3.1e-3, ic2 4.3e-3, ic3 5.2e-3; C3 in (b) ic3 9.2e-3;
    L1b in (c) 1.5e-3 in every column; C1 in (d) ic 1.0e-2."""
    overrides, tol, kw = PERTURBED[name]
    net = _net(name)
    res = simulate(net, overrides, run_options(net, backend="numpy", **kw))
    t = res["time"]
    w = spice(name)
    mask = w.covers(t)
    if name in DCLINKS:
        mask &= ~chopped(name, t)[1]
    err = errors(res, w, mask)
    assert not within(err, tol), f"{name}: {overrides} went unseen: {fmt(err)}"
