"""The compiled stepping kernel (``--backend numba``): the whole time loop in one numba function.

It implements what :class:`eleves_cir.stepping.solver._Run` does in Python (the reference), with the
same discrete solution and a cheaper way to reach it:

- trapezoidal steps, with backward Euler for ``damp_steps`` steps after a firing;
- a first guess extrapolated from the last points (quadratic, linear, or one Euler step with
  the consistent derivatives right after an initialisation);
- chord (modified) Newton. The factors of the Jacobian of a (marking, step kind) pair are kept
  in a slot and reused while Newton contracts fast; they are taken afresh at the current
  point when the contraction rate predicts many more updates, or stalls, or at the start of
  a step when the last use contracted slowly. Newton stops on an update within the tolerance,
  or on an error estimated from the contraction rate (rho / (1 - rho) · |update|, as in IDA
  and RADAU5) once the update is within SIZE_CAP tolerances;
- the discrete part: guards after each step, a guard turned true within the step located on
  the step's interpolant and fired there (then the rest of the step, a fourth step kind),
  firings in name order, and a consistent re-solve of the algebraic places with the states
  held (solver.py's _Run._to_grid is the reference);
- sub-steps (issue 18): a step whose Newton fails after its retries (a plain first guess, fresh
  factors) is taken again from its start in sub-steps of half its length (the part-step kind,
  trapezoidal or damped as the step), halved again where one fails, at most SUBSTEP_HALVINGS
  times in a grid step; then the grid steps go on. Only failures take that path: a net whose
  steps converge steps as before, to the bit (the paper EV's invariant), and no slower
  (cachegrind, 10 s of the paper EV: its native code executes 3.414e9 instructions against
  3.427e9 before; the least stepping time of 4 interleaved processes, 0.650 s against 0.669 s);
- a consistent initialisation that Newton does not solve (at t = 0, after a firing) is handed
  to the caller (KernelStatus.INIT_FAILED), whose damped Newton and homotopies solve it; the
  kernel then initialises there again from that point.

Linear algebra: a new slot (or a row order that no longer gives good pivots) takes a dense LU
with partial pivoting, for its row order only; the pattern of the factors in that order is then
found from the structural pattern of the Jacobian, and every factorisation of the slot after
that is a sparse row-by-row LU into that fixed pattern (about 2 µs for the paper's EV, against
20 µs dense), the solves O(non-zeros).

The kernel is compiled once for all nets (numba's on-disk cache, explicit signature): the net's
own functions (sources, nonlinear parts, their Jacobian, guards) come in as first-class function
arguments, native code made by :mod:`eleves_cir.codegen.llvm` in milliseconds.

Its arguments come in nine NamedTuple groups, read by name (:class:`Model`, :class:`GeneratedLU`,
:class:`Pattern`, :class:`Events`, :class:`Options`, :class:`Span`, :class:`Slots`,
:class:`Carried`, :class:`Records`), and it returns a :class:`KernelStatus`. numba caches an
``njit`` whose arguments are NamedTuples of arrays, scalars and first-class functions (a
jitclass cannot be cached); a tuple argument is passed as its fields, so the helpers that take
the groups (_refresh, _refactor, _residual, ...) run the same machine loads as with the fields
one by one (measured on the paper EV, the same numbers to the bit: CPU time of its stepping
0.680 s against 0.703 s with the 60 positional arguments, the least of 30 runs each in
interleaved processes; cachegrind, 10 s of the cycle: 3.30e9 instructions of native code
against 3.31e9). What is carried from one call to the next is in Carried (kstate, by the indices
KS_*), the counters and a failure's account in Records (ST_*, F_*; :func:`failure`).

Ill-conditioned nets (an open switch of 1e15 Ω beside milliohms; issue 13, part 3). What went
wrong was not the conditioning of the step's matrix (equilibrated, the opening switch's is
about 4) but three things around it, and each fix engages only where a test at hand says it
must, so that a net that needs none steps as before, to the bit:

- the first guess after a firing can be orders of magnitude from the solution (the inductor's
  derivative is -Roff·10 A / 1 mH), and the one solve of a linear net, trusted as exact, kept
  the rounding of the residual there (±4e21 A). The solve is now checked by refinement when it
  moved the point by more than VERIFY_SIZE tolerances; the check applies a correction only
  beyond the tolerance and the rounding floor, so a good point keeps its bits;
- a chord iteration with factors borrowed from another marking stopped on a tiny update that
  the other marking's Roff row made tiny; such a point is now checked against its own
  residual after Newton's loop (inside the loop the check cost the paper EV 1.5-3 % of its
  stepping, measured: 0.699 s against 0.682 s, the least of 8 processes);
- partial pivoting on rows whose scales differ by 1e24 can take a row as pivot for a column
  it meets with a 1 (growth 1e15 and more on the equilibrated scale); the order is found again
  with rows scaled by powers of two (exact: an order's factors are the same numbers scaled),
  only when its growth passes GROWTH_MAX. Equilibrating always would change the order of nets
  that need no change: ev_udds's matrix grows to 6e8 on that scale and its results moved.

Rejected: a condition estimate per factorisation (it flags the opening switch, whose answer is
right, and costs solves at every refresh); a check of every accepted point's residual (one
residual more per step: a third of the paper EV's Newton iterations); equilibration always.
Measured on the paper EV (35 s, 1,174,030 Newton iterations, vx[-1] = 13.037502780197443 before
and after): stepping 0.704 s against 0.700 s for the kernel before these changes (the least of
40 runs each, interleaved in one process; a copy of the old kernel 0.709 s), i.e. within the
noise of this shared machine; counted by cachegrind, the native code of a 10 s run executes
4.63e9 instructions against 4.67e9 before; the 44 runs of every netlist in the repository
(both backends, first 40,000 steps) give the same columns to the bit.
"""

import math
import warnings
from enum import IntEnum
from typing import NamedTuple

import numba
import numpy as np
from numba import types
from numba.core.errors import NumbaExperimentalFeatureWarning

from ..codegen.llvm import NativeFunction, native_signature
from . import tolerances
from .tolerances import (
    GROWTH_MAX,
    GROWTH_VERIFY,
    MAX_REFINE,
    NOISE,
    SUBSTEP_HALVINGS,
    SUBSTEP_MERGE,
    VERIFY_SIZE,
)

# numba compiles the numbers of tolerances.py into the kernel as constants and keys its cache on
# this file alone: the digest of those numbers is written here, so that a change there is a
# change of this file (a recompiled kernel), never a cached kernel with the old numbers
TOLERANCES_DIGEST = "10000000000000.0 1000000.0 10000.0 8 1e-14 10 0.001"
if tolerances.digest() != TOLERANCES_DIGEST:
    raise RuntimeError(f"stepping/tolerances.py changed: set TOLERANCES_DIGEST in "
                       f"stepping/kernel.py to {tolerances.digest()!r} (the kernel is then "
                       f"compiled again)")

# the native functions of codegen.llvm come in as first-class functions of this type
NATIVE_SIGNATURE = native_signature()
NATIVE_FUNCTION_TYPE = types.FunctionType(NATIVE_SIGNATURE)
types.WrapperAddressProtocol.register(NativeFunction)

# Newton's stopping rule (see the kernel): besides an update within the tolerance, an update
# whose estimated remaining error rho / (1 - rho) * |update| is within it, when the update is
# already at most SIZE_CAP tolerances (the estimate is trusted only that close: from farther
# away, a kink of clamp() or if() met on the way spoils it); RATE_FLOOR is the smallest
# contraction rate believed at a step's first update (which it no longer ends on its own: a rate
# believed from the factors' past let a first update of up to SIZE_CAP tolerances through, and a
# diode bridge's far node came out 2.66 V off a full Newton's; tests/validation/
# test_newton_tolerance.py)
# (measured: a cap of 1000 saves 2 % of the paper's Newton iterations but lets the switched buck
# converter, with a chord Jacobian borrowed from another marking, drift 1 % from the reference)
RATE_FLOOR = 1e-4
SIZE_CAP = 100.0
# a step starts with fresh factors when the chord iteration contracted slower than this at the
# factors' last use
REFRESH_RATE = 0.1
# stale factors are refreshed when their rate predicts more than this many further updates
SLOW_UPDATES = 4

# Accuracy on ill-conditioned nets (see _equilibrated_order and the kernel's refinement):
# - the growth of a row order's factors is measured on the equilibrated matrix (rows, then
#   columns, scaled by powers of two to a largest entry in [1/2, 1)): the rounding of the
#   factors is then about 1.1e-16 times the growth, relative to the entries. A row order that
#   fails, or grows beyond GROWTH_MAX, is found again on the row-equilibrated matrix (scaled
#   partial pivoting); a slot that keeps that order has its pivots judged on the equilibrated
#   matrix, never uses the generated LU, and has every solve of a linear net refined. Below
#   GROWTH_MAX, Newton's iteration (and the refinement below) corrects factors that are only
#   approximate, so the order stays as ever (measured: ev_udds's trapezoidal matrix grows to
#   6e8 there, its battery's charge row being the pivot of the current; a wheel of inertia
#   1e12 kg·m² to 1.8e12; a switch's Roff·i row that pivots a voltage to about Roff);
# - the one solve of a linear net is checked by iterative refinement (the residual of the
#   solved point in the unscaled equations, solved with the same factors) when it moved the
#   point by more than VERIFY_SIZE tolerances (the rounding of the residual at a far first
#   guess is then amplified), or when its factors grew beyond GROWTH_VERIFY; a correction
#   within the tolerance leaves the point as it is (to the bit), a larger one is applied and
#   checked again, at most MAX_REFINE times, after which the run stops with the relation and
#   the place that do not settle. A correction below the rounding of the relations its place
#   takes part in (NOISE) leaves the point as it is too: double precision gives no better one.
# (the numbers: tolerances.py, which the Python reference and the native loop read too)

# ---------------------------------------------------------------------------------------------
# what the kernel is given and gives back, by name

class KernelStatus(IntEnum):
    """How a call of :func:`kernel` ended (the first value it returns). The kernel itself sets
    and returns these members (numba types them as integers)."""

    DONE = 0            # the steps asked for are done (the caller may call again for more)
    NEWTON_FAILED = 1   # Newton did not converge (failure: time, row of the largest residual,
    #                     its norm in size, iterations)
    SINGULAR = 2        # a singular or non-finite matrix (failure: time; nonfinite set with the
    #                     row and place of a derivative that is not a number)
    NOT_FINITE = 3      # a solved place became non-finite (failure: time, place)
    CHATTERING = 4      # more than max_firings firings in one step (failure: time)
    ACTIVE_ROWS = 5     # the marking leaves another number of active relations than places
    #                     (failure: time, row = that number)
    ACCURACY_LOST = 6   # a linear solve that refinement does not settle (failure: time, row of
    #                     the largest scaled residual, size of the correction left in
    #                     tolerances, iterations = refinements, place of that correction)
    INIT_FAILED = 7     # a consistent initialisation (at the start of a call, or after a firing)
    #                     whose Newton did not converge: the caller solves it by the robust path
    #                     (damped Newton, homotopies) and calls again with an initialisation
    #                     there; x still holds the point before it (failure: as NEWTON_FAILED)


class Model(NamedTuple):
    """The net's generated functions (native code from :mod:`eleves_cir.codegen.llvm`), each
    ``f(x address, t [s], out address)``: out[k] = expr_k(x, t)."""

    f_src: object    # the sources s(t), per relation
    f_nl: object     # the nonlinear parts f(x, t), per relation
    f_jac: object    # their derivatives, per entry of the pattern's jr/jc
    f_guard: object  # the events' guards (non-zero: true)
    f_res: object    # per relation G·x + f(x, t), then D·x (the step's residual)


class GeneratedLU(NamedTuple):
    """The generated sparse LU (:func:`eleves_cir.codegen.llvm.compile_lu`) of one row order:
    a trapezoidal or Euler slot in row order ``perm`` of the active relations ``act`` uses it
    (``act`` empty: none; f_fac and f_sol are then never called)."""

    f_fac: object
    f_sol: object
    perm: np.ndarray  # int64
    act: np.ndarray   # int64


class Pattern(NamedTuple):
    """The system's numbers and patterns (rows: the relations, columns: the solved places): G and
    D row-compressed with their values, the entries of the nonlinear parts' derivatives (row,
    row pointer, column), the modes that activate each row."""

    is_state: np.ndarray      # bool, per place
    Gp: np.ndarray            # int64, row pointer of G
    Gc: np.ndarray            # int64, columns
    Gv: np.ndarray            # values
    Dp: np.ndarray            # D, the same way
    Dc: np.ndarray
    Dv: np.ndarray
    jr: np.ndarray            # int64, per derivative entry: its row (sorted)
    jp: np.ndarray            # int64, per row: its first derivative entry
    jc: np.ndarray            # int64, per derivative entry: its column
    row_mode_ptr: np.ndarray  # int64, per row: its modes (none: always active)
    row_mode_idx: np.ndarray  # int64
    has_nl: np.ndarray        # bool, per row: it has a nonlinear part


class Events(NamedTuple):
    """The events' input and output modes, row-compressed (int64)."""

    in_ptr: np.ndarray
    in_idx: np.ndarray
    out_ptr: np.ndarray
    out_idx: np.ndarray


class Options(NamedTuple):
    """The run's settings (RunOptions) that the kernel reads."""

    rtol: float
    atol: float
    max_newton: int
    max_firings: int
    damp_steps: int   # backward-Euler steps after a firing
    every: int        # steps between recorded samples
    locate: int       # 1: events fire at their instants, located within the step (0: at its end)
    href: float       # the run's step [s] (the snap of a located instant is relative to it)


class Span(NamedTuple):
    """The steps of one call: steps step0+1 .. step0+nsteps of h [s] from tstart [s] (the step
    k at tstart + k·h), after a consistent initialisation at tstart + step0·h if do_init;
    nsteps_total: the run's last step (always recorded); predict: extrapolate the first guess."""

    h: float
    tstart: float
    step0: int
    nsteps: int
    nsteps_total: int
    do_init: bool
    predict: bool


class Slots(NamedTuple):
    """The factorisation slots, kept from one call to the next (see :func:`workspace`)."""

    LUv: np.ndarray    # per slot: values of L and U (then, generated code: 1 / U's diagonal)
    LUc: np.ndarray    # int64, per slot: their columns
    Lptr: np.ndarray   # int64, per slot and row i: L's columns from Lptr[i] to Uptr[i]
    Uptr: np.ndarray   # int64, ... U's from Uptr[i] to Lptr[i + 1]
    perm: np.ndarray   # int64, per slot: the row order
    dinv: np.ndarray   # per slot: 1 / U's diagonal
    mark: np.ndarray   # int64, per slot: the marking, then the step kind (-1: unused)
    used: np.ndarray   # bool, per slot
    rates: np.ndarray  # 3 x slots: contraction rate (-1 unknown), first update, row-order flag
    gen: np.ndarray    # bool, per slot: its factors are the generated code's


class Carried(NamedTuple):
    """The state carried from one call to the next, updated in place: the point and its
    derivatives, the marking, the last two points (for the extrapolation), and kstate (the
    choices made and the counters, indices KS_*)."""

    x: np.ndarray
    xd: np.ndarray
    marking: np.ndarray  # int64
    xprev: np.ndarray    # 2n: the point one step back, then two steps back
    kstate: np.ndarray   # int64, KS_LEN


class Records(NamedTuple):
    """What the kernel writes for its caller: the samples (times [s], points), the log of the
    events fired (ring buffer, by number of firing), the counters (indices ST_*) and the
    account of a failure (indices F_*, see KernelStatus)."""

    t: np.ndarray
    x: np.ndarray
    fired: np.ndarray   # int64
    stats: np.ndarray
    failure: np.ndarray


# kstate (Carried): marking version, next slot to fill, the retry flags, per step kind (4:
# initialisation, trapezoidal, backward Euler, a part of a step after a located event) the
# cached slot, the version it was found at, the last slot; the damped steps still due, how many
# of the last two points belong to the current stretch, the samples written
KS_MVER, KS_NEXT_SLOT, KS_FRESH, KS_PLAIN = 0, 1, 2, 3
KS_CACHE_SLOT, KS_CACHE_VER, KS_LAST_SLOT = 4, 8, 12
KS_DAMP, KS_HAVE_PREV, KS_RECORDS = 16, 17, 18
KS_LEN = 19
# stats (Records): Newton iterations, factorisations, firings, Jacobian refreshes, instants
# located within a step, steps taken as parts of a step (up to a located event, and its rest),
# grid steps taken in sub-steps, and those sub-steps
ST_NEWTON, ST_FACTORISATIONS, ST_FIRINGS, ST_REFRESHES = 0, 1, 2, 3
ST_LOCATED, ST_PARTS, ST_SUBSTEPPED, ST_SUBSTEPS = 4, 5, 6, 7
ST_LEN = 8
# sub-steps (issue 18): a step whose Newton fails (no convergence in max_newton iterations, a
# non-finite iterate, a Jacobian that cannot be factorised at an iterate) is taken again from
# its start in sub-steps of half its length, each halved again where it fails, at most
# SUBSTEP_HALVINGS times in a grid step (the smallest sub-step h / 1024), before the failure
# is the run's; a sub-step that would leave less than SUBSTEP_MERGE of a sub-step before the
# grid point goes to the grid point
# (the numbers: tolerances.py)
# event location (solver.py's _Run._to_grid is the reference, and the reasons): the snap,
# relative to the step and in roundings of the time; the located crossings that fire nothing in
# one step at most
EVENT_SNAP = 1e-9
EVENT_ROUNDING = 16 * 2.220446049250313e-16
EVENT_MISSES = 4
# failure (Records): time [s], relation (row), size (residual norm, or correction in
# tolerances), iterations (or refinements), place (column), 1.0 when a derivative is not a
# number (SINGULAR), the halvings of the grid step in which it failed and the length [s] of
# the (sub-)step that failed
F_TIME, F_ROW, F_SIZE, F_ITERATIONS, F_PLACE, F_NONFINITE = 0, 1, 2, 3, 4, 5
F_HALVINGS, F_SUBSTEP = 6, 7
F_LEN = 8


class Failure(NamedTuple):
    """The failure account of Records.failure, by name (for the caller's messages)."""

    time: float
    row: int
    size: float
    iterations: int
    place: int
    nonfinite: bool
    halvings: int = 0     # how often the failing grid step was halved (sub-steps)
    substep: float = 0.0  # [s] the length of the step or sub-step that failed


def failure(records: Records) -> Failure:
    """The account of the failure the last call reported (see KernelStatus)."""
    f = records.failure
    return Failure(float(f[F_TIME]), int(f[F_ROW]), float(f[F_SIZE]), int(f[F_ITERATIONS]),
                   int(f[F_PLACE]), bool(f[F_NONFINITE] > 0.5), int(f[F_HALVINGS]),
                   float(f[F_SUBSTEP]))


# first-class function arguments are what let one compiled kernel serve every net
warnings.filterwarnings("ignore", category=NumbaExperimentalFeatureWarning)

_f64 = types.float64
_i64 = types.int64
_b = types.boolean
_v = _f64[::1]
_iv = _i64[::1]
_bv = _b[::1]
_m = _f64[:, ::1]
_im = _i64[:, ::1]
# the net's generated functions, native code from eleves_cir.codegen.llvm: f(x address, t, out
# address) computes out[k] = expr_k(x, t)
_fn = NATIVE_FUNCTION_TYPE


def _group(cls, *tys):
    """numba's type of a NamedTuple of these field types: the one numba.typeof gives an
    instance (a tuple of equal types is a NamedUniTuple), so that a call finds the signature."""
    assert len(tys) == len(cls._fields), cls
    return types.BaseTuple.from_types(list(tys), cls)


MODEL_TYPE = _group(Model, _fn, _fn, _fn, _fn, _fn)
GENERATED_TYPE = _group(GeneratedLU, _fn, _fn, _iv, _iv)
PATTERN_TYPE = _group(Pattern, _bv, _iv, _iv, _v, _iv, _iv, _v, _iv, _iv, _iv, _iv, _iv, _bv)
EVENTS_TYPE = _group(Events, _iv, _iv, _iv, _iv)
OPTIONS_TYPE = _group(Options, _f64, _f64, _i64, _i64, _i64, _i64, _i64, _f64)
SPAN_TYPE = _group(Span, _f64, _f64, _i64, _i64, _i64, _b, _b)
SLOTS_TYPE = _group(Slots, _m, _im, _im, _im, _im, _m, _im, _bv, _m, _bv)
CARRIED_TYPE = _group(Carried, _v, _v, _iv, _v, _iv)
RECORDS_TYPE = _group(Records, _v, _m, _iv, _v, _v)
# (status, last global step done, samples written)
KERNEL_SIGNATURE = types.UniTuple(_i64, 3)(
    MODEL_TYPE, GENERATED_TYPE, PATTERN_TYPE, EVENTS_TYPE, OPTIONS_TYPE, SPAN_TYPE, SLOTS_TYPE,
    CARRIED_TYPE, RECORDS_TYPE)


@numba.njit(cache=True, error_model="numpy")
def _pivot_rows(J, perm):
    """Dense LU of J (destroyed) with partial pivoting, for its row order only: perm[i] is the
    row of J that becomes row i of P·J. False if J is singular.

    Singularity is judged per column (a pivot lost to cancellation against its own column's
    size), so variables of very different units do not hide or fake a singular matrix."""
    n = J.shape[0]
    colmax = np.zeros(n)
    for i in range(n):
        perm[i] = i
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
        if big <= 1e-13 * colmax[k] or big == 0.0:
            return False
        if p != k:
            for j in range(n):
                tmp = J[k, j]
                J[k, j] = J[p, j]
                J[p, j] = tmp
            tmp2 = perm[k]
            perm[k] = perm[p]
            perm[p] = tmp2
        inv = 1.0 / J[k, k]
        for i in range(k + 1, n):
            l = J[i, k]
            if l != 0.0:
                l = l * inv
                J[i, k] = l
                for j in range(k + 1, n):
                    J[i, j] -= l * J[k, j]
    return True


@numba.njit(cache=True, error_model="numpy")
def _pow2_inverse(a):
    """The power of two p with p·a in [1/2, 1) (1.0 for 0, inf or NaN): an exact scale."""
    if not (a > 0.0) or not np.isfinite(a):
        return 1.0
    _, e = math.frexp(a)
    return math.ldexp(1.0, -e)


@numba.njit(cache=True, error_model="numpy")
def _equilibrate(J, rs, cs):
    """Row scales rs, then column scales cs of the row-scaled J, powers of two that bring each
    row's, then each column's, largest entry into [1/2, 1) (J itself is left as it is)."""
    n = J.shape[0]
    for i in range(n):
        big = 0.0
        for j in range(n):
            a = abs(J[i, j])
            if a > big:
                big = a
        rs[i] = _pow2_inverse(big)
    for j in range(n):
        big = 0.0
        for i in range(n):
            a = abs(J[i, j]) * rs[i]
            if a > big:
                big = a
        cs[j] = _pow2_inverse(big)


@numba.njit(cache=True, error_model="numpy")
def _growth(LU, perm, rs, cs):
    """The largest entry of the factor U of P·J (in LU, as _pivot_rows leaves it) on the
    equilibrated scale: rs of the row it came from (perm), cs of its column. The equilibrated J
    has entries of at most 1: this is the growth factor of the factorisation on that scale."""
    n = LU.shape[0]
    g = 0.0
    for i in range(n):
        r = rs[perm[i]]
        for j in range(i, n):
            a = abs(LU[i, j]) * r * cs[j]
            if a > g:
                g = a
    return g


@numba.njit(cache=True, error_model="numpy")
def _equilibrated_order(J, perm):
    """Row order of J by _pivot_rows, and whether it is the equilibrated one (J is destroyed).
    Returns (ok, scaled, growth).

    The order is first found as ever, on J itself. Only when that fails (a pivot lost against
    its column) or its factors grow beyond GROWTH_MAX on the equilibrated scale is it found
    again on J with each row scaled by a power of two (scaled partial pivoting: a switch's row
    Roff·i - v = 0, with Roff = 1e15, no longer becomes the pivot of the voltage it only meets
    with a 1), kept when it succeeds with less growth. Powers of two are exact: the factors of
    a given order are the same numbers, scaled or not; only the order can change."""
    n = J.shape[0]
    # (work space of its own: allocated once per new row order, which is rare, rather than
    # passed down through every refresh)
    Jc = J.copy()
    rs = np.zeros(n)
    cs = np.zeros(n)
    pv2 = np.zeros(n, np.int64)
    _equilibrate(Jc, rs, cs)
    ok = _pivot_rows(J, perm)
    g = _growth(J, perm, rs, cs) if ok else np.inf
    if ok and g <= GROWTH_MAX:
        return True, False, g
    for i in range(n):
        for j in range(n):
            Jc[i, j] *= rs[i]
    ok2 = _pivot_rows(Jc, pv2)
    if ok2:
        g2 = 0.0
        for i in range(n):
            for j in range(i, n):
                a = abs(Jc[i, j]) * cs[j]
                if a > g2:
                    g2 = a
        if not ok or g2 < g:
            for i in range(n):
                perm[i] = pv2[i]
            return True, True, g2
    return ok, False, g


@numba.njit(cache=True, error_model="numpy")
def _scaled_pivots_ok(slot, perm, act, alpha, mode_init, pat, jbuf, w, colmax, sl, small):
    """_refactor's pivot check on the row-equilibrated matrix (a slot in the equilibrated row
    order): each pivot of U, scaled by its row's power of two, against small times the largest
    scaled entry of its column. The factors are _refactor's; only the verdict differs."""
    n = perm.shape[0]
    c = sl.LUc[slot]
    lp = sl.Lptr[slot]
    rs = np.zeros(n)
    for j in range(n):
        colmax[j] = 0.0
    for i in range(n):
        _scatter_row(act[perm[i]], w, alpha, mode_init, pat, jbuf, False)
        big = abs(w[i])
        for p in range(lp[i], lp[i + 1]):
            a = abs(w[c[p]])
            if a > big:
                big = a
        r = _pow2_inverse(big)
        rs[i] = r
        a = abs(w[i]) * r
        if a > colmax[i]:
            colmax[i] = a
        w[i] = 0.0
        for p in range(lp[i], lp[i + 1]):
            cc = c[p]
            a = abs(w[cc]) * r
            if a > colmax[cc]:
                colmax[cc] = a
            w[cc] = 0.0
    d = sl.dinv[slot]
    for i in range(n):
        if not (rs[i] > small * colmax[i] * abs(d[i])):
            return False
    return True


@numba.njit(cache=True, error_model="numpy", inline="always")
def _scatter_row(r, w, alpha, mode_init, pat, jbuf, pattern):
    """Add row r of the Jacobian into the dense work row w (pattern: 1.0 at each structural entry,
    whatever its value, for the symbolic factorisation)."""
    is_state, Gp, Gc, Gv, Dp, Dc, Dv, jp, jc = (pat.is_state, pat.Gp, pat.Gc, pat.Gv, pat.Dp, pat.Dc,
                                                pat.Dv, pat.jp, pat.jc)
    for q in range(Gp[r], Gp[r + 1]):
        c = Gc[q]
        if not (mode_init and is_state[c]):
            w[c] += 1.0 if pattern else Gv[q]
    for q in range(Dp[r], Dp[r + 1]):
        w[Dc[q]] += 1.0 if pattern else (Dv[q] if mode_init else alpha * Dv[q])
    for q in range(jp[r], jp[r + 1]):
        c = jc[q]
        if not (mode_init and is_state[c]):
            w[c] += 1.0 if pattern else jbuf[q]


@numba.njit(cache=True, error_model="numpy")
def _symbolic(slot, perm, act, alpha, mode_init, pat, jbuf, w, sl):
    """The non-zero pattern of the L and U factors of P·J without further pivoting, from the
    structural pattern of J (every entry that can be non-zero: a clamp() whose slope is 0 now may
    not be later). Row-compressed per row i: L columns ascending, then U columns ascending."""
    LUc, Lptr, Uptr = sl.LUc, sl.Lptr, sl.Uptr
    n = perm.shape[0]
    q = 0
    for i in range(n):
        for j in range(n):
            w[j] = 0.0
        _scatter_row(act[perm[i]], w, alpha, mode_init, pat, jbuf, True)
        w[i] = 1.0
        Lptr[slot, i] = q  # (also the end of row i - 1, read below)
        # fill: row k < i of U (already final) adds its columns to row i where L(i, k) != 0;
        # ascending k reaches the fill-in created on the way
        for k in range(i):
            if w[k] != 0.0:
                for p in range(Uptr[slot, k], Lptr[slot, k + 1]):
                    w[LUc[slot, p]] = 1.0
        for j in range(i):
            if w[j] != 0.0:
                LUc[slot, q] = j
                q += 1
        Uptr[slot, i] = q
        for j in range(i + 1, n):
            if w[j] != 0.0:
                LUc[slot, q] = j
                q += 1
    Lptr[slot, n] = q
    for j in range(n):
        w[j] = 0.0


@numba.njit(cache=True, error_model="numpy", inline="always")
def _factors(sl, slot):
    """The factors of slot, as the factorisation and the solves read them: values, columns,
    L's and U's row pointers (row i: L at lp[i]..up[i], U at up[i]..lp[i + 1]), 1 / U's
    diagonal, row order (views; inlined, the same loads as written out)."""
    return sl.LUv[slot], sl.LUc[slot], sl.Lptr[slot], sl.Uptr[slot], sl.dinv[slot], sl.perm[slot]


@numba.njit(cache=True, error_model="numpy")
def _refactor(slot, perm, act, alpha, mode_init, pat, jbuf, w, colmax, sl, small):
    """Numeric LU of P·J into the slot's fixed pattern (row by row, no pivoting): O(flops of the
    sparse factors), not O(n³); the diagonal of U is kept inverted (dinv). False if a pivot is
    below ``small`` times its column's largest entry: the row order found for an earlier
    Jacobian no longer suits this one, and the caller pivots anew."""
    n = perm.shape[0]
    v, c, lp, up, di, _ = _factors(sl, slot)
    for j in range(n):
        colmax[j] = 0.0
    ok = True
    for i in range(n):
        _scatter_row(act[perm[i]], w, alpha, mode_init, pat, jbuf, False)
        a = abs(w[i])
        if a > colmax[i]:
            colmax[i] = a
        for p in range(lp[i], lp[i + 1]):
            cc = c[p]
            a = abs(w[cc])
            if a > colmax[cc]:
                colmax[cc] = a
        for p in range(lp[i], up[i]):
            k = c[p]
            lv = w[k] * di[k]
            v[p] = lv
            w[k] = 0.0
            if lv != 0.0:
                for p2 in range(up[k], lp[k + 1]):
                    w[c[p2]] -= lv * v[p2]
        for p in range(up[i], lp[i + 1]):
            cc = c[p]
            v[p] = w[cc]
            w[cc] = 0.0
        d = w[i]
        w[i] = 0.0
        if d == 0.0 or not np.isfinite(d):
            ok = False
            d = 1.0
        di[i] = 1.0 / d
    if not ok:
        return False
    for i in range(n):
        if not (1.0 > small * colmax[i] * abs(di[i])):
            return False
    return True


@numba.njit(cache=True, error_model="numpy")
def _singular_info(J, act, failure):
    """After a failed factorisation: name a non-finite entry of J (row, column) if there is one."""
    n = J.shape[0]
    failure[F_NONFINITE] = 0.0
    for i in range(n):
        for j in range(n):
            if not np.isfinite(J[i, j]):
                failure[F_ROW] = act[i]
                failure[F_PLACE] = j
                failure[F_NONFINITE] = 1.0
                return


@numba.njit(cache=True, error_model="numpy")
def _solve_slot(slot, sl, b, tmp):
    """Solve with the factors of slot, in place on b (tmp: a work vector; d holds 1 / U's
    diagonal)."""
    n = b.shape[0]
    v, c, lp, up, d, pr = _factors(sl, slot)
    for i in range(n):
        tmp[i] = b[pr[i]]
    for i in range(n):
        s = tmp[i]
        for q in range(lp[i], up[i]):
            s -= v[q] * tmp[c[q]]
        tmp[i] = s
    for i in range(n - 1, -1, -1):
        s = tmp[i]
        for q in range(up[i], lp[i + 1]):
            s -= v[q] * tmp[c[q]]
        tmp[i] = s * d[i]
    for i in range(n):
        b[i] = tmp[i]


@numba.njit(cache=True, error_model="numpy")
def _solve_slot_t(slot, sl, gen, b, tmp):
    """Solve J^T·y = b with the factors of slot (P·J = L·U), in place on b: b indexed by place,
    y by active relation (b = e_j gives row j of J^-1). gen: the slot's factors are the generated
    code's, which keeps 1 / U's diagonal after the values."""
    n = b.shape[0]
    v, c, lp, up, _, pr = _factors(sl, slot)
    dinv = sl.dinv
    nnz = lp[n]
    for i in range(n):
        tmp[i] = b[i]
    for i in range(n):  # U^T·w = b, U's rows scattered
        w = tmp[i] * (v[nnz + i] if gen else dinv[slot, i])
        tmp[i] = w
        for q in range(up[i], lp[i + 1]):
            tmp[c[q]] -= v[q] * w
    for i in range(n - 1, -1, -1):  # L^T·u = w, unit diagonal
        u = tmp[i]
        for q in range(lp[i], up[i]):
            tmp[c[q]] -= v[q] * u
    for i in range(n):
        b[pr[i]] = tmp[i]


@numba.njit(cache=True, error_model="numpy")
def _select(marking, pat, act, actpos):
    """Active rows of a marking into act (positions in actpos); returns their count."""
    row_mode_ptr, row_mode_idx = pat.row_mode_ptr, pat.row_mode_idx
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
def _residual(f_nl, z, xx, t, alpha, mode_init, pat, act, fbuf, sbuf, hist, F):
    """Minus the residual over the active rows, F = -(G·xx + D·z' + f(xx, t) - s(t)), with
    z' = z (init: derivatives) or alpha·z - hist (a step). fbuf's rows without a nonlinear part
    stay zero: f_nl writes the same rows at every call."""
    Gp, Gc, Gv, Dp, Dc, Dv = pat.Gp, pat.Gc, pat.Gv, pat.Dp, pat.Dc, pat.Dv
    n = act.shape[0]
    f_nl(xx.ctypes.data, t, fbuf.ctypes.data)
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
        F[k] = sbuf[r] - acc - fbuf[r]


@numba.njit(cache=True, error_model="numpy")
def _jacobian(alpha, mode_init, pat, act, actpos, jbuf, J):
    """d F / d z, dense, from the values jbuf of the nonlinear parts' derivatives (initialisation:
    state columns are the derivatives' D)."""
    is_state, Gp, Gc, Gv, Dp, Dc, Dv = pat.is_state, pat.Gp, pat.Gc, pat.Gv, pat.Dp, pat.Dc, pat.Dv
    jr, jc = pat.jr, pat.jc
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
        for q in range(jr.shape[0]):
            k = actpos[jr[q]]
            if k >= 0:
                c = jc[q]
                if not (mode_init and is_state[c]):
                    J[k, c] += jbuf[q]


@numba.njit(cache=True, error_model="numpy")
def _refresh(f_jac, glu, pat, sl, z, x, t, alpha, kind, act, actpos, jbuf, J, xx, slot, marking,
             stats, failure, w, colmax, pvec, repivot, gen_here):
    """Jacobian at the current point, factorised into slot (recorded for this marking and step
    kind); False if it is singular or not finite (failure then says where).

    A slot that already holds this marking and step kind keeps its row order and the pattern
    of its factors: only the numbers are factorised again (sparse, cheap), by the generated
    code of that pattern when the slot has it (slot_gen). A new slot, a row order that no
    longer gives good pivots, or ``repivot`` take a dense LU with partial pivoting for a new row
    order, then the pattern of the factors in that order; when that order is the generated
    code's (glu.perm, for the active rows of this marking: gen_here), the slot takes the
    generated code from then on. The generated code does the same operations in the same order
    as :func:`_refactor`: the numbers do not depend on which of the two ran.

    The row order is found by :func:`_equilibrated_order`: as ever, unless that order's factors
    grow too much on the equilibrated scale; slot_flag records per slot 0.0 (as ever), 1.0 (the
    equilibrated order: its pivots are judged by :func:`_scaled_pivots_ok`, never by generated
    code, and its solves are refined) or 2.0 (the order as ever, grown beyond GROWTH_VERIFY: the
    solves of a linear net refined)."""
    mode_init = kind == 0
    slot_mark, slot_used, slot_gen, slot_flag = sl.mark, sl.used, sl.gen, sl.rates[2]
    LUv, Lptr, perm, dinv = sl.LUv, sl.Lptr, sl.perm, sl.dinv
    _point(z, x, mode_init, pat.is_state, xx)
    if pat.jr.shape[0] > 0:
        f_jac(xx.ctypes.data, t, jbuf.ctypes.data)
    stats[ST_FACTORISATIONS] += 1
    nm = marking.shape[0]
    same = slot_used[slot] and slot_mark[slot, nm] == kind
    if same:
        for i in range(nm):
            if slot_mark[slot, i] != marking[i]:
                same = False
                break
    finite = True
    for q in range(jbuf.shape[0]):
        if not np.isfinite(jbuf[q]):
            finite = False
    scaled = same and slot_flag[slot] == 1.0
    if same and finite and not repivot:
        if slot_gen[slot] and not scaled:
            # out: the factors' values, then 1 / U's diagonal, then 1.0 if the pivots are good
            glu.f_fac(jbuf.ctypes.data, alpha, LUv[slot].ctypes.data)
            if LUv[slot, Lptr[slot, perm.shape[1]] + perm.shape[1]] == 1.0:
                return True
        elif scaled:
            slot_gen[slot] = False
            if (_refactor(slot, perm[slot], act, alpha, mode_init, pat, jbuf, w, colmax, sl, 0.0)
                    and _scaled_pivots_ok(slot, perm[slot], act, alpha, mode_init, pat, jbuf, w,
                                          colmax, sl, 1e-9)):
                return True
        elif _refactor(slot, perm[slot], act, alpha, mode_init, pat, jbuf, w, colmax, sl, 1e-9):
            return True
    slot_gen[slot] = False
    _jacobian(alpha, mode_init, pat, act, actpos, jbuf, J)
    _singular_info(J, act, failure)
    if failure[F_NONFINITE] > 0.5:
        failure[F_TIME] = t
        return False
    ok, scaled, growth = _equilibrated_order(J, pvec)
    if not ok:
        failure[F_TIME] = t
        return False
    for i in range(pvec.shape[0]):
        perm[slot, i] = pvec[i]
    _symbolic(slot, pvec, act, alpha, mode_init, pat, jbuf, w, sl)
    # the pivots of the dense LU of this same matrix: only rounding tells the two apart
    if scaled:
        good = (_refactor(slot, pvec, act, alpha, mode_init, pat, jbuf, w, colmax, sl, 0.0)
                and _scaled_pivots_ok(slot, pvec, act, alpha, mode_init, pat, jbuf, w, colmax, sl,
                                      1e-13))
    else:
        good = _refactor(slot, pvec, act, alpha, mode_init, pat, jbuf, w, colmax, sl, 1e-13)
    if not good:
        failure[F_TIME] = t
        return False
    slot_flag[slot] = 1.0 if scaled else (2.0 if growth > GROWTH_VERIFY else 0.0)
    for i in range(nm):
        slot_mark[slot, i] = marking[i]
    slot_mark[slot, nm] = kind
    slot_used[slot] = True
    n = pvec.shape[0]
    if gen_here and not mode_init and not scaled and _same_ints(pvec, glu.perm):
        # the generated solve reads 1 / U's diagonal after the factors' values
        nnz = Lptr[slot, n]
        for i in range(n):
            LUv[slot, nnz + i] = dinv[slot, i]
        slot_gen[slot] = True
    return True


@numba.njit(cache=True, error_model="numpy")
def _same_ints(a, b):
    """Whether two integer arrays are equal (the generated LU applies to a slot whose active
    rows and row order are its own; an empty gen_act is no generated LU)."""
    if a.shape[0] != b.shape[0]:
        return False
    for k in range(a.shape[0]):
        if a[k] != b[k]:
            return False
    return True


@numba.njit(cache=True, error_model="numpy")
def _refinement(z, x, F, t, alpha, mode_init, pat, act, sbuf, hist, atol, rtol, slot, sl, gen, bound,
                resv, tmp, last, vinfo):
    """One check of iterative refinement: F holds the correction of the point z from its
    residual (solved with the slot's factors). 0: the point stands as it is, to the bit (each
    correction within its tolerance, or within the error that the rounding of the relations'
    terms leaves in its place, |row j of J^-1|·(NOISE·terms), LAPACK's first-order bound, row j
    from a transposed solve: as well as double precision can; the ground current, a micro-ampere
    sum of kilo-ampere currents, is known to their rounding only); 1: the correction is applied
    to z (to be checked again); 2: it does not settle (last: no more corrections allowed).
    vinfo: the size of the correction in those units, and its place."""
    n = z.shape[0]
    size = 0.0
    worst = 0
    for j in range(n):
        e = abs(F[j]) / (atol + rtol * abs(z[j]))
        if not (e <= size):
            size = e
            worst = j
    if size > 1.0:
        _terms(z, x, alpha, mode_init, pat, act, sbuf, hist, bound)
        size = 0.0
        for j in range(n):
            tol = atol + rtol * abs(z[j])
            if abs(F[j]) <= tol:
                continue
            for k in range(n):
                resv[k] = 0.0
            resv[j] = 1.0
            _solve_slot_t(slot, sl, gen, resv, tmp)
            floor = 0.0
            for k in range(n):
                floor += abs(resv[k]) * bound[k]
            e = abs(F[j]) / max(tol, NOISE * floor)
            if not (e <= size):
                size = e
                worst = j
            if not (size <= 1.0):
                break  # one place beyond is enough to refine
    vinfo[0] = size
    vinfo[1] = worst
    if size <= 1.0:
        return 0
    if last or not np.isfinite(size):
        return 2
    # (a refinement is not a Newton iteration: the caller does not count it in the stats, so that
    # the counts of a linear net do not depend on the rounding of its factors)
    for j in range(n):
        z[j] += F[j]
    return 1


@numba.njit(cache=True, error_model="numpy")
def _terms(z, x, alpha, mode_init, pat, act, sbuf, hist, out):
    """Per active linear relation k, the size of its terms at z: |G|·|x| + |D|·|x'| + |s| +
    |history| (a step, x = z and x' = alpha·z - history; an initialisation, the held states of x
    and the derivatives z). Their rounding is what no solve can remove."""
    is_state, Gp, Gc, Gv, Dp, Dc, Dv = pat.is_state, pat.Gp, pat.Gc, pat.Gv, pat.Dp, pat.Dc, pat.Dv
    for k in range(act.shape[0]):
        r = act[k]
        terms = abs(sbuf[r])
        if not mode_init:
            terms += abs(hist[k])
        for q in range(Gp[r], Gp[r + 1]):
            c = Gc[q]
            terms += abs(Gv[q] * (x[c] if (mode_init and is_state[c]) else z[c]))
        for q in range(Dp[r], Dp[r + 1]):
            terms += abs(Dv[q] * z[Dc[q]]) * (1.0 if mode_init else alpha)
        out[k] = terms


@numba.njit(cache=True, error_model="numpy")
def _backward_error(z, x, t, alpha, mode_init, pat, act, f_nl, fbuf, sbuf, hist, F, xx, where):
    """The componentwise backward error of z: the largest residual of a relation relative to the
    size of its terms (|G|·|x| + |D|·|x'| + |f| + |s| + |history|), and in where[0] the position
    (in act) of that relation. F is work space (the residual)."""
    Gp, Gc, Gv, Dp, Dc, Dv = pat.Gp, pat.Gc, pat.Gv, pat.Dp, pat.Dc, pat.Dv
    _point(z, x, mode_init, pat.is_state, xx)
    _residual(f_nl, z, xx, t, alpha, mode_init, pat, act, fbuf, sbuf, hist, F)
    worst = 0
    big = -1.0
    for k in range(act.shape[0]):
        r = act[k]
        sc = abs(sbuf[r]) + abs(fbuf[r])
        if not mode_init:
            sc += abs(hist[k])
        for q in range(Gp[r], Gp[r + 1]):
            sc += abs(Gv[q] * xx[Gc[q]])
        for q in range(Dp[r], Dp[r + 1]):
            sc += abs(Dv[q] * z[Dc[q]]) * (1.0 if mode_init else alpha)
        e = abs(F[k]) / sc if sc > 0.0 else abs(F[k])
        if not (e <= big):
            big = e
            worst = k
    where[0] = worst
    return big


@numba.njit(cache=True, error_model="numpy")
def _residual_within(z, x, t, alpha, mode_init, pat, act, actpos, jbuf, f_nl, fbuf, sbuf, hist, F, xx,
                     atol, rtol, bound):
    """Whether the residual at z is, relation by relation, within what a point within the
    tolerance of the solution leaves: |F_k| <= sum_j |dF_k/dz_j|·tol_j plus the rounding of the
    relation's terms (the derivatives of the nonlinear parts as last evaluated, in jbuf).
    Overwrites F."""
    is_state, Gp, Gc, Gv, Dp, Dc, Dv = pat.is_state, pat.Gp, pat.Gc, pat.Gv, pat.Dp, pat.Dc, pat.Dv
    jr, jc = pat.jr, pat.jc
    n = act.shape[0]
    _point(z, x, mode_init, is_state, xx)
    _residual(f_nl, z, xx, t, alpha, mode_init, pat, act, fbuf, sbuf, hist, F)
    for k in range(n):
        r = act[k]
        b = 0.0
        terms = abs(sbuf[r]) + abs(fbuf[r])
        if not mode_init:
            terms += abs(hist[k])
        for q in range(Gp[r], Gp[r + 1]):
            c = Gc[q]
            terms += abs(Gv[q] * xx[c])
            if not (mode_init and is_state[c]):
                b += abs(Gv[q]) * (atol + rtol * abs(z[c]))
        for q in range(Dp[r], Dp[r + 1]):
            c = Dc[q]
            coef = Dv[q] if mode_init else alpha * Dv[q]
            terms += abs(coef * z[c])
            b += abs(coef) * (atol + rtol * abs(z[c]))
        bound[k] = b + 1e-15 * terms
    for q in range(jr.shape[0]):
        k = actpos[jr[q]]
        if k >= 0:
            c = jc[q]
            if not (mode_init and is_state[c]):
                bound[k] += abs(jbuf[q]) * (atol + rtol * abs(z[c]))
    for k in range(n):
        if not (abs(F[k]) <= bound[k]):
            return False
    return True


@numba.njit(cache=True, error_model="numpy", inline="always")
def _cache_refreshed(cache_slot, cache_ver, slot, kind, mver):
    """After slot was factorised for the current marking and kind: what pointed at it for
    another kind is stale, and it is the current slot of this kind."""
    for k in range(cache_slot.shape[0]):
        if cache_slot[k] == slot:
            cache_ver[k] = -1
    cache_slot[kind] = slot
    cache_ver[kind] = mver


@numba.njit(cache=True, error_model="numpy")
def _forget(sl, slot, cache_slot, cache_ver):
    """A slot whose refresh failed (its factors may be half overwritten): no longer used, and
    no step kind's current slot."""
    sl.used[slot] = False
    for k in range(cache_slot.shape[0]):
        if cache_slot[k] == slot:
            cache_ver[k] = -1


@numba.njit(cache=True, error_model="numpy")
def _enabled_true(f_guard, x, t, marking, ev_in_ptr, ev_in_idx, gbuf, cand):
    """cand[e]: event e is enabled by the marking and its guard is true at (x, t); whether any
    is."""
    f_guard(x.ctypes.data, t, gbuf.ctypes.data)
    anyc = False
    for e in range(cand.shape[0]):
        c = gbuf[e] != 0.0
        if c:
            for q in range(ev_in_ptr[e], ev_in_ptr[e + 1]):
                if marking[ev_in_idx[q]] <= 0:
                    c = False
        cand[e] = c
        anyc = anyc or c
    return anyc


@numba.njit(cache=True, error_model="numpy")
def _interpolant(xa, xda, xb, xdb, ta, tb, t, is_state, xm):
    """xm: the step's interpolant at t (solver.py's _Run._interpolant): the states on the cubic
    Hermite of their values and derivatives at both ends, the other places on the chord."""
    H = tb - ta
    u = (t - ta) / H
    h01 = u * u * (3.0 - 2.0 * u)
    w = H * u * (1.0 - u)
    for j in range(xa.shape[0]):
        d = xb[j] - xa[j]
        if is_state[j]:
            xm[j] = xa[j] + h01 * d + w * ((1.0 - u) * xda[j] - u * xdb[j])
        else:
            xm[j] = xa[j] + u * d


@numba.njit(cache=True, error_model="numpy")
def _locate(f_guard, xa, xda, xb, xdb, ta, tb, is_state, cand, gbuf, xm):
    """The first instant of (ta, tb] at which a guard of cand is true on the step's
    interpolant, by bisection down to adjacent floats (solver.py's _Run._locate)."""
    lo = ta
    hi = tb
    while True:
        mid = lo + 0.5 * (hi - lo)
        if not (lo < mid and mid < hi):
            break
        _interpolant(xa, xda, xb, xdb, ta, tb, mid, is_state, xm)
        f_guard(xm.ctypes.data, mid, gbuf.ctypes.data)
        now = False
        for e in range(cand.shape[0]):
            if cand[e] and gbuf[e] != 0.0:
                now = True
        if now:
            hi = mid
        else:
            lo = mid
    return hi


@numba.njit(cache=True, error_model="numpy")
def _snap(t, href):
    """How far after t the guards are evaluated in a firing round (their right limit), and
    within what an event's instant counts as a computed point's (solver.py's _Run._snap)."""
    return max(EVENT_SNAP * href, EVENT_ROUNDING * abs(t))


@numba.njit(cache=True, error_model="numpy")
def _substep_end(t, sub_h, t_grid):
    """The end of the sub-step of length sub_h [s] from t [s]: the grid point t_grid when less
    than SUBSTEP_MERGE of a sub-step would be left before it."""
    te = t + sub_h
    if te >= t_grid - SUBSTEP_MERGE * sub_h:
        return t_grid
    return te


@numba.njit(KERNEL_SIGNATURE, cache=True, error_model="numpy")
def kernel(model, glu, pat, events, opts, span, sl, carried, records):
    """Run steps span.step0+1 .. span.step0+span.nsteps (after a consistent initialisation if
    span.do_init).  The arguments are the groups above: :class:`Model`, :class:`GeneratedLU`,
    :class:`Pattern`, :class:`Events`, :class:`Options`, :class:`Span`, :class:`Slots`,
    :class:`Carried`, :class:`Records`.

    Returns (status, last global step done, samples written so far): status a
    :class:`KernelStatus`, with records.failure its account (indices F_*).  The slots and
    carried (the point, the marking, the last two points, kstate: the choices made, the damped
    steps still due, the samples written) are kept from one call to the next, so that a run cut
    into chunks takes the same steps as one made in a single call.

    glu is the generated sparse LU and solve for one row order of the active rows, in a
    trapezoidal or Euler step; a slot whose row order is that one uses them.
    records.stats counts (indices ST_*) Newton iterations, factorisations, firings, Jacobian
    refreshes, instants located within a step, part steps, sub-stepped grid steps and their
    sub-steps (a step whose Newton fails: SUBSTEP_HALVINGS). With opts.locate, a guard that turns
    true within a step fires at its instant (:meth:`eleves_cir.stepping.solver._Run._to_grid`
    is the reference): located on the step's interpolant, fired at the interpolant's point
    there, then the rest of the step (step kind 3, solved in increments from its start).
    """
    # the groups' fields under the names the loop reads (the same loads as separate arguments)
    f_src, f_nl, f_jac, f_guard, f_res = model.f_src, model.f_nl, model.f_jac, model.f_guard, model.f_res
    f_sol, gen_act = glu.f_sol, glu.act
    is_state, has_nl = pat.is_state, pat.has_nl
    Gp, Dp, Dc, Dv, jr = pat.Gp, pat.Dp, pat.Dc, pat.Dv, pat.jr
    ev_in_ptr, ev_in_idx = events.in_ptr, events.in_idx
    ev_out_ptr, ev_out_idx = events.out_ptr, events.out_idx
    rtol, atol, max_newton, max_firings = opts.rtol, opts.atol, opts.max_newton, opts.max_firings
    damp_steps, every = opts.damp_steps, opts.every
    locate_opt, href_opt = opts.locate, opts.href
    h, tstart, step0, nsteps, nsteps_total = span.h, span.tstart, span.step0, span.nsteps, span.nsteps_total
    do_init, predict = span.do_init, span.predict
    LUv, slot_mark, slot_used, slot_rates, slot_gen = sl.LUv, sl.mark, sl.used, sl.rates, sl.gen
    x, xd, marking, xprev_in, kstate = carried.x, carried.xd, carried.marking, carried.xprev, carried.kstate
    rec_t, rec_x, fired_log = records.t, records.x, records.fired
    stats, failure = records.stats, records.failure
    n = x.shape[0]
    m = Gp.shape[0] - 1
    nm = marking.shape[0]
    ne = ev_in_ptr.shape[0] - 1
    act = np.zeros(n, np.int64)
    actpos = np.zeros(m, np.int64)
    fbuf = np.zeros(m)
    sbuf = np.zeros(m)
    rbuf = np.zeros(2 * m)  # f_res: per row, G·z + f(z, t), then D·z
    jbuf = np.zeros(jr.shape[0])
    gbuf = np.zeros(ne)
    J = np.zeros((n, n))
    F = np.zeros(n)
    hist = np.zeros(n)
    hist_b = np.zeros(n)  # a part step's: beta·D·xd (its residual is in increments from x)
    z = np.zeros(n)
    z0 = np.zeros(n)
    xprev = np.zeros(n)   # the point one step back
    xprev2 = np.zeros(n)  # two steps back
    have_prev = 0         # how many of them belong to the current stretch (no firing since)
    xx = np.zeros(n)
    xnew = np.zeros(n)
    nslots = LUv.shape[0]
    # False, but not a literal: numba compiles a second copy of a helper called with a literal
    # where another call passes a variable (4.5 s of the kernel's 12 s compile were such copies)
    never = nslots < 0
    pvec = np.zeros(n, np.int64)
    work = np.zeros(n)  # the factorisation's dense row (kept zero between uses)
    tmp = np.zeros(n)
    colmax = np.zeros(n)
    slot_rate = slot_rates[0]
    slot_first = slot_rates[1]
    slot_flag = slot_rates[2]  # per slot: 0 as ever, 1 equilibrated row order, 2 grown (_refresh)
    bound = np.zeros(n)        # _residual_within's and the refinement's work space
    resv = np.zeros(n)         # the refinement's row of the inverse
    vinfo = np.zeros(2)        # the refinement's last correction: size, place
    cache_slot = kstate[KS_CACHE_SLOT:KS_CACHE_SLOT + 4]
    cache_ver = kstate[KS_CACHE_VER:KS_CACHE_VER + 4]
    last_slot = kstate[KS_LAST_SLOT:KS_LAST_SLOT + 4]
    mver = kstate[KS_MVER]
    next_slot = kstate[KS_NEXT_SLOT]
    force_fresh = kstate[KS_FRESH] != 0
    plain_guess = kstate[KS_PLAIN] != 0  # this step again from the last point, not extrapolated
    k_act = _select(marking, pat, act, actpos)
    if k_act != n:
        failure[F_TIME] = tstart
        failure[F_ROW] = k_act
        return KernelStatus.ACTIVE_ROWS, 0, 0
    gen_here = _same_ints(act, gen_act)
    nl_active = False
    for k in range(n):
        if has_nl[act[k]]:
            nl_active = True
    krec = kstate[KS_RECORDS]
    damp = kstate[KS_DAMP]
    # event location: the point before the step just taken (xa, at t_a), the time of x (t_x),
    # the part step to take next (the rest of a step after a located firing, to t_next)
    locate = ne > 0 and locate_opt != 0
    href = href_opt if href_opt > 0.0 else h
    xa = np.zeros(n)
    xda = np.zeros(n)
    xm = np.zeros(n)
    xr = np.zeros(n)
    cand = np.zeros(ne, np.bool_)
    misses = 0
    t_a = 0.0
    t_next = 0.0
    sub = False
    at_located = False  # x is a located event's point (xr: the interpolant a snap after it)
    # sub-steps of a grid step whose Newton failed (SUBSTEP_HALVINGS): their length (0: none),
    # how often the grid step was halved
    sub_h = 0.0
    halvings = 0
    sub_end = 0.0  # the end of a sub-step cut by a located event
    if not do_init and predict:
        have_prev = kstate[KS_HAVE_PREV]
        for j in range(n):
            xprev[j] = xprev_in[j]
            xprev2[j] = xprev_in[n + j]
    status = KernelStatus.DONE
    fired_step = 0  # the firings of this step so far (rounds of firings and re-solves)
    step = step0
    t = tstart + step0 * h
    t_x = t
    phase = 0 if do_init else 1  # 0: consistent initialisation at t, then steps
    last = step0 + nsteps
    while True:
        if phase == 0:
            # consistent initialisation at t with the states held (x holds them)
            kind = 0
        elif sub:
            # the rest of grid step `step` after a located firing
            sub = False
            t = t_next
            kind = 3
        else:
            step += 1
            if step > last:
                break
            t = tstart + step * h
            kind = 2 if damp > 0 else 1
            misses = 0
        alpha = 0.0
        beta = 0.0
        if kind == 1:
            alpha = 2.0 / h
            beta = 1.0
        elif kind == 2:
            alpha = 1.0 / h
        elif kind == 3:
            if damp > 0:
                alpha = 1.0 / (t - t_x)
            else:
                alpha = 2.0 / (t - t_x)
                beta = 1.0
        for r in range(m):
            sbuf[r] = 0.0
        f_src(x.ctypes.data, t, sbuf.ctypes.data)
        # unknowns z: the new point (steps) or [state derivatives | algebraic places] (init)
        extrapolated = kind != 0 and kind != 3 and predict and not plain_guess
        if kind == 3 and sub_h > 0.0:
            # a sub-step after a failure: from the last point (an extrapolation is what may
            # have led Newton astray)
            for j in range(n):
                z[j] = x[j]
        elif kind == 3:
            # a part step: one Euler step of its length for the states
            for j in range(n):
                z[j] = x[j] + (t - t_x) * xd[j] if is_state[j] else x[j]
        else:
            for j in range(n):
                if kind == 0:
                    z[j] = 0.0 if is_state[j] else x[j]
                elif not extrapolated:
                    z[j] = x[j]
                elif have_prev >= 2:
                    # quadratic extrapolation through the last three points: the first guess one
                    # step ahead, off by O(h³) on a smooth stretch
                    z[j] = 3.0 * (x[j] - xprev[j]) + xprev2[j]
                elif have_prev == 1:
                    z[j] = 2.0 * x[j] - xprev[j]  # linear extrapolation
                elif is_state[j]:
                    # just after a consistent initialisation (t = 0 or a firing): one Euler step with
                    # the derivatives it solved; the algebraic places start where they are
                    z[j] = x[j] + h * xd[j]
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
        if kind == 3:
            for k in range(n):
                r = act[k]
                acc = 0.0
                for q in range(Dp[r], Dp[r + 1]):
                    acc += Dv[q] * xd[Dc[q]]
                hist_b[k] = beta * acc
        # the factorisation slot of this marking and step kind; without one, borrow the last
        # slot of this step kind as a chord approximation (a marking change often leaves the
        # matrix nearly the same), and factorise anew only if Newton then contracts slowly
        slot = -1
        if cache_ver[kind] == mver:
            slot = cache_slot[kind]  # the marking has not changed since this slot was found
        else:
            for s in range(nslots):
                if slot_used[s] and slot_mark[s, nm] == kind:
                    same = True
                    for i in range(nm):
                        if slot_mark[s, i] != marking[i]:
                            same = False
                            break
                    if same:
                        slot = s
                        cache_slot[kind] = s
                        cache_ver[kind] = mver
                        break
        exact = slot >= 0
        if slot < 0 and not force_fresh and last_slot[kind] >= 0 and slot_used[last_slot[kind]]:
            slot = last_slot[kind]
        fresh = False
        diverged = False  # a factorisation failed at this step's guess or iterate (sub-steps)
        first_init = kind == 0 and step == 0
        repivot = force_fresh  # a retry after a failed step also looks for a new row order
        # factors that contracted slowly at their last use are taken afresh at the first guess
        stale = exact and nl_active and kind != 0 and slot_rate[slot] > REFRESH_RATE
        if slot < 0 or force_fresh or (first_init and nl_active) or stale or kind == 3:
            if not exact:
                slot = next_slot
                next_slot = (next_slot + 1) % nslots
                slot_rate[slot] = -1.0  # a rate seen in another marking says nothing here
            if not _refresh(f_jac, glu, pat, sl, z, x, t, alpha, kind, act, actpos, jbuf, J, xx, slot,
                            marking, stats, failure, work, colmax, pvec, repivot, gen_here):
                if extrapolated:
                    # the extrapolated guess may leave the domain of the model (a current
                    # through zero into a log()): the step again from the last point
                    plain_guess = True
                    force_fresh = True
                    if phase != 0:
                        step -= 1
                    continue
                if phase == 0 or halvings >= SUBSTEP_HALVINGS:
                    status = KernelStatus.SINGULAR
                    break
                # a step's first guess (dense partial pivoting failed too: fresh factors would
                # not do better): no Newton, the sub-steps below
                diverged = True
                fresh = True
                _forget(sl, slot, cache_slot, cache_ver)
            else:
                fresh = True
                exact = True
                _cache_refreshed(cache_slot, cache_ver, slot, kind, mver)
        force_fresh = False
        last_slot[kind] = slot
        converged = False
        it = 0
        prev = 0.0
        for j in range(n):
            z0[j] = z[j]
        it_fresh = 0  # the iteration after which the factors were last refreshed
        retry_plain = False
        verify = False  # the point is a linear solve's, under refinement (see VERIFY_SIZE)
        refine = 0
        it_max = 0 if diverged else max_newton
        while it < it_max:
            it += 1
            if kind == 0:
                # (kind == 0 rather than the literal True: numba would compile a second copy of
                # each helper for a literal argument)
                _point(z, x, kind == 0, is_state, xx)
                _residual(f_nl, z, xx, t, alpha, kind == 0, pat, act, fbuf, sbuf, hist, F)
            else:
                # the step's residual from the generated code (the matrices' numbers inlined)
                f_res(z.ctypes.data, t, rbuf.ctypes.data)
                if kind == 3:
                    # a part step, in increments from x (it may be a few roundings of t long:
                    # alpha·D·z - alpha·D·x would leave alpha times the rounding of D·x)
                    for k in range(n):
                        r = act[k]
                        acc = 0.0
                        for q in range(Dp[r], Dp[r + 1]):
                            acc += Dv[q] * (z[Dc[q]] - x[Dc[q]])
                        F[k] = sbuf[r] + hist_b[k] - rbuf[r] - alpha * acc
                else:
                    for k in range(n):
                        r = act[k]
                        F[k] = sbuf[r] + hist[k] - rbuf[r] - alpha * rbuf[m + r]
            if slot_gen[slot]:
                f_sol(F.ctypes.data, 0.0, LUv[slot].ctypes.data)
            else:
                _solve_slot(slot, sl, F, tmp)
            if verify:
                # iterative refinement of a linear solve (_refinement)
                code = _refinement(z, x, F, t, alpha, kind == 0, pat, act, sbuf, hist, atol, rtol, slot,
                                   sl, slot_gen[slot], bound, resv, tmp, refine >= MAX_REFINE, vinfo)
                if code == 0:
                    converged = True
                    break
                if code == 2:
                    break  # does not settle (below)
                refine += 1
                continue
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
            stats[ST_NEWTON] += 1
            if not ok:
                break
            if not nl_active and exact:
                # a linear net with its own factorisation: one solve is exact, up to the rounding
                # of the residual at the first guess; checked when that may matter (VERIFY_SIZE)
                if size <= VERIFY_SIZE and slot_flag[slot] == 0.0:
                    converged = True
                    break
                verify = True
                continue
            # the contraction rate rho of the chord iteration: this step's own, measured over two
            # updates with the same factors, or at the first update the rate the slot showed when
            # it was last used (with a floor: a rate measured on a near-linear stretch must not
            # let a first update through on its own)
            if it > 1 and it - 1 > it_fresh:
                rho = size / prev
                if it == 2:
                    slot_rate[slot] = rho
                    slot_first[slot] = prev
            elif it == 1 and exact and slot_rate[slot] >= 0.0:
                # Newton's contraction grows with the size of the first update (quadratic
                # convergence): scaled up by it when it is larger than the one the rate was seen at
                rho = max(slot_rate[slot] * max(1.0, size / slot_first[slot]), RATE_FLOOR)
            else:
                rho = -1.0
            # an update within the tolerance ends Newton, unless the chord iteration's rate says
            # the error it leaves is not (rho / (1 - rho) * |update| > tol: a slow contraction)
            if size <= 1.0 and (rho < 0.0 or (rho < 1.0 and rho / (1.0 - rho) * size <= 1.0)):
                converged = True
                break
            # the error left after this update, |error| <= rho / (1 - rho) * |update| (as in IDA
            # and RADAU5), within the tolerance
            if (0.0 <= rho < 0.9 and size <= SIZE_CAP and rho / (1.0 - rho) * size <= 1.0
                    and not first_init and it > 1):
                converged = True
                break
            if it > 1:
                ratio = size / prev
                if 0.5 <= ratio <= 2.0 and size <= 10.0 and it - 1 > it_fresh and fresh:
                    converged = True  # no more contraction this close: the rounding floor
                    break
            # stale factors that will need many more updates at their rate (a kink of clamp()
            # or if() crossed since they were taken): fresh ones converge in about two
            slow = (it > 1 and not fresh and rho > 0.0
                    and math.log(size) > SLOW_UPDATES * -math.log(rho))
            if first_init or (it > 1 and size > 0.9 * prev) or it > 20 or slow:
                if (it > 1 and not first_init and not fresh
                        and (size > prev or (not exact and size * rtol > 0.5))):
                    # a stale Jacobian that diverges: start again from the step's first guess,
                    # with a Jacobian taken there (once: after that the Jacobian is fresh); with
                    # factors borrowed from another marking, updates as large as the values
                    # themselves are divergence too, however their sizes compare (relative to
                    # the values they blew up, they stay near 1 / rtol)
                    for j in range(n):
                        z[j] = z0[j]
                # the initialisation at t0 takes full Newton steps (its first guess may be poor); a
                # step's chord iteration that stalls refreshes the Jacobian at the current point,
                # in this marking's own slot
                if not exact:
                    slot = next_slot
                    next_slot = (next_slot + 1) % nslots
                    slot_rate[slot] = -1.0
                stats[ST_REFRESHES] += 1
                if not _refresh(f_jac, glu, pat, sl, z, x, t, alpha, kind, act, actpos, jbuf, J, xx,
                                slot, marking, stats, failure, work, colmax, pvec, never, gen_here):
                    if extrapolated:
                        retry_plain = True
                        break
                    if phase == 0 or halvings >= SUBSTEP_HALVINGS:
                        status = KernelStatus.SINGULAR
                        break
                    diverged = True  # an iterate where the Jacobian fails: the sub-steps below
                    _forget(sl, slot, cache_slot, cache_ver)
                    break
                last_slot[kind] = slot
                fresh = True
                exact = True
                it_fresh = it
                _cache_refreshed(cache_slot, cache_ver, slot, kind, mver)
            prev = size
        if verify and not converged and status == KernelStatus.DONE:
            # refinement that does not settle in MAX_REFINE corrections (or in the iterations
            # max_newton leaves): from the last point, with fresh factors, once; then an error
            if extrapolated:
                retry_plain = True
            else:
                _backward_error(z, x, t, alpha, kind == 0, pat, act, f_nl, fbuf, sbuf, hist, bound, xx,
                                pvec)
                failure[F_TIME] = t
                failure[F_ROW] = act[pvec[0]]
                failure[F_SIZE] = vinfo[0]
                failure[F_ITERATIONS] = refine
                failure[F_PLACE] = vinfo[1]
                status = KernelStatus.ACCURACY_LOST
        if status != KernelStatus.DONE:
            break
        if not converged and extrapolated and (retry_plain or fresh):
            # a fresh Jacobian did not help from the extrapolated guess: from the last point
            plain_guess = True
            force_fresh = True
            if phase != 0:
                step -= 1
            continue
        if (not converged and not fresh) or (converged and not exact and not _residual_within(
                z, x, t, alpha, kind == 0, pat, act, actpos, jbuf, f_nl, fbuf, sbuf, hist, F, xx, atol,
                rtol, bound)):
            # the step again from its start with fresh factors of this marking: once after a
            # failure with stale ones; and when factors borrowed from another marking judged
            # the update by that marking's equations (an open switch's Roff·i row makes the
            # update of a switch that just closed tiny however far the point is from this
            # marking's solution: the samples at t = 0 and after each firing of a switched net
            # were wrong): their point stands only if its own residual is as small as a point
            # within the tolerance leaves (checked outside Newton's loop, which stays as it was)
            force_fresh = True
            if phase != 0:
                if kind == 3:
                    sub = True
                else:
                    step -= 1
            continue
        if not converged:
            if phase != 0 and halvings < SUBSTEP_HALVINGS:
                # sub-steps: the step again from its start (x at t_x), in halves of it; they go
                # on to the grid point at that length (halved again where one fails), then the
                # grid steps go on at their own length
                if sub_h == 0.0:
                    stats[ST_SUBSTEPPED] += 1
                halvings += 1
                sub_h = 0.5 * (t - t_x)
                t_next = t_x + sub_h
                sub = True
                continue
            _point(z, x, kind == 0, is_state, xx)
            _residual(f_nl, z, xx, t, alpha, kind == 0, pat, act, fbuf, sbuf, hist, F)
            worst = 0
            norm = 0.0
            for k in range(n):
                norm += F[k] * F[k]
                if abs(F[k]) > abs(F[worst]) or not np.isfinite(F[k]):
                    worst = k
            failure[F_TIME] = t
            failure[F_ROW] = act[worst]
            failure[F_SIZE] = np.sqrt(norm)
            failure[F_ITERATIONS] = it
            if kind == 0:
                status = KernelStatus.INIT_FAILED  # the caller's robust path (numerics)
            else:
                status = KernelStatus.NEWTON_FAILED
            break
        # accept
        if kind == 0:
            have_prev = 0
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
                failure[F_TIME] = t
                failure[F_PLACE] = bad
                status = KernelStatus.NOT_FINITE
                break
            if locate:
                for j in range(n):
                    xa[j] = x[j]
                    xda[j] = xd[j]
                t_a = t_x
            t_x = t
            for j in range(n):
                xd[j] = alpha * (xnew[j] - x[j]) - beta * xd[j]
                xprev2[j] = xprev[j]
                xprev[j] = x[j]
                x[j] = xnew[j]
            if kind == 3:
                if sub_h > 0.0:
                    stats[ST_SUBSTEPS] += 1
                else:
                    stats[ST_PARTS] += 1
                have_prev = 0  # (the extrapolation assumes equal steps)
            elif predict:
                have_prev = min(have_prev + 1, 2)
            plain_guess = False
            if damp > 0:
                damp -= 1
            if locate:
                # event location (solver.py's _Run._to_grid, the reference): a guard enabled
                # and true at the end of this step, its instant on the step's interpolant; within
                # the step, the events fire at the interpolant's point there
                snap_t = _snap(t, href)
                if misses < EVENT_MISSES and _enabled_true(
                        f_guard, x, t + snap_t, marking, ev_in_ptr, ev_in_idx, gbuf, cand):
                    ts = _locate(f_guard, xa, xda, x, xd, t_a, t, is_state, cand, gbuf, xm)
                    if t - ts > snap_t:
                        # the firing round's guards: on the interpolant a snap after ts (their
                        # right limit: crossings within a snap of each other fire together)
                        _interpolant(xa, xda, x, xd, t_a, t, ts + _snap(ts, href), is_state, xr)
                        _interpolant(xa, xda, x, xd, t_a, t, ts, is_state, xm)
                        for j in range(n):
                            x[j] = xm[j]
                        sub_end = t  # (a sub-step's rest goes to its end, on its grid)
                        t = ts
                        t_x = ts
                        at_located = True
                        stats[ST_LOCATED] += 1
        # discrete part: fire enabled events, then re-solve with the states held
        if ne > 0:
            # the guards at their right limit (a snap after t: an edge on a grid point fires
            # there, whichever side of it the rounding of time puts it)
            if at_located and phase != 0:
                f_guard(xr.ctypes.data, t + _snap(t, href), gbuf.ctypes.data)
            else:
                f_guard(x.ctypes.data, t + _snap(t, href), gbuf.ctypes.data)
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
                    fired_log[int(stats[ST_FIRINGS]) % fired_log.shape[0]] = e
                    stats[ST_FIRINGS] += 1
                    fired += 1
            if fired > 0:
                fired_step += fired
                if fired_step > max_firings:
                    failure[F_TIME] = t
                    status = KernelStatus.CHATTERING
                    break
                mver += 1
                k_act = _select(marking, pat, act, actpos)
                if k_act != n:
                    failure[F_TIME] = t
                    failure[F_ROW] = k_act
                    status = KernelStatus.ACTIVE_ROWS
                    break
                gen_here = _same_ints(act, gen_act)
                nl_active = False
                for k in range(n):
                    if has_nl[act[k]]:
                        nl_active = True
                damp = damp_steps
                phase = 0  # re-solve at the same t with the states held, then go on
                continue
        fired_step = 0
        t_grid = tstart + step * h
        if locate and at_located and t != t_grid:
            if phase == 1:
                # a located crossing narrower than a snap fired nothing: the point solved as it
                # is, in its marking (then the rest of the step)
                misses += 1
                stats[ST_LOCATED] -= 1
                phase = 0
                continue
            # after a firing within the step (and its re-solve): the rest of the step follows
            # (of the sub-step, when the step is sub-stepped)
            phase = 1
            at_located = False
            t_next = t_grid if sub_h == 0.0 else sub_end
            sub = True
            continue
        if sub_h > 0.0:
            if t != t_grid:
                # a sub-step done (and its firings, at its end): the next one
                phase = 1
                t_next = _substep_end(t, sub_h, t_grid)
                sub = True
                continue
            sub_h = 0.0  # the grid point: full steps again
            halvings = 0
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
    if status != KernelStatus.DONE:
        failure[F_HALVINGS] = halvings
        failure[F_SUBSTEP] = t - t_x if halvings > 0 else 0.0
    kstate[KS_DAMP] = damp
    kstate[KS_HAVE_PREV] = have_prev
    kstate[KS_RECORDS] = krec
    kstate[KS_MVER] = mver
    kstate[KS_NEXT_SLOT] = next_slot
    kstate[KS_FRESH] = 1 if force_fresh else 0
    kstate[KS_PLAIN] = 1 if plain_guess else 0
    for j in range(n):
        xprev_in[j] = xprev[j]
        xprev_in[n + j] = xprev2[j]
    return status, min(step, last), krec


def workspace(n: int, n_modes: int, nslots: int) -> Slots:
    """The kernel's factorisation slots, kept from one call to the next (n places, n_modes
    modes, nslots slots of n x n + 1 entries).

    A slot holds the sparse LU of one (marking, step kind) Jacobian (step kinds: 0 the
    initialisation, 1 trapezoidal, 2 backward Euler, 3 a part of a step after a located event,
    factorised afresh at each: its length is its own): values and columns of L and U (row i's L
    columns at Lptr[i]..Uptr[i], its U columns to Lptr[i + 1]), its row order, the inverted
    diagonal of U, and the marking and kind it was taken for (mark). rates holds per slot the
    contraction rate of the chord iteration last seen with it (-1: not known), the size of the
    first update it was measured after, and the flag of its row order (0 as ever, 1 the
    equilibrated order, 2 a grown order; see _refresh). gen: whether a slot's factors are those
    of the generated code (values, then 1 / U's diagonal, then the pivot check, in LUv)."""
    cap = n * n + 1
    rates = np.ones((3, nslots))
    rates[0] = -1.0
    rates[2] = 0.0
    return Slots(LUv=np.zeros((nslots, cap)), LUc=np.zeros((nslots, cap), np.int64),
                 Lptr=np.zeros((nslots, n + 1), np.int64), Uptr=np.zeros((nslots, n + 1), np.int64),
                 perm=np.zeros((nslots, n), np.int64), dinv=np.zeros((nslots, n)),
                 mark=np.full((nslots, n_modes + 1), -1, np.int64),
                 used=np.zeros(nslots, np.bool_), rates=rates, gen=np.zeros(nslots, np.bool_))


def carried(x: np.ndarray, marking: np.ndarray, damp: int = 0) -> Carried:
    """The state carried between calls, at the start of a run from the point x (copied) and the
    marking (copied): no derivatives, no earlier points, ``damp`` damped steps due first.
    kstate: the marking version (one more at each change of marking), the next slot to fill,
    the retry flags (fresh factors, a plain first guess), per step kind the cached slot of the
    current marking, the marking version it was found at and the last slot used (-1: none),
    the damped steps due, the earlier points known, the samples written (indices KS_*)."""
    n = len(x)
    kstate = np.full(KS_LEN, -1, np.int64)
    kstate[:KS_CACHE_SLOT] = 0
    kstate[KS_DAMP] = damp
    kstate[KS_HAVE_PREV] = 0
    kstate[KS_RECORDS] = 0
    return Carried(x=np.array(x, float), xd=np.zeros(n), marking=np.array(marking, np.int64),
                   xprev=np.zeros(2 * n), kstate=kstate)


def records(nrec: int, n: int, fired: int = 4096) -> Records:
    """Room for nrec samples of n places, a ring of the last ``fired`` firings, the counters and
    the failure's account."""
    return Records(t=np.empty(nrec), x=np.empty((nrec, n)), fired=np.zeros(fired, np.int64),
                   stats=np.zeros(ST_LEN), failure=np.zeros(F_LEN))


@numba.njit(types.void(_fn, _f64[:, ::1], _v, _f64[:, ::1]), cache=True, error_model="numpy")
def apply_rows(f, xs, ts, out):
    """out[k] = f(xs[k], ts[k]) for each recorded sample k (outputs, the full state)."""
    for k in range(xs.shape[0]):
        f(xs[k].ctypes.data, ts[k], out[k].ctypes.data)
