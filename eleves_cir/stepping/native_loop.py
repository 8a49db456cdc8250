"""The source of the native stepping loop (:mod:`eleves_cir.stepping.native`): a net without
events, in one marking, stepped by the trapezoidal rule with full Newton and a dense LU.

This module is read by numba only where the loop's machine code is made (once per machine:
:func:`eleves_cir.stepping.native.loop_ir`); a run loads that code with llvmlite alone, so a small
run pays neither numba's import nor its load of the stepping kernel (0.3 s of a 0.6 s process,
issue 13). It is written as C is: scalars and raw addresses, no array made, nothing raised, so
that the code numba makes from it needs no runtime of numba's (``_nrt=False``; what it still
declares is checked where it is made).

The discrete equations are those of the Python reference (``solver._Run.step``, ``_Run.newton``):
with α = 2/h, β = 1, a step from (x, x') to t1 solves

    (G + α·D)·z - D·(α·x + β·x') + f(z, t1) - s(t1) = 0,        x'₁ = α·(z - x) - β·x'

(the net's global relation G·I = H·S of the paper's eq. (3), trapezoidal); a linear net with
one solve per step (refined as the reference refines, :data:`~eleves_cir.stepping.tolerances.
VERIFY_SIZE`), a nonlinear one with Newton from z = x until an update is within the tolerance
(or at the rounding floor). Whatever the reference would treat with more care (a pivot lost, a
factorisation grown beyond GROWTH_VERIFY (a linear net's; GROWTH_MAX for a Newton iteration's),
a refinement that does not settle, Newton that does
not converge, a value that is not finite) ends the loop with a status: the caller then runs the
net in the compiled kernel, which has sub-steps, scaled pivoting and the errors that name the
relation.

Arguments: three arrays by address, read by the indices of :mod:`.native` (ints ``I_*``, floats
``F_*``, addresses ``P_*``); results come back in the same arrays (``I_DONE``, ``I_KREC``, ...).
"""

import math

import numba
from llvmlite import ir
from numba import types
from numba.core.extending import intrinsic

from .native import (
    F_ATOL,
    F_FAILSIZE,
    F_FAILT,
    F_GRID,
    F_H,
    F_RTOL,
    F_START,
    F_T1,
    GROWN,
    I_DONE,
    I_EVERY,
    I_FACTORS,
    I_FAILIDX,
    I_FAILSTEP,
    I_KREC,
    I_LAST,
    I_MAXNEWTON,
    I_N,
    I_NEWTON,
    I_NJAC,
    I_NL,
    I_NSTEPS,
    I_STEP0,
    NOT_CONVERGED,
    NOT_FINITE,
    OK,
    P_D,
    P_FJAC,
    P_FNL,
    P_FSRC,
    P_G,
    P_JCOLS,
    P_JROWS,
    P_PIV,
    P_RECT,
    P_RECX,
    P_WORK,
    P_X,
    P_XD,
    SINGULAR,
    UNSETTLED,
)
from .tolerances import GROWTH_MAX, GROWTH_VERIFY, MAX_REFINE, VERIFY_SIZE

# the helpers, compiled into the loop's module (no runtime of numba's: nothing is allocated)
_helper = numba.njit(_nrt=False, error_model="numpy", cache=False, inline="always")

def _pointer_at(element, ir_element, what: str):
    """An intrinsic: the pointer to ``element`` values (numba type; LLVM type ``ir_element``)
    at an address."""
    def at(typingctx, addr):
        sig = types.CPointer(element)(types.uint64)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], ir_element.as_pointer())
        return sig, codegen
    at.__doc__ = f"The {what} pointer at an address."
    return intrinsic(at)


_f64 = _pointer_at(types.float64, ir.DoubleType(), "float64")
_i64 = _pointer_at(types.int64, ir.IntType(64), "int64")
_u64 = _pointer_at(types.uint64, ir.IntType(64), "uint64 (the table of addresses)")


@intrinsic
def _call(typingctx, fn, x, t, out):
    """Call a generated function ``void f(uint64 x, double t, uint64 out)`` at address fn."""
    sig = types.void(types.uint64, types.uint64, types.float64, types.uint64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [ir.IntType(64), ir.DoubleType(), ir.IntType(64)])
        builder.call(builder.inttoptr(args[0], fnty.as_pointer()), [args[1], args[2], args[3]])
        return context.get_dummy_value()
    return sig, codegen


@_helper
def _scales(M, n, rs, cs, cmax):
    """The equilibration of M, read before M is factorised in place: rs[i] = 1 / max_k |M_ik|,
    cs[j] = 1 / max_i |M_ij|·rs[i] (rows, then columns scaled to a largest entry of 1), and
    cmax[j] = max_i |M_ij|. False if a row or a column is zero (or not finite)."""
    for i in range(n):
        m = 0.0
        for k in range(n):
            m = max(m, abs(M[i * n + k]))
        if not (m > 0.0) or not math.isfinite(m):
            return False
        rs[i] = 1.0 / m
    for k in range(n):
        m = 0.0
        c = 0.0
        for i in range(n):
            v = abs(M[i * n + k])
            c = max(c, v)
            m = max(m, v * rs[i])
        if not (m > 0.0):
            return False
        cs[k] = 1.0 / m
        cmax[k] = c
    return True


@_helper
def _growth(LU, piv, perm, n, rs, cs, cmax):
    """The factors' growth as solver._Factor measures it: -1.0 if a pivot is lost (zero, not
    finite, or within 1e-13 of its column's largest entry), else the largest entry of U on the
    equilibrated scale, rs of the row it came from and cs of its column."""
    for i in range(n):
        perm[i] = i
    for i in range(n):
        p = piv[i]
        tmp = perm[i]
        perm[i] = perm[p]
        perm[p] = tmp
    big = 0.0
    for i in range(n):
        d = abs(LU[i * n + i])
        if not math.isfinite(d) or d == 0.0 or d <= 1e-13 * cmax[i]:
            return -1.0
        ri = rs[perm[i]]
        for k in range(i, n):
            big = max(big, abs(LU[i * n + k]) * ri * cs[k])
    return big


@_helper
def _solve(LU, piv, n, b):
    """b := A⁻¹·b from the factors (in place)."""
    for j in range(n):
        p = piv[j]
        if p != j:
            tmp = b[j]
            b[j] = b[p]
            b[p] = tmp
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= LU[i * n + k] * b[k]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= LU[i * n + k] * b[k]
        b[i] = s / LU[i * n + i]


@_helper
def _size(dz, z, n, atol, rtol):
    """max_j |dz_j| / (atol + rtol·|z_j|): the update in tolerances (NaN counts as infinite)."""
    size = 0.0
    for j in range(n):
        v = abs(dz[j]) / (atol + rtol * abs(z[j]))
        if not (v <= size):
            size = v if v == v else math.inf
    return size


def step_loop(iaddr, faddr, paddr):
    """Take ``I_NSTEPS`` trapezoidal steps; returns a status (``OK`` ...). See the module."""
    iv = _i64(iaddr)
    fv = _f64(faddr)
    pv = _u64(paddr)
    n = iv[I_N]
    G = _f64(pv[P_G])
    D = _f64(pv[P_D])
    x = _f64(pv[P_X])
    xd = _f64(pv[P_XD])
    f_src = pv[P_FSRC]
    f_nl = pv[P_FNL]
    f_jac = pv[P_FJAC]
    jrows = _i64(pv[P_JROWS])
    jcols = _i64(pv[P_JCOLS])
    rec_t = _f64(pv[P_RECT])
    rec_x = _f64(pv[P_RECX])
    piv = _i64(pv[P_PIV])
    perm = _i64(pv[P_PIV] + 8 * n)
    wbase = pv[P_WORK]
    A = _f64(wbase)
    LU = _f64(wbase + 8 * n * n)
    vbase = wbase + 16 * n * n
    z = _f64(vbase)
    dz = _f64(vbase + 8 * n)
    hist = _f64(vbase + 16 * n)
    sbuf = _f64(vbase + 24 * n)
    fbuf = _f64(vbase + 32 * n)
    r = _f64(vbase + 40 * n)
    rs = _f64(vbase + 48 * n)
    cs = _f64(vbase + 56 * n)
    cmax = _f64(vbase + 64 * n)
    zaddr = vbase
    saddr = vbase + 24 * n
    faddr_nl = vbase + 32 * n
    jaddr = vbase + 72 * n
    jv = _f64(jaddr)
    nsteps = iv[I_NSTEPS]
    step0 = iv[I_STEP0]
    every = iv[I_EVERY]
    last = iv[I_LAST]
    max_newton = iv[I_MAXNEWTON]
    nonlinear = iv[I_NL] != 0
    njac = iv[I_NJAC]
    krec = iv[I_KREC]
    start = fv[F_START]
    grid = fv[F_GRID]
    h = fv[F_H]
    t_own = fv[F_T1]
    atol = fv[F_ATOL]
    rtol = fv[F_RTOL]
    alpha = 2.0 / h
    iv[I_DONE] = 0
    iv[I_FAILIDX] = -1
    for k in range(n * n):
        A[k] = G[k] + alpha * D[k]
    if not nonlinear:
        for k in range(n * n):
            LU[k] = A[k]
        g = -1.0
        if _scales(A, n, rs, cs, cmax) and _lu_inplace(LU, piv, n) == 0.0:
            g = _growth(LU, piv, perm, n, rs, cs, cmax)
        iv[I_FACTORS] += 1
        if g < 0.0 or g > GROWTH_VERIFY:
            iv[I_FAILSTEP] = step0 + 1
            fv[F_FAILT] = start + (step0 + 1) * grid
            fv[F_FAILSIZE] = g
            return SINGULAR if g < 0.0 else GROWN
    for j in range(nsteps):
        kstep = step0 + j + 1
        t1 = t_own if t_own == t_own else start + kstep * grid
        for i in range(n):
            s = 0.0
            for k in range(n):
                s += D[i * n + k] * (alpha * x[k] + xd[k])
            hist[i] = s
            sbuf[i] = 0.0
        _call(f_src, faddr_nl, t1, saddr)
        status = OK
        if not nonlinear:
            for i in range(n):
                z[i] = hist[i] + sbuf[i]
            _solve(LU, piv, n, z)
            iv[I_NEWTON] += 1
            for i in range(n):
                dz[i] = z[i] - x[i]
            if _size(dz, z, n, atol, rtol) > VERIFY_SIZE:
                # the solve moved the point far: its rounding is checked by refinement, a
                # correction applied only beyond the tolerance (reference: _Run._refine)
                settled = False
                for _ in range(MAX_REFINE + 1):
                    for i in range(n):
                        s = -hist[i] - sbuf[i]
                        for k in range(n):
                            s += A[i * n + k] * z[k]
                        r[i] = -s
                    _solve(LU, piv, n, r)
                    size = _size(r, z, n, atol, rtol)
                    if size <= 1.0:
                        settled = True
                        break
                    for i in range(n):
                        z[i] += r[i]
                if not settled:
                    status = UNSETTLED
                    fv[F_FAILSIZE] = size
        else:
            for i in range(n):
                z[i] = x[i]
            prev = 0.0
            converged = False
            it = 0
            while it < max_newton:
                it += 1
                for i in range(n):
                    fbuf[i] = 0.0
                _call(f_nl, zaddr, t1, faddr_nl)
                for i in range(n):
                    s = fbuf[i] - hist[i] - sbuf[i]
                    for k in range(n):
                        s += A[i * n + k] * z[k]
                    r[i] = -s
                _call(f_jac, zaddr, t1, jaddr)
                for k in range(n * n):
                    LU[k] = A[k]
                for e in range(njac):
                    LU[jrows[e] * n + jcols[e]] += jv[e]
                # the growth on the equilibrated scale: beyond GROWTH_MAX the kernel finds the
                # row order again on the row-equilibrated matrix (Newton's own updates judge
                # factors below it, as in the reference)
                g = -1.0
                if _scales(LU, n, rs, cs, cmax) and _lu_inplace(LU, piv, n) == 0.0:
                    g = _growth(LU, piv, perm, n, rs, cs, cmax)
                iv[I_FACTORS] += 1
                if g < 0.0:
                    status = SINGULAR
                    break
                if not (g <= GROWTH_MAX):
                    status = GROWN
                    fv[F_FAILSIZE] = g
                    break
                _solve(LU, piv, n, r)
                iv[I_NEWTON] += 1
                finite = True
                for i in range(n):
                    z[i] += r[i]
                    if not math.isfinite(z[i]):
                        finite = False
                if not finite:
                    status = NOT_FINITE
                    break
                size = _size(r, z, n, atol, rtol)
                if size <= 1.0:
                    converged = True
                    break
                if it > 1:
                    rho = size / prev
                    if 0.5 <= rho <= 2.0 and size <= 10.0:
                        converged = True  # no more contraction this close: the rounding floor
                        break
                prev = size
            if status == OK and not converged:
                status = NOT_CONVERGED
                fv[F_FAILSIZE] = size
        if status == OK:
            for i in range(n):
                if not math.isfinite(z[i]):
                    status = NOT_FINITE
                    iv[I_FAILIDX] = i
                    break
        if status != OK:
            iv[I_FAILSTEP] = kstep
            fv[F_FAILT] = t1
            return status
        for i in range(n):
            xd[i] = alpha * (z[i] - x[i]) - xd[i]
            x[i] = z[i]
        if kstep % every == 0 or kstep == last:
            rec_t[krec] = t1
            for i in range(n):
                rec_x[krec * n + i] = x[i]
            krec += 1
            iv[I_KREC] = krec
        iv[I_DONE] = j + 1
    return OK


@_helper
def _lu_inplace(LU, piv, n):
    """Dense LU with partial pivoting of LU in place (a Newton iteration's matrix); -1.0 if a
    pivot is zero or not finite, else 0.0."""
    for j in range(n):
        p = j
        best = abs(LU[j * n + j])
        for i in range(j + 1, n):
            v = abs(LU[i * n + j])
            if v > best:
                best = v
                p = i
        if not (best > 0.0) or not math.isfinite(best):
            return -1.0
        piv[j] = p
        if p != j:
            for k in range(n):
                tmp = LU[j * n + k]
                LU[j * n + k] = LU[p * n + k]
                LU[p * n + k] = tmp
        inv = 1.0 / LU[j * n + j]
        for i in range(j + 1, n):
            lij = LU[i * n + j] * inv
            LU[i * n + j] = lij
            if lij != 0.0:
                for k in range(j + 1, n):
                    LU[i * n + k] -= lij * LU[j * n + k]
    return 0.0


def apply_rows(faddr, xsaddr, tsaddr, outaddr, nrows, nx, nout):
    """out[k] = f(xs[k], ts[k]) for each sample k (the outputs, every place): rows of nx and
    nout float64."""
    ts = _f64(tsaddr)
    for k in range(nrows):
        _call(faddr, xsaddr + 8 * nx * k, ts[k], outaddr + 8 * nout * k)
    return 0
