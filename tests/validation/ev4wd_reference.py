"""Independent reference implementation of the four-motorized-wheel EV scenario.

This module implements ``/work/shared/specs/ev4wd-paper.md`` (the ELEVES 2007
paper scenario, section 5) directly from the equations of that page, with
``scipy.integrate.solve_ivp`` and a numba-compiled right-hand side.  It uses no
netlist machinery and shares no code with the project's simulator, so it can
serve as the "independent high-accuracy solution" that the spec's
"What agreement means" section compares against.

Level implemented for the vehicle run: ``"avg"`` (averaged inverter, closure A9).

Equations (paper numbering) and closures used:

* eq. (8)  body dynamics vx', vy', r' (vehicle frame, r counter-clockwise positive);
* eq. (2)  position X', Y', psi' = r;
* eq. (9)  resistances Fres = Fa + Fc + Fr, Fa = 1/2 rho Cpx Af Vcg vx, Fc = 0 (A1),
  Fr = Crr Mv g tanh(vx / 0.1);
* eq. (10) wheel ground speeds ut1..ut4, wheel numbering A2 (1 front right,
  2 rear right, 3 front left, 4 rear left; only 1 and 3 steer);
* eq. (11) slip si = (Rw wi - uti) / max(|Rw wi|, |uti|, 0.5);
* eq. (12) Fti = (Mv g / 4) mu(si, alpha_i), alpha_f for wheels 1, 3 and alpha_r
  for wheels 2, 4 (eq. 7, small-angle form);
* eq. (13)-(15) PMSM phase currents, torque and (Jw + Jm) w' = Gm - Ft Rw,
  theta_e' = p w, rolling-resistance lever dz = 0 (A6);
* eq. (16) normal loads Nf, Nr with dVcg/dt taken as vx' (outputs only);
* A3 steering profile, A4 vx* = max(vx, 1), A5 Burckhardt combined-slip tyre,
  A7 self-synchronous current references, A8 isolated star point,
  A9 averaged inverter, A10 hysteresis inverter (mean-torque check only),
  A11 battery power, A12 zero initial state.

Public functions: :func:`simulate` and :func:`mean_torque_at_speed`.
Run as a script to print the comparison table against the spec's
"Figures to expect (avg)" and "How the two inverter levels differ" sections.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

# --------------------------------------------------------------------------
# Parameters (spec "Parameters", Tables 1 and 2; closures A1, A5, A7, A9, A10)
# --------------------------------------------------------------------------
LS = 10.4e-3  # H
RS = 0.15  # ohm
KE = 5.318  # V/(rad/s)
JM = 0.15  # kg m^2
NP = 16  # pole pairs

MV = 1562.0  # kg
JV = 2630.0  # kg m^2
LF = 1.104  # m
LR = 1.421  # m
LWB = LF + LR  # m
CF = 37407.0  # N/rad (front axle)
CR = 51918.0  # N/rad (rear axle)
HCG = 0.5  # m
DHT = 0.75  # m, half track
AF = 2.04  # m^2
RHO = 1.2  # kg/m^3
CPX = 0.25
CRR = 0.01
RW = 0.294  # m
JW = 1.284  # kg m^2

EB = 540.0  # V
IREF = 100.0  # A
KC = 20.0  # V/A (A9)
HBAND = 2.0  # A (A10)

G = 9.81  # m/s^2 (A1)
C1 = 1.2801  # Burckhardt dry asphalt (A5)
C2 = 23.99
C3 = 0.52

DELTA_MAX = 7.0 * math.pi / 180.0  # A3
T_STEER0 = 7.0
T_STEER1 = 8.0

TWO_PI_3 = 2.0 * math.pi / 3.0
JTOT = JW + JM

NSTATE = 6 + 4 * 5  # vx vy r X Y psi + 4 x (ia ib ic w theta_e)
NAUX = 19  # see _aux layout in _deriv


# --------------------------------------------------------------------------
# Model pieces
# --------------------------------------------------------------------------
@njit(cache=True)
def steering(t):
    """Steering angle delta(t) of closure A3 (rad)."""
    if t <= T_STEER0:
        return 0.0
    if t >= T_STEER1:
        return DELTA_MAX
    return DELTA_MAX * (t - T_STEER0) / (T_STEER1 - T_STEER0)


@njit(cache=True)
def mu_burckhardt(s, alpha):
    """Combined-slip Burckhardt friction coefficient mu(s, alpha) (closure A5).

    sS = sin|alpha|, sR = sqrt(s^2 + sS^2), muR = c1 (1 - exp(-c2 sR)) - c3 sR,
    mu = muR s / sR (its sR -> 0 limit (c1 c2 - c3) s below 1e-9).
    """
    ss = math.sin(abs(alpha))
    sr = math.sqrt(s * s + ss * ss)
    if sr < 1e-9:
        return (C1 * C2 - C3) * s
    mur = C1 * (1.0 - math.exp(-C2 * sr)) - C3 * sr
    return mur * s / sr


@njit(cache=True)
def _clamp(x, lo, hi):
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@njit(cache=True)
def _deriv(t, y, dy, aux):
    """Right-hand side of the whole "avg" model; fills dy and aux.

    State y: [vx, vy, r, X, Y, psi] then, for motor m = 0..3 at 6 + 5 m,
    [ia, ib, ic, w, theta_e].
    aux: [delta, Ft1..Ft4, Tm1..Tm4, s1..s4, P_batt, vx', Nf, Nr, alpha_f, alpha_r].
    """
    vx = y[0]
    vy = y[1]
    r = y[2]
    psi = y[5]
    delta = steering(t)
    vxs = max(vx, 1.0)  # A4

    # eq. (7), small-angle form used by eq. (8)
    alpha_f = (vy + LF * r) / vxs - delta
    alpha_r = (vy - LR * r) / vxs

    # eq. (10), numbering A2
    cd = math.cos(delta)
    sd = math.sin(delta)
    ut0 = (vx + DHT * r) * cd + (vy + LF * r) * sd  # 1 front right
    ut1 = vx + DHT * r  # 2 rear right
    ut2 = (vx - DHT * r) * cd + (vy + LF * r) * sd  # 3 front left
    ut3 = vx - DHT * r  # 4 rear left

    ftsum = 0.0
    pbatt = 0.0
    ft_right_minus_left = 0.0
    for m in range(4):
        b = 6 + 5 * m
        ia = y[b]
        ib = y[b + 1]
        ic = y[b + 2]
        w = y[b + 3]
        th = y[b + 4]
        if m == 0:
            ut = ut0
            al = alpha_f
        elif m == 1:
            ut = ut1
            al = alpha_r
        elif m == 2:
            ut = ut2
            al = alpha_f
        else:
            ut = ut3
            al = alpha_r

        # eq. (11)
        vw = RW * w
        den = max(abs(vw), abs(ut), 0.5)
        s = (vw - ut) / den
        # eq. (12), flat road
        ft = 0.25 * MV * G * mu_burckhardt(s, al)

        sa = math.sin(th)
        sb = math.sin(th - TWO_PI_3)
        sc = math.sin(th - 2.0 * TWO_PI_3)
        # A7 references, A9 averaged legs, A8 isolated star point
        ua = _clamp(KC * (-IREF * sa - ia), -0.5 * EB, 0.5 * EB)
        ub = _clamp(KC * (-IREF * sb - ib), -0.5 * EB, 0.5 * EB)
        uc = _clamp(KC * (-IREF * sc - ic), -0.5 * EB, 0.5 * EB)
        un = (ua + ub + uc) / 3.0
        kw = KE * w
        # eq. (13)
        dy[b] = (ua - un - RS * ia + kw * sa) / LS
        dy[b + 1] = (ub - un - RS * ib + kw * sb) / LS
        dy[b + 2] = (uc - un - RS * ic + kw * sc) / LS
        # eq. (14)
        tm = -KE * (ia * sa + ib * sb + ic * sc)
        # eq. (15), A6: Gr = Ft Rw
        dy[b + 3] = (tm - ft * RW) / JTOT
        dy[b + 4] = NP * w

        ftsum += ft
        if m < 2:
            ft_right_minus_left += ft
        else:
            ft_right_minus_left -= ft
        pbatt += ua * ia + ub * ib + uc * ic  # A11
        aux[1 + m] = ft
        aux[5 + m] = tm
        aux[9 + m] = s

    # eq. (9), flat road (Fc = 0)
    vcg = math.sqrt(vx * vx + vy * vy)
    fres = 0.5 * RHO * CPX * AF * vcg * vx + CRR * MV * G * math.tanh(vx / 0.1)

    # eq. (8)
    dvx = vy * r + (ftsum - fres) / MV + (CF * delta / MV) * alpha_f
    dvy = (
        -(CR + CF) / (MV * vxs) * vy
        + ((CR * LR - CF * LF) / (MV * vxs) - vx) * r
        + (CF / MV) * delta
    )
    dr = (
        (CR * LR - CF * LF) / (JV * vxs) * vy
        - (CR * LR * LR + CF * LF * LF) / (JV * vxs) * r
        + (CF * LF / JV) * delta
        + (DHT / JV) * ft_right_minus_left
    )
    dy[0] = dvx
    dy[1] = dvy
    dy[2] = dr
    # eq. (2)
    cp = math.cos(psi)
    sp = math.sin(psi)
    dy[3] = vx * cp - vy * sp
    dy[4] = vx * sp + vy * cp
    dy[5] = r

    aux[0] = delta
    aux[13] = pbatt
    aux[14] = dvx
    # eq. (16), alpha_p = 0, dVcg/dt taken as vx'
    aux[15] = 0.5 * MV * (G * LR / LWB - HCG * dvx / LWB)
    aux[16] = 0.5 * MV * (G * LF / LWB + HCG * dvx / LWB)
    aux[17] = alpha_f
    aux[18] = alpha_r


@njit(cache=True)
def _rhs(t, y):
    dy = np.empty(NSTATE)
    aux = np.empty(NAUX)
    _deriv(t, y, dy, aux)
    return dy


@njit(cache=True)
def _aux_series(ts, ys):
    """Evaluate the auxiliary outputs at each column of ys (shape NSTATE x n)."""
    n = ts.shape[0]
    out = np.empty((NAUX, n))
    dy = np.empty(NSTATE)
    aux = np.empty(NAUX)
    y = np.empty(NSTATE)
    for k in range(n):
        for j in range(NSTATE):
            y[j] = ys[j, k]
        _deriv(ts[k], y, dy, aux)
        for j in range(NAUX):
            out[j, k] = aux[j]
    return out


def _fun(t, y):
    return _rhs(t, y)


# --------------------------------------------------------------------------
# Full vehicle run, level "avg"
# --------------------------------------------------------------------------
def simulate(t_end=35.0, t_eval=None, rtol=1e-8, atol=1e-8, method="LSODA",
             max_step=2e-4):
    """Simulate the spec's 0..t_end run at level "avg" (closure A9).

    Integrates eq. (2), (8), (13)-(15) with solve_ivp from the zero state (A12).
    The run is split at the steering kinks of closure A3 (t = 7 s and 8 s) so
    the integrator never steps across a derivative discontinuity of delta(t);
    ``max_step`` keeps the step well below the electrical period (p w reaches
    about 720 rad/s, i.e. a period of about 8.7 ms).

    Returns a dict of numpy arrays with the spec's output columns: time, vx, vy,
    r, X, Y, psi, delta, w1..w4, Ft1..Ft4, Tm1..Tm4, Tr1..Tr4 (= Ft Rw), ia1,
    ib1, ic1, P_batt (A11), Nf, Nr (eq. 16); plus the extras s1..s4 (slips,
    eq. 11), alpha_f, alpha_r (eq. 7), ax (= vx'), theta1..theta4 and nfev
    (total RHS evaluations, 0-d array).
    """
    if t_eval is None:
        n = round(t_end / 1e-3)
        t_eval = np.linspace(0.0, t_end, n + 1)
    t_eval = np.asarray(t_eval, dtype=float)

    bounds = [0.0] + [b for b in (T_STEER0, T_STEER1) if b < t_end] + [t_end]
    y0 = np.zeros(NSTATE)
    ts_parts = []
    ys_parts = []
    nfev = 0
    for k in range(len(bounds) - 1):
        a, b = bounds[k], bounds[k + 1]
        if k == len(bounds) - 2:
            te = t_eval[(t_eval >= a) & (t_eval <= b)]
        else:
            te = t_eval[(t_eval >= a) & (t_eval < b)]
        # always evaluate at b, to carry the state into the next segment
        te_run = te if (te.size and te[-1] == b) else np.append(te, b)
        sol = solve_ivp(_fun, (a, b), y0, method=method, t_eval=te_run,
                        rtol=rtol, atol=atol, max_step=max_step)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed on [{a}, {b}]: {sol.message}")
        nfev += sol.nfev
        y0 = sol.y[:, -1].copy()
        ts_parts.append(sol.t[: te.size])
        ys_parts.append(sol.y[:, : te.size])
    ts = np.concatenate(ts_parts)
    ys = np.concatenate(ys_parts, axis=1)
    aux = _aux_series(ts, np.ascontiguousarray(ys))

    out = {"time": ts, "vx": ys[0], "vy": ys[1], "r": ys[2], "X": ys[3],
           "Y": ys[4], "psi": ys[5], "delta": aux[0]}
    for m in range(4):
        b = 6 + 5 * m
        out[f"w{m + 1}"] = ys[b + 3]
        out[f"theta{m + 1}"] = ys[b + 4]
        out[f"Ft{m + 1}"] = aux[1 + m]
        out[f"Tm{m + 1}"] = aux[5 + m]
        out[f"Tr{m + 1}"] = aux[1 + m] * RW
        out[f"s{m + 1}"] = aux[9 + m]
    out["ia1"] = ys[6]
    out["ib1"] = ys[7]
    out["ic1"] = ys[8]
    out["P_batt"] = aux[13]
    out["Nf"] = aux[15]
    out["Nr"] = aux[16]
    out["ax"] = aux[14]
    out["alpha_f"] = aux[17]
    out["alpha_r"] = aux[18]
    out["nfev"] = np.array(nfev)
    return out


# --------------------------------------------------------------------------
# One motor held at constant speed: mean torque of the two inverter levels
# --------------------------------------------------------------------------
@njit(cache=True)
def _motor_const_speed_rhs_avg(t, y, w):
    """eq. (13)-(14) with A7, A8, A9 at constant w; y = [ia, ib, ic, int Gm dt]."""
    th = NP * w * t
    sa = math.sin(th)
    sb = math.sin(th - TWO_PI_3)
    sc = math.sin(th - 2.0 * TWO_PI_3)
    ua = _clamp(KC * (-IREF * sa - y[0]), -0.5 * EB, 0.5 * EB)
    ub = _clamp(KC * (-IREF * sb - y[1]), -0.5 * EB, 0.5 * EB)
    uc = _clamp(KC * (-IREF * sc - y[2]), -0.5 * EB, 0.5 * EB)
    un = (ua + ub + uc) / 3.0
    kw = KE * w
    dy = np.empty(4)
    dy[0] = (ua - un - RS * y[0] + kw * sa) / LS
    dy[1] = (ub - un - RS * y[1] + kw * sb) / LS
    dy[2] = (uc - un - RS * y[2] + kw * sc) / LS
    dy[3] = -KE * (y[0] * sa + y[1] * sb + y[2] * sc)
    return dy


@njit(cache=True)
def _hyst_f(t, ia, ib, ic, ua, ub, uc, w, out):
    """eq. (13)-(14) with fixed leg voltages (A8); out = [ia', ib', ic', Gm]."""
    th = NP * w * t
    sa = math.sin(th)
    sb = math.sin(th - TWO_PI_3)
    sc = math.sin(th - 2.0 * TWO_PI_3)
    un = (ua + ub + uc) / 3.0
    kw = KE * w
    out[0] = (ua - un - RS * ia + kw * sa) / LS
    out[1] = (ub - un - RS * ib + kw * sb) / LS
    out[2] = (uc - un - RS * ic + kw * sc) / LS
    out[3] = -KE * (ia * sa + ib * sb + ic * sc)


@njit(cache=True)
def _hysteresis_run(w, h, n0, n1):
    """Closure A10 at constant speed w, fixed step h, classical RK4 per step.

    Every leg starts at -Eb/2; the leg voltages are held during a step; after
    each step a leg switches to +Eb/2 where Ik < Ik* - 2 A and to -Eb/2 where
    Ik > Ik* + 2 A, the new state applying from the next step.
    Returns int_{n0 h}^{n1 h} Gm dt (RK4 quadrature).
    """
    i = np.zeros(3)
    u = np.full(3, -0.5 * EB)
    k1 = np.empty(4)
    k2 = np.empty(4)
    k3 = np.empty(4)
    k4 = np.empty(4)
    q = 0.0
    q0 = 0.0
    for n in range(n1):
        if n == n0:
            q0 = q
        t = n * h
        _hyst_f(t, i[0], i[1], i[2], u[0], u[1], u[2], w, k1)
        _hyst_f(t + 0.5 * h, i[0] + 0.5 * h * k1[0], i[1] + 0.5 * h * k1[1],
                i[2] + 0.5 * h * k1[2], u[0], u[1], u[2], w, k2)
        _hyst_f(t + 0.5 * h, i[0] + 0.5 * h * k2[0], i[1] + 0.5 * h * k2[1],
                i[2] + 0.5 * h * k2[2], u[0], u[1], u[2], w, k3)
        _hyst_f(t + h, i[0] + h * k3[0], i[1] + h * k3[1], i[2] + h * k3[2],
                u[0], u[1], u[2], w, k4)
        for j in range(3):
            i[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        q += h / 6.0 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
        th = NP * w * (n + 1) * h
        for j in range(3):
            iref = -IREF * math.sin(th - j * TWO_PI_3)
            if i[j] < iref - HBAND:
                u[j] = 0.5 * EB
            elif i[j] > iref + HBAND:
                u[j] = -0.5 * EB
    if n0 >= n1:
        q0 = q
    return q - q0


def _default_window(w):
    """Settling time 0.1 s (about 200 time constants Ls/(Rs+Kc)), then a whole
    number of electrical periods lasting at least 0.2 s."""
    t0 = 0.1
    we = NP * abs(w)
    if we == 0.0:
        return t0, t0 + 0.2
    period = 2.0 * math.pi / we
    n = max(1, math.ceil(0.2 / period))
    return t0, t0 + n * period


def mean_torque_at_speed(w, level="avg", t_span=None, h=5e-6):
    """Mean torque (N m) of one motor held at constant mechanical speed w (rad/s).

    The motor (eq. 13-14, references A7, isolated star A8) starts from zero
    current at theta_e = 0 with theta_e = p w t.  The torque is averaged over
    ``t_span = (t0, t1)``; by default t0 = 0.1 s (steady state reached) and
    t1 - t0 is a whole number of electrical periods.

    level "avg": averaged inverter (A9), solve_ivp (LSODA, rtol 1e-10).
    level "hysteresis": switching inverter with +-2 A hysteresis (A10), fixed
    step ``h`` (5e-6 s per the spec's "Run") with RK4 between switching
    decisions.  Compare with the spec's table "How the two inverter levels
    differ".
    """
    t0, t1 = _default_window(w) if t_span is None else t_span
    if level == "avg":
        we = NP * abs(w)
        ms = 2e-4 if we == 0.0 else min(2e-4, 2.0 * math.pi / we / 200.0)
        sol = solve_ivp(lambda t, y: _motor_const_speed_rhs_avg(t, y, w),
                        (0.0, t1), np.zeros(4), method="LSODA", t_eval=[t0, t1],
                        rtol=1e-10, atol=1e-10, max_step=ms)
        if not sol.success:
            raise RuntimeError(sol.message)
        return (sol.y[3, 1] - sol.y[3, 0]) / (t1 - t0)
    if level == "hysteresis":
        n0 = round(t0 / h)
        n1 = round(t1 / h)
        return _hysteresis_run(float(w), h, n0, n1) / ((n1 - n0) * h)
    raise ValueError(f"unknown level {level!r}")


# --------------------------------------------------------------------------
# Script: comparison table
# --------------------------------------------------------------------------
def fit_circle(x, y):
    """Algebraic (Kasa) least-squares circle fit; returns (xc, yc, radius)."""
    a = np.column_stack([x, y, np.ones_like(x)])
    b = -(x * x + y * y)
    (d, e, f), *_ = np.linalg.lstsq(a, b, rcond=None)
    xc, yc = -d / 2.0, -e / 2.0
    return xc, yc, math.sqrt(xc * xc + yc * yc - f)


def _at(res, name, t):
    return float(np.interp(t, res["time"], res[name]))


def _summary(res):
    tt = res["time"]
    turn = (tt >= 20.0) & (tt <= 35.0)
    rows = [(f"vx at {t:g} s (m/s)", _at(res, "vx", t), ref)
            for t, ref in ((1.0, "6.1"), (7.0, "13.0"), (8.0, "13.3"),
                           (35.0, "13.05"))]
    if turn.any():
        rows.append(("mean r 20-35 s (rad/s)", float(res["r"][turn].mean()),
                     "0.37"))
        for m in range(1, 5):
            rows.append((f"w{m} at 30 s (rad/s)", _at(res, f"w{m}", 30.0), ""))
        wr = _at(res, "w1", 30.0) + _at(res, "w2", 30.0)
        wl = _at(res, "w3", 30.0) + _at(res, "w4", 30.0)
        rows.append(("(w1+w2)/(w3+w4) - 1 at 30 s (%)", 100.0 * (wr / wl - 1.0),
                     "about 4"))
        _, _, rad = fit_circle(res["X"][turn], res["Y"][turn])
        rows.append(("path circle radius 20-35 s (m)", rad, "about 35"))
    rows.append(("vx' at 7 s (m/s^2)", _at(res, "ax", 7.0), "< 0.5"))
    return rows


def main():
    """Run the 35 s "avg" case and the mean-torque checks; print the tables."""
    # compile (or load the numba cache) outside the timing
    simulate(t_end=0.01)
    mean_torque_at_speed(1.0, "hysteresis", t_span=(0.0, 1e-3))

    t_start = time.perf_counter()
    res = simulate(35.0)
    wall = time.perf_counter() - t_start

    print("Level 'avg', 0-35 s, solve_ivp LSODA rtol=atol=1e-8, max_step 2e-4 s")
    print(f"{'quantity':36s} {'this code':>12s} {'spec':>10s}")
    for name, val, ref in _summary(res):
        print(f"{name:36s} {val:12.4f} {ref:>10s}")
    print(f"{'wall time 35 s run (s)':36s} {wall:12.2f}")
    print(f"{'RHS evaluations':36s} {int(res['nfev']):12d}")

    print()
    print("Mean torque of one motor at constant speed (N m)")
    spec = {"avg": (790.7, 787.3, 779.9, 765.5, 748.7),
            "hysteresis": (797.3, 796.7, 796.5, 796.5, 796.3)}
    speeds = (0.5, 2.0, 5.0, 10.0, 15.0)
    print(f"{'w (rad/s)':12s}" + "".join(f"{w:>16g}" for w in speeds))
    for level in ("avg", "hysteresis"):
        vals = [mean_torque_at_speed(w, level) for w in speeds]
        print(f"{level:12s}" + "".join(
            f"{v:9.1f} ({s:5.1f})" for v, s in zip(vals, spec[level])))
    print("(spec values in parentheses)")


if __name__ == "__main__":
    main()
