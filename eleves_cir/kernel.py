"""The compiled stepping kernel (``--backend numba``): the whole time loop in one numba function.

It implements exactly what :class:`eleves_cir.solver._Run` does in Python (the reference):

- trapezoidal steps, with backward Euler for ``damp_steps`` steps after a firing;
- Newton's method with a chord (modified Newton) strategy. The factorised Jacobian of a
  (marking, step kind) pair is kept and reused while Newton contracts fast. It is refreshed
  at the current point when convergence slows (contraction worse than 0.25 per iteration) or
  fails;
- the discrete part: guards after each step, firings in name order, and a consistent re-solve
  of the algebraic places with the states held.

Linear algebra is a dense LU with partial pivoting. The factors are then stored row-compressed,
keeping only their non-zeros, so each chord iteration costs O(non-zeros) and not O(n²).
The kernel is compiled once for all nets (numba's on-disk cache, explicit signature): the net's
own functions (sources, nonlinear parts, their Jacobian, guards) come in as first-class function
arguments, so a new net only compiles its own small functions.
"""

import warnings

import numba
import numpy as np
from numba import types
from numba.core.errors import NumbaExperimentalFeatureWarning

# first-class function arguments are what let one compiled kernel serve every net
warnings.filterwarnings("ignore", category=NumbaExperimentalFeatureWarning)

_f64 = types.float64
_i64 = types.int64
_v = _f64[::1]
_iv = _i64[::1]
_bv = types.boolean[::1]
# the generated functions of a net: (x, t, out) -> out
MODEL_SIGNATURE = _v(_v, _f64, _v)
_fn = types.FunctionType(MODEL_SIGNATURE)
KERNEL_SIGNATURE = types.UniTuple(_i64, 3)(
    _fn, _fn, _fn, _fn,                          # f_src, f_nl, f_jac, f_guard
    _v, _v, _iv, _bv,                            # x, xd, marking, is_state
    _iv, _iv, _v, _iv, _iv, _v,                  # G and D, row-compressed
    _iv, _iv, _bv, _iv, _iv,                     # row modes, has_nl, jacobian rows and columns
    _iv, _iv, _iv, _iv,                          # event inputs and outputs
    _f64, _f64, _i64, _i64, _i64, types.boolean, _i64, _i64,  # h .. every, damp_steps
    _f64, _f64, _i64, _i64, _i64,                # rtol, atol, max_newton, max_firings, nslots
    _v, _f64[:, ::1], _i64,                      # records
    _v, _v, _iv, types.boolean, _v)              # stats, info, fired_log, predict, xprev


@numba.njit(cache=True, error_model="numpy")
def _factor_into(J, slot, LUv, LUc, Lptr, Uptr, piv, diag):
    """Dense LU of J (destroyed) with partial pivoting, stored sparse in slot; False if singular."""
    n = J.shape[0]
    # singularity is judged per column (a pivot lost to cancellation against its own column's
    # size), so variables of very different units do not hide or fake a singular matrix
    colmax = np.zeros(n)
    for i in range(n):
        for j in range(n):
            a = abs(J[i, j])
            if a > colmax[j]:
                colmax[j] = a
    for k in range(n):
        p = k
        big = abs(J[k, k])
        for i in range(k + 1, n):
            v = abs(J[i, k])
            if v > big:
                big = v
                p = i
        piv[slot, k] = p
        if big <= 1e-13 * colmax[k] or big == 0.0:
            return False
        if p != k:
            for j in range(n):
                tmp = J[k, j]
                J[k, j] = J[p, j]
                J[p, j] = tmp
        inv = 1.0 / J[k, k]
        for i in range(k + 1, n):
            l = J[i, k]
            if l != 0.0:
                l = l * inv
                J[i, k] = l
                for j in range(k + 1, n):
                    J[i, j] -= l * J[k, j]
    # row-compressed factors: for row i, strict-lower entries then upper entries (diag apart)
    q = 0
    for i in range(n):
        Lptr[slot, i] = q
        for j in range(i):
            if J[i, j] != 0.0:
                LUv[slot, q] = J[i, j]
                LUc[slot, q] = j
                q += 1
        Uptr[slot, i] = q
        for j in range(i + 1, n):
            if J[i, j] != 0.0:
                LUv[slot, q] = J[i, j]
                LUc[slot, q] = j
                q += 1
        diag[slot, i] = J[i, i]
    Lptr[slot, n] = q
    return True


@numba.njit(cache=True, error_model="numpy")
def _singular_info(J, act, info):
    """After a failed factorisation: name a non-finite entry of J (row, column) if there is one."""
    n = J.shape[0]
    info[2] = 0.0
    for i in range(n):
        for j in range(n):
            if not np.isfinite(J[i, j]):
                info[1] = act[i]
                info[4] = j
                info[2] = 1.0
                return


@numba.njit(cache=True, error_model="numpy")
def _solve_slot(slot, LUv, LUc, Lptr, Uptr, piv, diag, b):
    """Solve with the factors of slot, in place on b."""
    n = b.shape[0]
    for k in range(n):
        p = piv[slot, k]
        if p != k:
            tmp = b[k]
            b[k] = b[p]
            b[p] = tmp
    for i in range(n):
        s = b[i]
        for q in range(Lptr[slot, i], Uptr[slot, i]):
            s -= LUv[slot, q] * b[LUc[slot, q]]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        end = Lptr[slot, i + 1]
        for q in range(Uptr[slot, i], end):
            s -= LUv[slot, q] * b[LUc[slot, q]]
        b[i] = s / diag[slot, i]


@numba.njit(cache=True, error_model="numpy")
def _select(marking, row_mode_ptr, row_mode_idx, act, actpos):
    """Active rows of a marking into act (positions in actpos); returns their count."""
    m = actpos.shape[0]
    k = 0
    for r in range(m):
        a0 = row_mode_ptr[r]
        a1 = row_mode_ptr[r + 1]
        on = a0 == a1
        for q in range(a0, a1):
            if marking[row_mode_idx[q]] > 0:
                on = True
        if on:
            if k < act.shape[0]:
                act[k] = r
            actpos[r] = k
            k += 1
        else:
            actpos[r] = -1
    return k


@numba.njit(cache=True, error_model="numpy")
def _point(z, x, mode_init, is_state, xx):
    """The full point: z itself for a step; for the initialisation, the held states of x with
    the algebraic places of z (z's state entries are then the states' derivatives)."""
    for j in range(z.shape[0]):
        xx[j] = x[j] if (mode_init and is_state[j]) else z[j]


@numba.njit(cache=True, error_model="numpy")
def _residual(f_nl, z, xx, t, alpha, mode_init, Gp, Gc, Gv, Dp, Dc, Dv, act, fbuf, sbuf, hist, F):
    """F over the active rows: G·xx + D·z' + f(xx, t) - s(t), with z' = z (init: derivatives)
    or alpha·z - hist (a step)."""
    n = act.shape[0]
    for r in range(fbuf.shape[0]):
        fbuf[r] = 0.0
    f_nl(xx, t, fbuf)
    for k in range(n):
        r = act[k]
        acc = 0.0
        for q in range(Gp[r], Gp[r + 1]):
            acc += Gv[q] * xx[Gc[q]]
        dd = 0.0
        for q in range(Dp[r], Dp[r + 1]):
            dd += Dv[q] * z[Dc[q]]
        if mode_init:
            acc += dd
        else:
            acc += alpha * dd - hist[k]
        F[k] = acc + fbuf[r] - sbuf[r]


@numba.njit(cache=True, error_model="numpy")
def _jacobian(f_jac, xx, t, alpha, mode_init, is_state, Gp, Gc, Gv, Dp, Dc, Dv, act, actpos, jr, jc,
              jbuf, J):
    """d F / d z at the point xx (initialisation: state columns are the derivatives' D)."""
    n = act.shape[0]
    J[:, :] = 0.0
    for k in range(n):
        r = act[k]
        for q in range(Gp[r], Gp[r + 1]):
            c = Gc[q]
            if not (mode_init and is_state[c]):
                J[k, c] += Gv[q]
        for q in range(Dp[r], Dp[r + 1]):
            J[k, Dc[q]] += Dv[q] if mode_init else alpha * Dv[q]
    if jr.shape[0] > 0:
        f_jac(xx, t, jbuf)
        for q in range(jr.shape[0]):
            k = actpos[jr[q]]
            if k >= 0:
                c = jc[q]
                if not (mode_init and is_state[c]):
                    J[k, c] += jbuf[q]


@numba.njit(cache=True, error_model="numpy")
def _refresh(f_jac, z, x, t, alpha, kind, is_state, Gp, Gc, Gv, Dp, Dc, Dv, act, actpos, jr, jc, jbuf, J,
             xx, slot, LUv, LUc, Lptr, Uptr, piv, diag, slot_mark, slot_used, marking, stats, info):
    """Jacobian at the current point, factorised into slot (recorded for this marking and step
    kind); False if it is singular or not finite (info then says where)."""
    _point(z, x, kind == 0, is_state, xx)
    _jacobian(f_jac, xx, t, alpha, kind == 0, is_state, Gp, Gc, Gv, Dp, Dc, Dv, act, actpos, jr, jc,
              jbuf, J)
    stats[1] += 1
    _singular_info(J, act, info)
    if info[2] > 0.5 or not _factor_into(J, slot, LUv, LUc, Lptr, Uptr, piv, diag):
        info[0] = t
        return False
    nm = marking.shape[0]
    for i in range(nm):
        slot_mark[slot, i] = marking[i]
    slot_mark[slot, nm] = kind
    slot_used[slot] = True
    return True


@numba.njit(KERNEL_SIGNATURE, cache=True, error_model="numpy")
def kernel(f_src, f_nl, f_jac, f_guard, x, xd, marking, is_state, Gp, Gc, Gv, Dp, Dc, Dv,
           row_mode_ptr, row_mode_idx, has_nl,
           jr, jc, ev_in_ptr, ev_in_idx, ev_out_ptr, ev_out_idx, h, tstart, step0, nsteps, nsteps_total,
           do_init, every, damp_steps, rtol, atol, max_newton, max_firings, nslots, rec_t, rec_x, krec0,
           stats, info, fired_log, predict, xprev_in):
    """Run steps step0+1 .. step0+nsteps (after a consistent initialisation if do_init).

    Returns (status, last global step done, records written).  info[6] carries the number of
    damped steps still due from one call to the next.

    status: 0 ok, 1 Newton failed, 2 singular matrix, 3 non-finite value, 4 chattering,
    5 wrong number of active relations.  info holds [t, row, residual norm, iterations, place].
    stats: [newton iterations, factorisations, firings, jacobian refreshes].
    """
    n = x.shape[0]
    m = Gp.shape[0] - 1
    nm = marking.shape[0]
    ne = ev_in_ptr.shape[0] - 1
    act = np.zeros(n, np.int64)
    actpos = np.zeros(m, np.int64)
    fbuf = np.zeros(m)
    sbuf = np.zeros(m)
    jbuf = np.zeros(jr.shape[0])
    gbuf = np.zeros(ne)
    J = np.zeros((n, n))
    F = np.zeros(n)
    hist = np.zeros(n)
    z = np.zeros(n)
    z0 = np.zeros(n)
    xprev = np.zeros(n)
    have_prev = False
    xx = np.zeros(n)
    xnew = np.zeros(n)
    # factorisation slots: exact marking + step kind (0 init, 1 trapezoidal, 2 backward Euler)
    cap = n * n + 1
    LUv = np.zeros((nslots, cap))
    LUc = np.zeros((nslots, cap), np.int64)
    Lptr = np.zeros((nslots, n + 1), np.int64)
    Uptr = np.zeros((nslots, n + 1), np.int64)
    piv = np.zeros((nslots, n), np.int64)
    diag = np.zeros((nslots, n))
    slot_mark = np.full((nslots, nm + 1), -1, np.int64)
    slot_used = np.zeros(nslots, np.bool_)
    next_slot = 0
    last_slot = np.full(3, -1, np.int64)
    force_fresh = False
    k_act = _select(marking, row_mode_ptr, row_mode_idx, act, actpos)
    if k_act != n:
        info[0] = tstart
        info[1] = k_act
        return 5, 0, 0
    nl_active = False
    for k in range(n):
        if has_nl[act[k]]:
            nl_active = True
    krec = krec0
    damp = int(info[6])
    if not do_init and info[7] > 0.5 and predict:
        have_prev = True
        for j in range(n):
            xprev[j] = xprev_in[j]
    status = 0
    step = step0
    t = tstart + step0 * h
    phase = 0 if do_init else 1  # 0: consistent initialisation at t, then steps
    last = step0 + nsteps
    while True:
        if phase == 0:
            # consistent initialisation at t with the states held (x holds them)
            kind = 0
        else:
            step += 1
            if step > last:
                break
            t = tstart + step * h
            kind = 2 if damp > 0 else 1
        alpha = 0.0
        beta = 0.0
        if kind == 1:
            alpha = 2.0 / h
            beta = 1.0
        elif kind == 2:
            alpha = 1.0 / h
        for r in range(m):
            sbuf[r] = 0.0
        f_src(x, t, sbuf)
        # unknowns z: the new point (steps) or [state derivatives | algebraic places] (init)
        for j in range(n):
            if kind == 0:
                z[j] = 0.0 if is_state[j] else x[j]
            elif have_prev:
                z[j] = 2.0 * x[j] - xprev[j]  # linear extrapolation: a first guess one step ahead
            else:
                z[j] = x[j]
        if kind != 0:
            for k in range(n):
                r = act[k]
                acc = 0.0
                for q in range(Dp[r], Dp[r + 1]):
                    c = Dc[q]
                    acc += Dv[q] * (alpha * x[c] + beta * xd[c])
                hist[k] = acc
        # the factorisation slot of this marking and step kind; without one, borrow the last
        # slot of this step kind as a chord approximation (a marking change often leaves the
        # matrix nearly the same), and factorise anew only if Newton then contracts slowly
        slot = -1
        for s in range(nslots):
            if slot_used[s] and slot_mark[s, nm] == kind:
                same = True
                for i in range(nm):
                    if slot_mark[s, i] != marking[i]:
                        same = False
                        break
                if same:
                    slot = s
                    break
        exact = slot >= 0
        if slot < 0 and not force_fresh and last_slot[kind] >= 0 and slot_used[last_slot[kind]]:
            slot = last_slot[kind]
        fresh = False
        first_init = kind == 0 and step == 0
        if slot < 0 or force_fresh or (first_init and nl_active):
            if not exact:
                slot = next_slot
                next_slot = (next_slot + 1) % nslots
            if not _refresh(f_jac, z, x, t, alpha, kind, is_state, Gp, Gc, Gv, Dp, Dc, Dv, act, actpos,
                            jr, jc, jbuf, J, xx, slot, LUv, LUc, Lptr, Uptr, piv, diag, slot_mark,
                            slot_used, marking, stats, info):
                status = 2
                break
            fresh = True
            exact = True
        force_fresh = False
        last_slot[kind] = slot
        converged = False
        it = 0
        prev = 0.0
        for j in range(n):
            z0[j] = z[j]
        while it < max_newton:
            it += 1
            _point(z, x, kind == 0, is_state, xx)
            _residual(f_nl, z, xx, t, alpha, kind == 0, Gp, Gc, Gv, Dp, Dc, Dv, act, fbuf, sbuf, hist, F)
            for k in range(n):
                F[k] = -F[k]
            _solve_slot(slot, LUv, LUc, Lptr, Uptr, piv, diag, F)
            size = 0.0
            ok = True
            for j in range(n):
                z[j] += F[j]
                if not np.isfinite(z[j]):
                    ok = False
                tol = atol + rtol * abs(z[j])
                e = abs(F[j]) / tol
                if e > size:
                    size = e
            stats[0] += 1
            if not ok:
                break
            if not nl_active and exact:
                converged = True  # a linear net with its own factorisation: one solve is exact
                break
            if size <= 1.0:
                converged = True
                break
            if it > 1:
                rho = size / prev
                # (no acceptance on an error estimated from the contraction rate: a branch of
                # if() that switches between two iterations breaks that estimate)
                if 0.5 <= rho <= 2.0 and size <= 10.0:
                    converged = True  # no more contraction this close: the rounding floor
                    break
            if first_init or (it > 1 and size > 0.9 * prev) or it > 20:
                if it > 1 and size > prev and not first_init and not fresh:
                    # a stale Jacobian that diverges: start again from the step's first guess,
                    # with a Jacobian taken there (once: after that the Jacobian is fresh)
                    for j in range(n):
                        z[j] = z0[j]
                # the initialisation at t0 takes full Newton steps (its first guess may be poor); a
                # step's chord iteration that stalls refreshes the Jacobian at the current point,
                # in this marking's own slot
                if not exact:
                    slot = next_slot
                    next_slot = (next_slot + 1) % nslots
                stats[3] += 1
                if not _refresh(f_jac, z, x, t, alpha, kind, is_state, Gp, Gc, Gv, Dp, Dc, Dv, act,
                                actpos, jr, jc, jbuf, J, xx, slot, LUv, LUc, Lptr, Uptr, piv, diag,
                                slot_mark, slot_used, marking, stats, info):
                    status = 2
                    break
                last_slot[kind] = slot
                fresh = True
                exact = True
            prev = size
        if status != 0:
            break
        if not converged:
            if not fresh:
                # one retry from the start of the step with a fresh Jacobian
                force_fresh = True
                if phase != 0:
                    step -= 1
                continue
            _point(z, x, kind == 0, is_state, xx)
            _residual(f_nl, z, xx, t, alpha, kind == 0, Gp, Gc, Gv, Dp, Dc, Dv, act, fbuf, sbuf, hist, F)
            worst = 0
            norm = 0.0
            for k in range(n):
                norm += F[k] * F[k]
                if abs(F[k]) > abs(F[worst]) or not np.isfinite(F[k]):
                    worst = k
            info[0] = t
            info[1] = act[worst]
            info[2] = np.sqrt(norm)
            info[3] = it
            status = 1
            break
        # accept
        if kind == 0:
            have_prev = False
            for j in range(n):
                if is_state[j]:
                    xd[j] = z[j]
                else:
                    x[j] = z[j]
        else:
            bad = -1
            for j in range(n):
                xnew[j] = z[j]
                if not np.isfinite(z[j]):
                    bad = j
                    break
            if bad >= 0:
                info[0] = t
                info[4] = bad
                status = 3
                break
            for j in range(n):
                xd[j] = alpha * (xnew[j] - x[j]) - beta * xd[j]
                xprev[j] = x[j]
                x[j] = xnew[j]
            have_prev = predict
            if damp > 0:
                damp -= 1
        # discrete part: fire enabled events, then re-solve with the states held
        if ne > 0:
            f_guard(x, t, gbuf)
            fired = 0
            for e in range(ne):
                if gbuf[e] == 0.0:
                    continue
                en = True
                for q in range(ev_in_ptr[e], ev_in_ptr[e + 1]):
                    if marking[ev_in_idx[q]] <= 0:
                        en = False
                if en:
                    for q in range(ev_in_ptr[e], ev_in_ptr[e + 1]):
                        marking[ev_in_idx[q]] -= 1
                    for q in range(ev_out_ptr[e], ev_out_ptr[e + 1]):
                        marking[ev_out_idx[q]] += 1
                    fired_log[int(stats[2]) % fired_log.shape[0]] = e
                    stats[2] += 1
                    fired += 1
            if fired > 0:
                info[5] += fired
                if info[5] > max_firings:
                    info[0] = t
                    status = 4
                    break
                k_act = _select(marking, row_mode_ptr, row_mode_idx, act, actpos)
                if k_act != n:
                    info[0] = t
                    info[1] = k_act
                    status = 5
                    break
                nl_active = False
                for k in range(n):
                    if has_nl[act[k]]:
                        nl_active = True
                damp = damp_steps
                phase = 0  # re-solve at the same t with the states held, then go on
                continue
        info[5] = 0.0
        if phase == 0:
            phase = 1
            if step == 0:
                rec_t[krec] = t
                for j in range(n):
                    rec_x[krec, j] = x[j]
                krec += 1
            else:
                if step % every == 0 or step == nsteps_total:
                    rec_t[krec] = t
                    for j in range(n):
                        rec_x[krec, j] = x[j]
                    krec += 1
            continue
        if step % every == 0 or step == nsteps_total:
            rec_t[krec] = t
            for j in range(n):
                rec_x[krec, j] = x[j]
            krec += 1
    info[6] = damp
    info[7] = 1.0 if have_prev else 0.0
    for j in range(n):
        xprev_in[j] = xprev[j]
    return status, min(step, last), krec
