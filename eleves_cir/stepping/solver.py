"""Stage 4: the solver.  Reads only a :class:`~eleves_cir.net.Net` and integrates it (the numeric
system it integrates, :class:`~eleves_cir.stepping.system.System`, is built in system.py).

Per transition i of the net (paper: G·I = H·S):
    Σj G_ij·I_j + Σj D_ij·I_j' + f_i(I, t) = s_i(t)

Fixed-step trapezoidal rule (the paper's algorithm), with I' at the new point written as
``I'(n+1) = α·(I(n+1) - I(n)) - β·I'(n)``, α = 2/h, β = 1; each step solves
    (G + α·D)·I(n+1) + f(I(n+1)) = s(t(n+1)) + D·(α·I(n) + β·I'(n))
by Newton's method with the symbolic Jacobian (one LU factorisation reused per marking for a
linear net).

Damped steps after a firing (option ``damp_steps``, default 2; 0 turns them off): the
``damp_steps`` steps that follow a step with a firing (a firing at t = 0 included) use backward
Euler, α = 1/h, β = 0, as SPICE does after a breakpoint.  Why: a firing changes the topology and
can leave a fast mode (time constant τ) far from its new equilibrium, the states being held.  Per
step the trapezoidal rule multiplies that mode's deviation by (1 - h/2τ)/(1 + h/2τ), which tends to
-1 for h >> τ (the deviation alternates in sign from step to step and barely decays), backward
Euler by 1/(1 + h/τ), which tends to 0.  After a backward-Euler step the derivative kept for the
history is (x(n+1) - x(n))/h, which satisfies the relations at the new point, so the trapezoidal
steps that follow start from a consistent derivative.  The backward-Euler matrix G + D/h is
factorised once per marking, like the trapezoidal one.  What is left of the deviation after the
damped steps, a fraction (1 + h/τ)^-damp_steps, then decays under the trapezoidal rule.

Initialisation at t = 0 (and after each firing) is consistent: the states keep their values and
the algebraic places and the state derivatives are solved from all active relations at once
(damped Newton and the homotopies where Newton does not converge: numerics.consistent_fallback).

Sub-steps: a step whose Newton fails is taken again from its start in sub-steps of half its
length, halved again where one fails, at most kernel.SUBSTEP_HALVINGS times in a grid step
(:meth:`_Run._to_grid`); ``meta['substepped_steps']`` and ``meta['substeps']`` count them.

Discrete part: after each step the guards are evaluated on the new point (at their right limit,
a snap after it); a guard that turned true within the step is located there and fires at its
instant, the rest of the step following (:meth:`_Run._to_grid`, option ``locate_events``);
every enabled event (inputs marked, guard true) fires, in the order of its name, skipping one
whose input tokens an earlier firing of the same round took; then the algebraic places are
re-solved with the new marking (states unchanged) and the guards are evaluated again, up to
``max_firings`` firings an instant (more is reported as chattering, naming the events).
A recorded sample at a firing time holds the values after the firings (the right limit).
A firing loses nothing: the states (inductor currents, capacitor voltages) keep their values to
the bit.  ``simulate(..., on_fire=f)`` calls ``f(t, names, x_before, x_after)`` after the firings
of a step (``names`` in firing order, ``x`` indexed like ``System.layout.names``).
Factorisations are cached by (kind, marking): ``Result.meta['factorisations']`` is bounded by three
per marking met (consistent initialisation, trapezoidal step, backward-Euler step) whatever the
number of steps, plus one for each part step after a located event (its length is its own);
``meta['markings']`` counts the distinct markings met.
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import RunError, UsageError
from ..language import expr as E
from ..net import Net
from . import numerics

# the numeric system and its build live in system.py; these names stay importable from here
from .system import (  # noqa: F401  (re-exported)
    BACKENDS,
    Diagnostics,
    Functions,
    Layout,
    Matrices,
    System,
    band_order,
    build_system,
    built_for,
    codegen_eval,
    index_analysis,
    param_values,
    reachable_markings,
)

LAST_STEP_MERGE = 1e-3  # a remainder below this fraction of a step lengthens the step before it
DENSE_LIMIT = 300  # below this many places dense LU is faster than sparse
KERNEL_LIMIT = 1000  # the kernel finds a row order by a dense LU (once a marking) and keeps n² per slot
# event location (see _Run._to_grid): an instant within EVENT_SNAP of a step (or 16 roundings
# of the time, if more) of the end of a step is that point's: a grid edge that the rounding of
# time puts a few ulps off the grid point fires there
EVENT_SNAP = 1e-9
EVENT_ROUNDING = 16 * 2.220446049250313e-16  # (16 roundings of t, in units of |t|)
# located crossings in one grid step that fire nothing (narrower than a snap) at most; the rest
# of the step's events then fire at its end
EVENT_MISSES = 4
# what a result's metadata says of the build it ran (Diagnostics.build; no wall times: the
# metadata of two identical runs stays the same)
BUILD_META = ("reused", "structural", "conditional", "runtime_numbers", "rebuilt_because")
# a singular matrix in a step of a nonlinear net whose initialisation's matrix is regular
NEWTON_SINGULAR_WHY = (
    "the matrix of a Newton iteration of this step is singular to double precision, at a point "
    "Newton reached; the relations themselves determine every place (the initialisation's matrix "
    "is regular), but there a nonlinear part's derivative is out of scale with the others or "
    "zero (an exponential of a large argument at an iterate far from the solution, a saturated "
    "function)")
NEWTON_SINGULAR_HINT = ("a smaller step starts Newton nearer the solution; an exponential "
                        "continued linearly beyond some argument (with if()) keeps its "
                        "derivative in scale")


@dataclass(frozen=True)
class RunOptions:
    """How to integrate: step and stop time [s], output interval [s], Newton and event limits."""

    step: float
    stop: float
    interval: float | None = None
    start: float = 0.0
    damp_steps: int = 2
    rtol: float = 1e-8
    atol: float = 1e-8
    max_newton: int = 50
    max_firings: int = 50
    locate_events: int = 1  # 1: firings at their instant within the step; 0: on the step grid
    backend: str = "numpy"
    predictor: bool = True  # linear extrapolation as the first Newton guess (numba backend)
    from_op: int = 0        # 1: start from the operating point at t = start (analyses/op.py)


@dataclass(frozen=True)
class Result:
    """Named columns sampled at the output times, plus metadata (``complete`` is False on failure)."""

    columns: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def names(self) -> list[str]:
        return list(self.columns)


def _nan_error(name: str, origin: str | None, t: float, step: int) -> RunError:
    """The error for a relation whose residual is not a number."""
    return RunError(f"the residual of relation '{name}'" + (f" ({origin})" if origin else "")
                    + f" is not a number at t = {t:.9g} s (step {step}): a division by zero, a "
                    "function outside its domain (sqrt or log of a negative value), or an "
                    "exponential that overflowed at a Newton iterate far from the solution",
                    hint="guard the expression with if() or max(); for an exponential, a smaller "
                    "step, or the exponential continued linearly beyond some argument")


def _substep_end(t: float, sub_h: float, t_grid: float) -> float:
    """The end of the sub-step of length sub_h [s] from t [s] (kernel._substep_end): the grid
    point t_grid when less than kernel.SUBSTEP_MERGE of a sub-step would be left before it."""
    from .tolerances import SUBSTEP_MERGE
    te = t + sub_h
    return t_grid if te >= t_grid - SUBSTEP_MERGE * sub_h else te


def _halved(err: RunError, halvings: int, substep: float) -> RunError:
    """A step's error after its sub-steps failed too: the message says how far it halved."""
    d = err.diagnostics[0]
    note = (f"the step was halved {halvings} time{'s' if halvings != 1 else ''}, to a sub-step "
            f"of {substep:.3g} s, and that failed too")
    msg = str(d.message) + (f"\n  ({note})" if "\n" in str(d.message) else f"; {note}")
    return (_Singular if isinstance(err, _Singular) else RunError)(msg, hint=d.hint)


class _Singular(RunError):
    """A singular or non-finite matrix (:meth:`_Run._singular`): in a step, a failure that
    sub-steps may answer (:meth:`_Run._to_grid`)."""


def _accuracy_error(name: str, origin: str | None, place: str, t: float, step: int, size: float,
                    refinements: int) -> RunError:
    """The error for a linear solve that iterative refinement does not settle: the place whose
    correction stays beyond its tolerance and the rounding of its relations, and the relation
    whose residual is the largest for the size of its terms (both backends)."""
    times = f"{refinements} refinement" + ("" if refinements == 1 else "s")
    return RunError(
        f"accuracy lost at t = {t:.9g} s (step {step}): after {times} of the step's linear solve, "
        f"place '{place}' still moves by {size:.3g} times its tolerance; relation '{name}'"
        + (f" ({origin})" if origin else "") + " has the largest residual for the size of its "
        "terms", hint="values of very different magnitudes meet in these relations (an off "
        "resistance of 1e18 ohm beside milliohms, a huge voltage across an open switch) and double "
        "precision does not resolve them together: bring the extremes closer (Roff = 1e12 ohm is as "
        "open as a switch needs to be), loosen atol and rtol, or allow more iterations (max_newton)")


# ---------------------------------------------------------------------------------------------
# linear algebra

def _pow2_inverse(a: np.ndarray) -> np.ndarray:
    """Powers of two p with p·a in [1/2, 1) (1 where a is 0 or not finite): exact scales."""
    a = np.asarray(a, float)
    good = (a > 0) & np.isfinite(a)
    _, e = np.frexp(np.where(good, a, 1.0))
    return np.where(good, np.ldexp(1.0, -e), 1.0)


class _Factor:
    """LU factors of a step's or an initialisation's matrix, the kernel's way (kernel.py,
    _equilibrated_order): the row order of partial pivoting on the matrix as it is, unless that
    fails (a pivot lost against its column) or its factors grow beyond GROWTH_MAX on the
    equilibrated scale (rows, then columns, scaled by powers of two to a largest entry in
    [1/2, 1)); then the row-equilibrated matrix is factorised (scaled partial pivoting: powers
    of two, so the factors of an order are the same numbers scaled). ``verify``: the solves of
    a linear net are refined (:meth:`_Run._refine`), for a grown or re-ordered factorisation.

    ``growth=False`` (the factors of one Newton iteration of a nonlinear net, taken afresh at
    every iteration) skips the growth: Newton's own updates judge such factors, and the
    reference's nonlinear runs stay as fast as they were (the growth would add 15-60 µs to a
    40 µs factorisation); a failed order still tries the equilibrated one."""

    def __init__(self, A: np.ndarray, growth: bool = True):
        from .tolerances import GROWTH_MAX, GROWTH_VERIFY
        self.dense = A.shape[0] <= DENSE_LIMIT
        self.rs = None   # the row scales of a row-equilibrated factorisation
        self.verify = False
        want = growth
        with warnings.catch_warnings():
            warnings.simplefilter("error", sla.LinAlgWarning)
            if self.dense:
                lu = sla.lu_factor(A, check_finite=False)
                if not A.size:
                    self.lu = lu
                    return
                absA = np.abs(A)
                ok = self._pivots_ok(lu[0], absA)
                if ok and not want:
                    self.lu = lu
                    return
                growth = np.inf
                if ok:
                    # the growth on the equilibrated scale: bounded first without the row order
                    # (5 µs, where the exact figure costs 15 µs more), exactly only when that
                    # bound is not small
                    r = 1.0 / absA.max(axis=1)
                    c = 1.0 / (absA * r[:, None]).max(axis=0)
                    growth = float(np.abs(lu[0]).max() * r.max() * c.max())
                    if growth > GROWTH_VERIFY:
                        growth = self._growth(lu, r, c)
                    if growth <= GROWTH_MAX:
                        self.lu = lu
                        self.verify = bool(growth > GROWTH_VERIFY)
                        return
                rs = _pow2_inverse(absA.max(axis=1))
                As = A * rs[:, None]
                lu2 = sla.lu_factor(As, check_finite=False)
                absAs = np.abs(As)
                if self._pivots_ok(lu2[0], absAs):
                    growth2 = self._growth(lu2, np.ones(len(rs)), 1.0 / absAs.max(axis=0))
                    if not ok or growth2 < growth:
                        self.lu, self.rs, self.verify = lu2, rs, True
                        return
                if not ok:
                    raise np.linalg.LinAlgError("singular")
                self.lu = lu
                self.verify = True
            else:
                self.lu = spla.splu(sp.csc_matrix(A))

    @staticmethod
    def _pivots_ok(LU: np.ndarray, absA: np.ndarray) -> bool:
        """Every pivot non-zero, finite and above 1e-13 of its column's largest entry in A."""
        if not np.all(np.isfinite(LU)):
            return False
        piv = np.abs(np.diag(LU))
        return not np.any((piv <= 1e-13 * absA.max(axis=0)) | (piv == 0))

    @staticmethod
    def _growth(lu, r: np.ndarray, c: np.ndarray) -> float:
        """The largest entry of U on the equilibrated scale: r of the row it came from, c of
        its column."""
        perm = list(range(len(r)))
        for i, p in enumerate(lu[1].tolist()):
            perm[i], perm[p] = perm[p], perm[i]
        return float(np.max(np.abs(np.triu(lu[0])) * r[perm][:, None] * c[None, :]))

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self.dense:
            if self.rs is not None:
                return sla.lu_solve(self.lu, self.rs * b, check_finite=False)
            return sla.lu_solve(self.lu, b, check_finite=False)
        return self.lu.solve(b)

    def solve_t(self, b: np.ndarray) -> np.ndarray:
        """Solve A^T·y = b (b a vector or columns): b = e_j gives row j of A^-1."""
        if self.dense:
            y = sla.lu_solve(self.lu, b, trans=1, check_finite=False)
            if self.rs is not None:
                y = y * (self.rs if y.ndim == 1 else self.rs[:, None])
            return y
        if b.ndim == 1:
            return self.lu.solve(b, trans="T")
        return np.column_stack([self.lu.solve(np.ascontiguousarray(b[:, k]), trans="T")
                                for k in range(b.shape[1])])


# ---------------------------------------------------------------------------------------------
# the run

class _Run:
    STEPPING = "python loop, scipy LU"
    def __init__(self, system: System, opts: RunOptions, progress: Callable[[float], None] | None,
                 on_fire: Callable | None = None):
        self.s = system
        self.o = opts
        self.progress = progress
        self.on_fire = on_fire
        self.markings: set[tuple] = set()
        n, m = system.n, len(system.layout.transition_names)
        self.m = m
        self.gbuf = np.zeros(len(system.layout.event_names))
        self.obuf = np.zeros(len(system.layout.output_names))
        # the generated functions' buffers and the factorisation cache (numerics.Workspace, the
        # analyses' too): the factors are kept by (kind, marking)
        self.ws = numerics.Workspace(system)
        self.factors: dict[tuple, _Factor] = self.ws.factors
        self.fbuf, self.sbuf, self.jbuf = self.ws.fbuf, self.ws.sbuf, self.ws.jbuf
        self.overrides: Mapping[str, float] | None = None  # the run's, for the homotopies' net
        self.init_stages: list[str] = []  # the initialisations that needed a fallback
        self.has_nl = len(system.layout.nl_rows) > 0
        self.n = n
        self.newton_iters = 0
        self.firings = 0
        self.nfactor = 0
        self.located = 0  # firing instants located within a step
        self.parts = 0    # steps taken as parts of a grid step (up to an event, and its rest)
        self.substepped = 0  # grid steps taken in sub-steps after a failed Newton (_to_grid)
        self.substeps = 0    # and those sub-steps
        self.generated_lu_from: int | None = None  # compiled run: the step the generated LU began
        self.G_sparse = self.D_sparse = None  # above DENSE_LIMIT: G and D as CSR, made once

    # residual pieces (numerics.Workspace) --------------------------------------------------
    def f(self, x, t):
        return self.ws.f(x, t)

    def src(self, t):
        return self.ws.src(t, self.step_no)

    def jac(self, x, t, base, rows_active: np.ndarray):
        """base plus the derivatives of the nonlinear parts at x (dense, or sparse as base)."""
        return self.ws.jac(x, t, base, rows_active)

    def factor(self, key, matrix: Callable[[], np.ndarray], marking, t) -> _Factor:
        """The factors kept for key, or those of matrix() (kept for key unless it is None)."""
        fac = self.factors.get(key) if key is not None else None
        if fac is None:
            self.nfactor += 1
            try:
                fac = _Factor(matrix(), growth=key is not None)
            except (np.linalg.LinAlgError, RuntimeError, sla.LinAlgWarning):
                raise self._singular(marking, t) from None
            if key is not None:
                self.factors[key] = fac
        return fac

    def _singular(self, marking, t) -> RunError:
        from ..reduction.structure import structural_problems
        mk = {nm: int(marking[k]) for k, nm in enumerate(self.s.layout.mode_names)}
        notes = []
        for msg, ns in structural_problems(self.s.layout.net, mk):
            notes.append(msg)
            notes.extend(ns)
        msg = f"singular system at t = {t:.9g} s"
        if self.s.layout.mode_names:
            marked = [nm for k, nm in enumerate(self.s.layout.mode_names) if marking[k] > 0]
            msg += " in the marking " + ", ".join(marked)
        hint = None
        if not notes:
            # regular structure: name the dependent relations and the places they leave free,
            # from the initialisation's matrix at the start of this marking
            from ..reduction.index import SINGULAR_WHY, singular_matrix, singular_notes
            s = self.s
            lay = s.layout
            if s.n <= 1000:
                J, act = s.init_matrix(marking, s.matrices.init, t)
                nl = bool(len(lay.nl_rows)) and bool(np.any(s.active(marking)[lay.nl_rows]))
                if nl and not singular_matrix(J):
                    # that matrix is regular: the relations determine every place, and what
                    # failed is the matrix of a Newton iterate of this step (an exponential
                    # diode's conductance of 1.9e41 S beside 1 S at an iterate 2.4 V forward,
                    # a half-wave rectifier at 1 ms steps); naming the smallest singular
                    # vector of a regular matrix named relations that had nothing to do with it
                    notes = [NEWTON_SINGULAR_WHY]
                    hint = NEWTON_SINGULAR_HINT
                else:
                    rel = [(lay.transition_names[r], lay.transition_origins[r]) for r in act]
                    notes = [SINGULAR_WHY + ":"] + singular_notes(J, rel, lay.names, set(
                        np.asarray(lay.names)[lay.is_state]))
            else:
                notes = [SINGULAR_WHY]
        err = _Singular(msg + ":\n  " + "\n  ".join(notes), hint=hint)
        return err

    # Newton ---------------------------------------------------------------------------------
    def newton(self, residual, jacobian, z, t, marking, key):
        """Solve residual(z) = 0; ``key`` caches the factorisation of a constant Jacobian."""
        o = self.o
        it = 0
        prev = 0.0
        while it < o.max_newton:
            it += 1
            F = residual(z)
            if not self.has_nl_active:
                # the Jacobian only when the factors of this key are not kept yet (of a large
                # linear net, a dense copy of n² entries each step)
                fac = self.factor(key, lambda: jacobian(z), marking, t)
                dz = fac.solve(-F)
                z = z + dz
                self.newton_iters += 1
                # one solve is exact, up to the rounding of the residual at the first guess:
                # checked by refinement when that may matter (kernel.VERIFY_SIZE), or always
                # with grown or re-ordered factors
                from .tolerances import VERIFY_SIZE
                if len(z) and (fac.verify or float(np.max(
                        np.abs(dz) / (o.atol + o.rtol * np.abs(z)))) > VERIFY_SIZE):
                    z = self._refine(residual, jacobian, fac, z, t)
                return z
            fac = self.factor(None, lambda: jacobian(z), marking, t)
            dz = fac.solve(-F)
            z = z + dz
            self.newton_iters += 1
            if not np.all(np.isfinite(z)):
                break
            size = float(np.max(np.abs(dz) / (o.atol + o.rtol * np.abs(z)))) if len(z) else 0.0
            if size <= 1.0:
                return z
            if it > 1:
                rho = size / prev
                if 0.5 <= rho <= 2.0 and size <= 10.0:
                    return z  # no more contraction this close: the rounding floor
            prev = size
        F = residual(z)
        self._newton_failed(F, t, it)

    def _refine(self, residual, jacobian, fac: _Factor, z: np.ndarray, t: float) -> np.ndarray:
        """Iterative refinement of a linear solve (as the kernel does): the correction from the
        residual of z, with the same factors. A correction within the tolerance, or within the
        error that the rounding of the relations' terms leaves in its place (|row of A^-1|·
        kernel.NOISE·terms, LAPACK's first-order bound), leaves z as it
        is, to the bit; a larger one is applied and checked again, at most kernel.MAX_REFINE
        times, after which the run stops (accuracy lost), naming the place that does not settle
        and the relation of the largest residual for the size of its terms."""
        from .tolerances import MAX_REFINE, NOISE
        o = self.o
        A = jacobian(z)
        absA = abs(A) if sp.issparse(A) else np.abs(A)
        refinements = 0
        checks = max(0, o.max_newton - 1)  # the solves that max_newton leaves
        while True:
            F = residual(z)
            c = fac.solve(-F)
            # the size of each relation's terms: |A|·|z| and the right-hand side, A·z - F; the
            # error their rounding leaves in a place j beyond its tolerance, |row j of A^-1|·
            # (NOISE·terms), rows of the inverse from transposed solves
            terms = NOISE * (absA @ np.abs(z) + np.abs(A @ z - F))
            tol = o.atol + o.rtol * np.abs(z)
            floor = np.zeros(len(z))
            beyond = np.flatnonzero(~(np.abs(c) <= tol))
            if len(beyond):
                E = np.zeros((len(z), len(beyond)))
                E[beyond, np.arange(len(beyond))] = 1.0
                floor[beyond] = np.abs(fac.solve_t(E)).T @ terms
            size = np.abs(c) / np.maximum(tol, floor)
            worst = int(np.nanargmax(np.where(np.isfinite(size), size, np.inf))) if len(z) else 0
            if np.all(size <= 1.0):
                return z
            checks -= 1
            if refinements >= MAX_REFINE or checks <= 0 or not np.all(np.isfinite(c)):
                with np.errstate(divide="ignore", invalid="ignore"):
                    back = np.where(terms > 0, NOISE * np.abs(F) / terms, np.abs(F))
                k = int(np.nanargmax(np.where(np.isfinite(back), back, np.inf)))
                row = np.flatnonzero(self.act)[k]
                lay = self.s.layout
                raise _accuracy_error(lay.transition_names[row], lay.transition_origins[row],
                                      lay.names[worst], t, self.step_no, float(size[worst]),
                                      refinements + (checks <= 0))
            refinements += 1
            z = z + c  # (not counted as a Newton iteration, as in the kernel)

    def _newton_failed(self, F, t, iters):
        act = np.flatnonzero(self.act)
        k = int(np.nanargmax(np.abs(np.where(np.isfinite(F), F, np.inf)))) if len(F) else 0
        row = act[k] if len(act) else 0
        name = self.s.layout.transition_names[row]
        origin = self.s.layout.transition_origins[row]
        if not np.isfinite(F[k]):
            err = _nan_error(name, origin, t, self.step_no)
            raise numerics.NotConverged(err.diagnostics[0].message, hint=err.diagnostics[0].hint)
        raise numerics.NotConverged(
            f"Newton did not converge at t = {t:.9g} s (step {self.step_no}, {iters} iterations, "
            f"residual norm {np.linalg.norm(F):.3g}); largest residual {abs(F[k]):.3g} in relation "
            f"'{name}'" + (f" ({origin})" if origin else ""),
            hint="try a smaller step, or check that relation for a discontinuity")

    # marking-dependent pieces ---------------------------------------------------------------
    def set_marking(self, marking):
        self.marking = marking.copy()
        self.mkey = tuple(int(v) for v in marking)
        self.markings.add(self.mkey)
        self.act = self.s.active(marking)
        n_act = int(self.act.sum())
        if n_act != self.n:
            raise self._singular(marking, self.t)
        if self.n > DENSE_LIMIT:
            # a large net: sparse rows, and sparse LU (dense n x n copies each step cost more
            # than the solve: 0.25 s a step at 6,500 places, 0.6 ms now)
            if self.G_sparse is None:
                mat = self.s.matrices
                self.G_sparse, self.D_sparse = sp.csr_matrix(mat.G), sp.csr_matrix(mat.D)
            rows = np.flatnonzero(self.act)
            self.Ga, self.Da = self.G_sparse[rows], self.D_sparse[rows]
        else:
            self.Ga = self.s.matrices.G[self.act]
            self.Da = self.s.matrices.D[self.act]
        self.step_matrix: dict[float, object] = {}  # G + alpha·D of this marking, per alpha
        self.has_nl_active = bool(self.has_nl and np.any(self.act[self.s.layout.nl_rows]))

    def consistent(self, x, t):
        """Solve algebraic places and state derivatives at t with the states held
        (numerics.init_equations); when Newton does not converge, damped Newton and the
        homotopies (numerics.consistent_fallback)."""
        residual, jacobian, z0, unpack = numerics.init_equations(
            self.ws, x, t, self.Ga, self.Da, self.act, self.has_nl_active, self.src(t)[self.act])
        try:
            z = self.newton(residual, jacobian, z0, t, self.marking, ("init",) + self.mkey)
        except numerics.NotConverged as err:
            z, stage = numerics.consistent_fallback(self.ws, residual, jacobian, z0, x, t,
                                                    self.marking, self.o, err, self.overrides)
            self.newton_iters += stage.iterations
            self.init_stages.append(f"t = {t:.9g} s: {stage.describe()}")
        return unpack(z)

    def step(self, x, xd, t1, h, damped, part=False, sub=False):
        """The step of length h [s] from (x, xd) to t1; ``part``: a part of a grid step (up to
        a located event, or the rest after it), whose matrix and factors are not kept (each has
        its own length); ``sub``: a part that is a sub-step after a failed Newton (counted as
        such)."""
        alpha, beta = (1.0 / h, 0.0) if damped else (2.0 / h, 1.0)
        act = self.act
        Ga, Da = self.Ga, self.Da
        A = None if part else self.step_matrix.get(alpha)
        if A is None:
            A = Ga + alpha * Da
            if not part:
                self.step_matrix[alpha] = A
        s_t = self.src(t1)[act]
        if part:
            # in increments from x: a part may be a few roundings of t long, and alpha·D·z -
            # alpha·D·x would leave alpha times the rounding of D·x (1e-9 of a 5 us step left the
            # paper EV's vehicle relations at 4e14 times it); z - x is exact near x
            hist = beta * (Da @ xd)

            def residual(z):
                return Ga @ z + alpha * (Da @ (z - x)) - hist + self.f(z, t1)[act] - s_t
        else:
            hist = Da @ (alpha * x + beta * xd)

            def residual(z):
                return A @ z - hist + self.f(z, t1)[act] - s_t

        def jacobian(z):
            return self.jac(z, t1, A, act)

        key = ("part",) + self.mkey if part else ("step", alpha) + self.mkey
        if part:
            self.factors.pop(key, None)
        x1 = self.newton(residual, jacobian, x.copy(), t1, self.marking, key)
        if part:
            self.factors.pop(key, None)
            if sub:
                self.substeps += 1
            else:
                self.parts += 1
        xd1 = alpha * (x1 - x) - beta * xd
        return x1, xd1

    def _finite(self, x1, t1, n):
        if not np.all(np.isfinite(x1)):
            bad = int(np.flatnonzero(~np.isfinite(x1))[0])
            raise RunError(f"the value of place '{self.s.layout.names[bad]}' became {x1[bad]} at "
                           f"t = {t1:.9g} s (step {n})",
                           hint="a division by zero or an unstable model; try a smaller step")

    # event location ---------------------------------------------------------------------------
    def _crossing(self, x1, t1):
        """The events enabled by the marking whose guard is true at (x1, t1), as a mask, or
        None."""
        s = self.s
        g = s.functions.f_guard(x1, t1, self.gbuf)
        cand = None
        for k in range(len(s.layout.event_names)):
            if g[k] != 0.0 and all(self.marking[i] > 0 for i in s.layout.event_in[k]):
                if cand is None:
                    cand = np.zeros(len(s.layout.event_names), bool)
                cand[k] = True
        return cand

    def _interpolant(self, xa, xda, xb, xdb, ta, tb, t):
        """The step's interpolant at t: the states on the cubic Hermite of their values and
        derivatives at both ends (the trapezoidal rule's derivatives are the model's own there,
        x' = f(x, t), so the cubic is accurate to O(h⁴)), the other places on the chord."""
        st = self.s.layout.is_state
        H = tb - ta
        u = (t - ta) / H
        dx = xb - xa
        xm = xa + u * dx
        h01 = u * u * (3.0 - 2.0 * u)
        xm[st] = (xa[st] + h01 * dx[st] + H * u * (1.0 - u)
                  * ((1.0 - u) * xda[st] - u * xdb[st]))
        return xm

    def _locate(self, xa, xda, xb, xdb, ta, tb, cand):
        """The first instant of (ta, tb] at which a guard of ``cand`` is true on the step's
        interpolant (every guard of cand false at ta, one true at tb), by bisection down to
        adjacent floats: a guard of time alone gets its instant exactly, a guard on the places
        the root of the interpolant to the rounding of time. Returns (t, the interpolant there)."""
        f = self.s.functions.f_guard
        lo, hi = ta, tb
        xhi = xb
        while True:
            mid = lo + 0.5 * (hi - lo)
            if not lo < mid < hi:
                break
            xm = self._interpolant(xa, xda, xb, xdb, ta, tb, mid)
            g = f(xm, mid, self.gbuf)
            if (cand & (g != 0.0)).any():
                hi, xhi = mid, xm
            else:
                lo = mid
        return hi, xhi

    def _to_grid(self, x, xd, t0, t1, h1, damp, n):
        """The step from (x, xd) at t0 to the grid point t1 (length h1), with the events that
        become enabled within it located and fired at their instants (option locate_events),
        and in sub-steps where its Newton fails. Returns (x1, xd1, damp) at t1, damp the damped
        steps still due before t1's step is counted; the guards at t1 are the caller's.

        Where an enabled guard is true at the end of a step, its instant ts is the first at
        which it is true on the step's interpolant (:meth:`_locate`); unless ts is within a snap
        of the step's end (then the events fire there, at the computed point), the step stops at
        ts: the events fire at the interpolant's point (its states; the firing solves the other
        places again with the states held), their guards taken at their right limit as at a
        grid point, on the interpolant a snap after ts (events that cross within a snap of each
        other fire together: the rounding of mathematically simultaneous crossings, four
        symmetric inverters, must not split them), and the rest of the grid step follows,
        damped if damp_steps asks (it counts as a step), located in its turn (it may be a few
        roundings of t long: :meth:`step` takes a part in increments).

        Sub-steps (the kernel's twin, kernel.SUBSTEP_HALVINGS): a step or part whose Newton
        does not converge (or meets a Jacobian that cannot be factorised) is taken again from
        its start in sub-steps of half its length, trapezoidal (damped while damp_steps asks,
        each counting as a step), to the grid point; one that fails is halved again, at most
        SUBSTEP_HALVINGS times in the grid step, after which its error is the run's, saying so.
        A sub-step's end is a step's end: its events are located within it and fire there (then
        the rest of that sub-step, as of a grid step)."""
        from .tolerances import SUBSTEP_HALVINGS
        o = self.o
        locate = bool(o.locate_events and self.s.layout.event_names)
        sub_h = 0.0   # the sub-steps' length [s] (0: none)
        halvings = 0
        te, he, part = t1, h1, False  # the next piece: to te [s], of length he [s]
        misses = 0
        while True:
            try:
                x1, xd1 = self.step(x, xd, te, he, damp > 0, part=part, sub=sub_h > 0)
                if locate or sub_h > 0:
                    self._finite(x1, te, n)
            except (numerics.NotConverged, _Singular) as err:
                if halvings >= SUBSTEP_HALVINGS:
                    raise _halved(err, halvings, he) from None
                if sub_h == 0.0:
                    self.substepped += 1
                halvings += 1
                sub_h = 0.5 * (te - t0)
                te, he, part = t0 + sub_h, sub_h, True
                continue
            if locate and misses < EVENT_MISSES:
                snap = self._snap(te)
                cand = self._crossing(x1, te + snap)
                if cand is not None:
                    ts, xs = self._locate(x, xd, x1, xd1, t0, te, cand)
                    if te - ts > snap:
                        self.t = ts
                        self.located += 1
                        tr = ts + self._snap(ts)
                        fired = self.fire(xs, ts, first=self._interpolant(x, xd, x1, xd1, t0, te, tr))
                        self.firings += fired
                        if fired:
                            damp = int(o.damp_steps)
                        else:
                            # a crossing narrower than a snap: the point solved as it is, in its
                            # marking
                            misses += 1
                            self.located -= 1
                            xs[:], self.xd = self.consistent(xs, ts)
                            damp = max(damp - 1, 0)
                        # the rest of the step (of the sub-step, on the sub-steps' grid)
                        x, xd, t0 = xs, self.xd, ts
                        he, part = te - t0, True
                        continue
            if te == t1:
                return x1, xd1, damp
            # a sub-step's end within the grid step: a step's end, with its firings (the grid
            # point's are the caller's)
            damp = max(damp - 1, 0)
            self.t = te
            fired = self.fire(x1, te)
            if fired:
                self.firings += fired
                damp = int(o.damp_steps)
                xd1 = self.xd
            x, xd, t0 = x1, xd1, te
            te = _substep_end(t0, sub_h, t1)
            he, part = te - t0, True

    def _breakpoints(self) -> list[float]:
        """The run's breakpoints (stepping/breakpoints.py), found once."""
        if not hasattr(self, "breaks"):
            from .breakpoints import of_system
            self.breaks = of_system(self.s, self.o.start, self.o.stop)
        return self.breaks

    def _breaks_in(self, t_prev: float, t1: float) -> list[tuple[float, bool]]:
        """The breakpoints of the step (t_prev, t1]: (instant, whether it is the grid point t1
        itself, within a snap); those within a snap of t_prev were the step before's."""
        breaks = self._breakpoints()
        if not breaks:
            return []
        lo, hi = t_prev + self._snap(t_prev), t1 + self._snap(t1)
        return [(b, abs(b - t1) <= self._snap(t1)) for b in breaks if lo < b <= hi]

    def _break_steps(self, nsteps: int) -> dict[int, list[tuple[float, bool]]]:
        """The grid steps that hold breakpoints, {step: :meth:`_breaks_in` of it} (call after
        :meth:`_grid`)."""
        out: dict[int, list[tuple[float, bool]]] = {}
        h = self.o.step
        for b in self._breakpoints():
            k = min(max(1, int(math.ceil((b - self.o.start) / h))), nsteps)
            for j in (k - 1, k, k + 1):  # (the rounding of the division)
                if 1 <= j <= nsteps and j not in out:
                    got = self._breaks_in(self._t(j - 1), self._t(j))
                    if got:
                        out[j] = got
        return out

    def _through(self, x, xd, t_prev, t1, h1, damp, n):
        """:meth:`_to_grid` through the step's breakpoints: a step to each, its relations taken
        just before it, a consistent re-solve just after it (the states held), then the rest
        (stepping/breakpoints.py)."""
        breaks = self._breaks_in(t_prev, t1)
        if not breaks:
            return self._to_grid(x, xd, t_prev, t1, h1, damp, n)
        from .breakpoints import pieces, right
        cuts, rest = pieces(t_prev, t1, breaks)
        for start, h, te, b in cuts:
            x, xd, damp = self._to_grid(x, xd, start, te, h, damp, n)
            self._finite(x, te, n)
            self.t = b
            x, xd = self.consistent(x, right(b))
            self.xd = xd
        if rest is None:
            return x, xd, damp
        return self._to_grid(x, xd, rest[0], t1, rest[1], damp, n)

    def _snap(self, t: float) -> float:
        """How far after t [s] the guards are evaluated in a firing round: their right limit at
        t (EVENT_SNAP of a step, or 16 roundings of t if more). A switching edge that falls on a
        grid point fires there, whichever side of it the rounding of time puts the edge."""
        return max(EVENT_SNAP * self.o.step, EVENT_ROUNDING * abs(t))

    def fire(self, x, t, first=None):
        """Fire enabled events until none is enabled; return the number fired. The guards are
        evaluated at their right limit, a snap after t (:meth:`_snap`), with the places of x, or
        in the first round of those of ``first`` (a located event: the step's interpolant
        there)."""
        s = self.s
        if not s.layout.event_names:
            return 0
        fired_names: list[str] = []
        before = x.copy() if self.on_fire is not None else None
        self.x_fire = x  # the point of a firing (a restart from there, _Restructure)
        tg = t + self._snap(t)
        while True:
            g = s.functions.f_guard(x if first is None else first, tg, self.gbuf)
            first = None
            marking = self.marking.copy()
            fired = False
            for k in range(len(s.layout.event_names)):
                if g[k] == 0.0:
                    continue
                if all(marking[i] > 0 for i in s.layout.event_in[k]):
                    for i in s.layout.event_in[k]:
                        marking[i] -= 1
                    for i in s.layout.event_out[k]:
                        marking[i] += 1
                    fired = True
                    fired_names.append(s.layout.event_names[k])
            if not fired:
                if fired_names and self.on_fire is not None:
                    self.on_fire(t, tuple(fired_names), before, x.copy())
                return len(fired_names)
            if len(fired_names) > self.o.max_firings:
                names = sorted(set(fired_names[-2 * len(s.layout.event_names):]))
                lay = s.layout
                desc = ", ".join(f"{nm} ({lay.event_origins[lay.event_names.index(nm)]})" for nm in names)
                raise RunError(f"the discrete net keeps firing at t = {t:.9g} s (chattering): more "
                               f"than {self.o.max_firings} firings in one step, among: {desc}",
                               hint="the guards of these transitions re-enable each other; add "
                               "hysteresis or make them exclusive")
            if not s.index1(marking):
                self.firings += len(fired_names)
                raise _Restructure(marking)
            self.set_marking(marking)
            x[:], self.xd = self.consistent(x, t)

    # main loop ------------------------------------------------------------------------------
    def _grid(self) -> tuple[int, int, int]:
        """Number of steps, steps per output sample, and number of samples.

        Sets ``self.h_last``, the length of the last step, and ``self.grid_notes``, what was
        done when the analysis is not a whole number of steps (warnings, also in the metadata):
        a stop time that is not ends on a shorter last step, so that the run ends at the stop
        time exactly (the trapezoidal rule takes any step; a remainder below
        ``LAST_STEP_MERGE`` of a step lengthens the step before it instead, by at most that
        fraction); an output interval that is not is rounded to the nearest whole number of
        steps."""
        o = self.o
        h = o.step
        from .limits import check_analysis, check_resolution, check_run_size
        check_analysis(h, o.stop, o.start, o.interval)
        span = o.stop - o.start
        self.h_last = h
        self.grid_notes: list[str] = []
        nsteps = int(round(span / h))
        if nsteps < 1 or abs(nsteps * h - span) > 1e-9 * max(o.stop, h):
            whole = int(math.floor(span / h))
            rest = span - whole * h
            if whole >= 1 and rest < LAST_STEP_MERGE * h:
                nsteps = whole
            else:
                nsteps = whole + 1
            self.h_last = o.stop - self._t(nsteps - 1)
            if nsteps == 1:
                done = f"one step of {self.h_last:.6g} s"
            elif self.h_last > h:
                done = (f"{nsteps} steps, the last lengthened to {self.h_last:.6g} s (the remainder "
                        f"is below {LAST_STEP_MERGE:g} of a step)")
            else:
                done = f"{nsteps - 1} steps of {h:g} s, then a last step of {self.h_last:.6g} s"
            self.grid_notes.append(f"the stop time {o.stop:g} s is not a whole number of steps of "
                                   f"{h:g} s: {done}, ending at {o.stop:g} s")
        self.nsteps = nsteps
        every = 1
        if o.interval:
            every = max(1, int(round(o.interval / h)))
            if abs(every * h - o.interval) > 1e-9 * o.interval:
                self.grid_notes.append(
                    f"the output interval {o.interval:g} s is not a whole number of steps of "
                    f"{h:g} s: a sample every {every} step{'s' if every > 1 else ''} "
                    f"({every * h:.6g} s), and at the end")
        self.every = every
        nrec = nsteps // every + 1 + (1 if nsteps % every else 0)
        # before anything is allocated: the record, every place and the outputs at each sample
        lay = self.s.layout
        check_run_size(nsteps, nrec, 1 + self.n + len(lay.all_names) + 2 * len(lay.output_names),
                       h, o.stop - o.start, stop=o.stop, start=o.start)
        check_resolution(h, o.stop, o.start)
        return nsteps, every, nrec

    def _t(self, n: int) -> float:
        """The time of step n: start + n·step, and the stop time itself at the end of a shorter
        last step (see :meth:`_grid`)."""
        o = self.o
        if n >= getattr(self, "nsteps", n + 1) and self.h_last != o.step:
            return o.stop
        return o.start + n * o.step

    def run(self, segment: _Segment | None = None) -> Result:
        """The run from t = start, or from a segment's start (a restart where a firing changed
        the structure: see :func:`simulate`)."""
        o, s = self.o, self.s
        h = o.step
        nsteps, every, nrec = self._grid()
        step0 = segment.step if segment else 0
        rec_t = np.empty(nrec)
        rec_x = np.empty((nrec, self.n))
        k_rec = 0
        t_first = self._t(step0)
        on_grid = True
        if segment is not None and segment.time is not None and segment.time != t_first:
            t_first, on_grid = segment.time, False  # a located firing within step step0 + 1
        self.t = t_first
        self.step_no = step0
        t0_wall = _time.perf_counter()
        reason = None
        self.set_marking(segment.marking if segment else s.layout.marking0.astype(int))
        x = (segment.x0 if segment else s.matrices.init).astype(float).copy()
        try:
            x, self.xd = self.consistent(x, t_first)
            try:
                fired0 = self.fire(x, t_first)
            except _Restructure as r:
                r.partial = self._finish(rec_t[:0], rec_x[:0], None, 0.0, final=False)
                r.step, r.time, r.values = step0, t_first, self._values(x, t_first)
                raise
            self.firings += fired0
            if on_grid and (step0 == 0 or step0 % every == 0 or step0 == nsteps):
                rec_t[0] = t_first
                rec_x[0] = x
                k_rec = 1
            damp = int(o.damp_steps) if fired0 or segment else 0
            report_every = max(nsteps // 200, 1)
            t_prev = t_first
            for n in range(step0 + 1, nsteps + 1):
                t1 = self._t(n)
                self.step_no = n
                self.t = t1
                hn = h if n < nsteps else self.h_last
                if t_prev != self._t(n - 1):
                    hn = t1 - t_prev  # a restart within a step (a located firing restructured)
                try:
                    x1, xd1, damp = self._through(x, self.xd, t_prev, t1, hn, damp, n)
                except _Restructure as r:
                    r.partial = self._finish(rec_t[:k_rec], rec_x[:k_rec], None,
                                             _time.perf_counter() - t0_wall, final=False)
                    r.step, r.time, r.values = n - 1, self.t, self._values(self.x_fire, self.t)
                    raise
                if damp > 0:
                    damp -= 1
                self._finite(x1, t1, n)
                self.t = t1
                t_prev = t1
                x, self.xd = x1, xd1
                try:
                    fired = self.fire(x, t1)
                except _Restructure as r:
                    r.partial = self._finish(rec_t[:k_rec], rec_x[:k_rec], None,
                                             _time.perf_counter() - t0_wall, final=False)
                    r.step, r.time, r.values = n, t1, self._values(x, t1)
                    raise
                if fired:
                    self.firings += fired
                    damp = int(o.damp_steps)
                if n % every == 0 or n == nsteps:
                    rec_t[k_rec] = t1
                    rec_x[k_rec] = x
                    k_rec += 1
                if self.progress is not None and n % report_every == 0:
                    self.progress(n / nsteps)
        except RunError as exc:
            reason = exc
        except KeyboardInterrupt:
            reason = RunError(f"interrupted at t = {self.t:.9g} s")
        return self._finish(rec_t[:k_rec], rec_x[:k_rec], reason, _time.perf_counter() - t0_wall)

    def _rows(self, f, ts, xs, out: np.ndarray) -> np.ndarray:
        """out[k] = f(xs[k], ts[k]) for every sample (a native f), in one compiled loop."""
        return _native_rows(f, ts, xs, out)

    def _values(self, x: np.ndarray, t: float) -> dict[str, float]:
        """Every place of the net by name at the point x (for a restart)."""
        full = self._all_places(np.array([t]), x[None, :].copy())[0]
        return dict(zip(self.s.layout.all_names, (float(v) for v in full)))

    def _all_places(self, ts, xs) -> np.ndarray:
        """Every place of the net (eliminated ones computed back) at the recorded samples."""
        s = self.s
        full = np.empty((len(ts), len(s.layout.all_names)))
        if s.functions.backend == "numba":
            # native functions: a NaN where Python raises, found by the caller's check
            return self._rows(s.functions.f_all, ts, xs, full)
        buf = np.zeros(len(s.layout.all_names))
        for k in range(len(ts)):
            try:
                full[k] = s.functions.f_all(xs[k], ts[k], buf)
            except (ArithmeticError, ValueError):
                # the plain-Python path raises where numba gives NaN: find the place that failed
                for j, nm in enumerate(s.layout.all_names):
                    e = s.functions.elim_exprs.get(nm)
                    try:
                        full[k, j] = (xs[k, s.layout.index[nm]] if e is None
                                      else codegen_eval(e, xs[k], ts[k], s))
                    except (ArithmeticError, ValueError):
                        full[k, j] = np.nan
        return full

    def _finish(self, ts, xs, reason: RunError | None, wall: float, final: bool = True) -> Result:
        """Check every place at the recorded samples, then build (and raise) the result.

        A place that the solver eliminated (computed back from the others) and that nothing
        else uses can go bad without disturbing the solve: it is found here, and the result is
        cut at its last good sample, as for a NaN in a solved place."""
        full = self._all_places(ts, xs)
        bad = np.flatnonzero(~np.all(np.isfinite(full), axis=1))
        if len(bad):
            k = int(bad[0])
            j = int(np.flatnonzero(~np.isfinite(full[k]))[0])
            name = self.s.layout.all_names[j]
            origin = next((p.origin for p in self.s.layout.net.places if p.name == name), None)
            reason = RunError(f"the value of place '{name}'" + (f" ({origin})" if origin else "")
                              + f" became {full[k, j]} at t = {ts[k]:.9g} s", hint="a division by "
                              "zero or a function outside its domain (sqrt or log of a negative "
                              "value)")
            ts, xs, full = ts[:k], xs[:k], full[:k]
        inexact = None
        if final and reason is None and self.s.functions.relations:
            # explicit formulas computed some places: are they as accurate as the solved ones?
            from .accuracy import inexact_place, unmet_relation
            s = self.s
            tables = {tb.name: (tb.xs, tb.ys) for tb in s.layout.net.tables}
            nums = s.functions.nums
            inexact = (inexact_place(s.functions.elim_exprs, list(s.layout.names), ts, xs,
                                     self.o.rtol, self.o.atol, tables, nums)
                       or unmet_relation(s.functions.relations, list(s.layout.all_names), ts, full,
                                         self.o.rtol, self.o.atol, tables, nums))
        result = self._result(ts, xs, reason is None and inexact is None, wall,
                              str(reason.diagnostics[0].message) if reason else None, full)
        if inexact is not None:
            raise _Inexact(inexact, result)
        if reason is not None:
            raise RunError(reason.diagnostics[0].message, partial=result,
                           hint=reason.diagnostics[0].hint)
        return result

    def _result(self, ts, xs, complete, wall, reason, full) -> Result:
        s = self.s
        cols: dict[str, np.ndarray] = {"time": ts}
        if s.layout.output_names:
            outs = np.empty((len(ts), len(s.layout.output_names)))
            if s.functions.backend == "numba":
                self._rows(s.functions.f_out, ts, xs, outs)
            else:
                for k in range(len(ts)):
                    try:
                        outs[k] = s.functions.f_out(xs[k], ts[k], self.obuf)
                    except (ArithmeticError, ValueError):
                        outs[k] = np.nan
            for j, nm in enumerate(s.layout.output_names):
                cols[nm] = outs[:, j].copy()
        else:
            for j, nm in enumerate(s.layout.all_names):
                cols[nm] = full[:, j] if len(ts) else np.zeros(0)
        meta = {"complete": complete, "steps": int(self.step_no), "step": self.o.step,
                "stop": self.o.stop, "t_end": float(ts[-1]) if len(ts) else self.o.start,
                "newton_iterations": int(self.newton_iters), "firings": int(self.firings),
                # firing instants located within a step, and the steps taken as parts of one
                "events_located": int(self.located), "part_steps": int(self.parts),
                # grid steps taken in sub-steps after a failed Newton, and those sub-steps
                "substepped_steps": int(self.substepped), "substeps": int(self.substeps),
                "factorisations": int(self.nfactor),
                "markings": len(self.markings) if self.STEPPING.startswith("python") else None,
                "wall_time_s": wall, "source": s.layout.net.source_name, "backend": s.functions.backend,
                "places_solved": s.n, "places": len(s.layout.all_names), "stepping": self.STEPPING,
                "jacobian_refreshes": int(getattr(self, "refreshes", 0)),
                # the step from which the kernel factorised and solved with generated code
                "generated_lu_from_step": self.generated_lu_from,
                "states": int(np.sum(s.layout.is_state)),
                # the grid (_grid): the last step's length (shorter when the stop time is not a
                # whole number of steps) and the steps between samples; what was done, in warnings
                "last_step": getattr(self, "h_last", self.o.step),
                "sample_every_steps": getattr(self, "every", 1),
                "warnings": list(s.diagnostics.warnings) + list(getattr(self, "grid_notes", ()))}
        if getattr(self, "init_stages", None):
            # consistent initialisations that Newton alone did not solve, and how they were
            meta["initialisation"] = list(self.init_stages)
        if s.diagnostics.index_reduction.changed:
            meta["index_reduction"] = s.diagnostics.index_reduction.as_meta()
        if s.diagnostics.build:
            # whether the run reused a build of the process, and the parameters whose values
            # need a new build (stepping/build.py)
            meta["build"] = {k: s.diagnostics.build[k] for k in BUILD_META
                             if k in s.diagnostics.build}
        meta["units"] = _column_units(s.layout.net, list(cols))
        if reason:
            meta["error"] = reason
        return Result(cols, meta)


def _column_units(net: Net, columns: list[str]) -> dict[str, str]:
    """The unit of each result column the net knows: a place's, or an output that reads one
    place (``.output ia = M1.ia``); other expressions have none here."""
    unit = {p.name: p.unit for p in net.places if p.unit}
    out = {"time": "s"}
    exprs = {o.name: o.expr for o in net.outputs}
    for c in columns:
        e = exprs.get(c)
        name = e.name if isinstance(e, E.Sym) else (c if not exprs else None)
        if name in unit:
            out[c] = unit[name]
    return out


def run_options(net: Net, step: float | None = None, stop: float | None = None,
                interval: float | None = None, **kw) -> RunOptions:
    """Options from the net's ``[analysis]`` section, overridden by the arguments."""
    a = net.analysis_dict
    step = step if step is not None else a.get("step")
    stop = stop if stop is not None else a.get("stop")
    if step is None or stop is None:
        raise UsageError("no step or stop time: add '.tran step=... stop=...' to the netlist or "
                         "give --step and --stop")
    if interval is None:
        interval = a.get("interval")
        if interval is not None and interval < step:
            interval = None
    # every other setting of the net sets the RunOptions field its row names (settings.py)
    from ..compiler.settings import BY_NAME, RUN_KINDS
    extra = {BY_NAME[k].field: BY_NAME[k].type(v) for k, v in a.items()
             if k not in ("step", "stop", "interval") and BY_NAME[k].kind in RUN_KINDS}
    extra.update(kw)
    return RunOptions(step=float(step), stop=float(stop), interval=interval, **extra)


def simulate(net: Net, overrides: Mapping[str, float] | None = None,
             options: RunOptions | None = None, progress: Callable[[float], None] | None = None,
             system: System | None = None, on_fire: Callable | None = None) -> Result:
    """Run ``net`` (a pure function of the net, the overrides and the options).

    ``on_fire(t, names, x_before, x_after)``, if given, is called after the firings of each step.
    """
    opts = options or run_options(net)
    try:
        return _simulate(net, overrides, opts, progress, system, on_fire)
    except _Inexact as exc:
        if system is not None:  # the caller chose the system: say so, do not swap it
            raise RunError(exc.place.message(), partial=exc.partial,
                           hint="build the system with explicit=False (every place solved)") from None
        lost, inexact_result = exc.place, exc.partial
    # the explicit formulas lose accuracy on this net's values: every place solved by the
    # pivoted, equilibrated LU instead (the aliases, exact, stay eliminated)
    try:
        result = _simulate(net, overrides, opts, progress,
                           build_system(net, overrides, built_for(opts.backend), explicit=False,
                                        reuse=True),
                           on_fire)
    except _Inexact as exc:
        raise RunError(exc.place.message(), partial=exc.partial) from None
    except RunError as err:
        raise RunError(f"{lost.message()}; with every place solved instead: "
                       f"{err.diagnostics[0].message}",
                       partial=err.partial if err.partial is not None else inexact_result,
                       hint=err.diagnostics[0].hint) from None
    note = f"{lost.message()}; the run was taken again with every place solved"
    result.meta["warnings"] = list(result.meta.get("warnings", [])) + [note]
    result.meta["explicit_elimination"] = f"abandoned ({lost.subject})"
    return result


def _simulate(net: Net, overrides: Mapping[str, float] | None, opts: RunOptions,
              progress: Callable[[float], None] | None, system: System | None,
              on_fire: Callable | None) -> Result:
    sysm = system or build_system(net, overrides, built_for(opts.backend), reuse=True)
    o = opts
    start_note = None
    if o.from_op:
        # every derivative zero at t = start: the places there, then the run as from initial values
        from ..analyses.op import operating_point
        op = operating_point(net, overrides, o.start, system=sysm)
        sysm = dataclasses.replace(sysm, matrices=dataclasses.replace(
            sysm.matrices, init=np.array(op.x, float)))
        start_note = f"the operating point at t = {o.start:g} s ({op.stage})"
    # a firing may change which states the relations tie (an ideal switch closing between two
    # capacitors): the run then goes on from that point in the system reduced for the new
    # marking, its states projected onto the new constraints (the charge is shared at the
    # closing); each marking's system is built once
    systems = {sysm.layout.reduced_for: sysm}
    parts: list[Result] = []
    times: list[float] = []
    segment = None
    while True:
        native = False
        if opts.backend in ("auto", "native") and on_fire is None and segment is None:
            # auto weighs the run's length; native steps any net it can
            native_why = _native_why(sysm, opts if opts.backend == "auto" else None)
            if native_why is not None and opts.backend == "native":
                raise UsageError(f"--backend native cannot step this net: {native_why}",
                                 hint="use --backend numba (or auto, which chooses)")
            native = native_why is None
        if native:
            run: _Run = _NativeRun(sysm, opts, progress)
        elif sysm.functions.kernel is not None and 0 < sysm.n <= KERNEL_LIMIT and on_fire is None:
            run = _CompiledRun(sysm, opts, progress)
        else:
            run = _Run(sysm, opts, progress, on_fire)
        run.overrides = overrides
        try:
            try:
                result = run.run(segment)
            except _NativeGaveUp as gave_up:
                # what the native loop leaves to the kernel (see native_loop.py): the run again
                # from the start, with sub-steps, scaled pivoting and the errors that name things
                run = _CompiledRun(sysm, opts, progress)
                run.overrides = overrides
                result = run.run(segment)
                result.meta["native_loop"] = str(gave_up)
        except _Restructure as r:
            parts.append(r.partial)
            times.append(r.time)
            key = tuple(int(v) for v in r.marking)
            if key not in systems:
                mk = {md.name: int(v) for md, v in zip(net.modes, key)}
                systems[key] = build_system(net, overrides, built_for(opts.backend), marking=mk,
                                            reuse=True)
            sysm = systems[key]
            segment = _Segment(r.step, sysm.functions.start_from(r.values), np.array(key, np.int64),
                               r.time)
            continue
        except RunError as err:
            if parts and err.partial is not None:
                err.partial = _joined(parts + [err.partial], times)
            if start_note and err.partial is not None:
                err.partial.meta["initial_point"] = start_note
            raise
        out = _joined(parts + [result], times) if parts else result
        if start_note:
            out.meta["initial_point"] = start_note
        return out


@dataclass(frozen=True)
class _Segment:
    """Where a run restarts: the step, the solved places' values there, the marking."""

    step: int
    x0: np.ndarray
    marking: np.ndarray
    time: float | None = None  # [s], when not the time of step ``step`` (a located firing)


class _Inexact(Exception):
    """A run whose places computed by explicit formulas are not determined to the tolerance
    (:mod:`.accuracy`): :func:`simulate` takes it again with every place solved."""

    def __init__(self, place, partial: Result):
        super().__init__(place.message())
        self.place = place
        self.partial = partial


class _Restructure(Exception):
    """A firing led to a marking whose relations tie other states than the system's."""

    def __init__(self, marking: np.ndarray):
        super().__init__("restructure")
        self.marking = marking
        self.partial: Result | None = None
        self.step = 0
        self.time = 0.0  # [s], the instant of the firing
        self.values: dict[str, float] = {}


_SUMMED = ("newton_iterations", "firings", "factorisations", "jacobian_refreshes", "wall_time_s",
           "events_located", "part_steps", "substepped_steps", "substeps")


def _joined(parts: list[Result], times: list[float]) -> Result:
    """The results of the segments of a run, one after the other; ``times``: where each
    segment after the first began [s]."""
    cols = {k: np.concatenate([p.columns[k] for p in parts]) for k in parts[-1].columns}
    meta = dict(parts[-1].meta)
    for k in _SUMMED:
        if all(isinstance(p.meta.get(k), (int, float)) for p in parts):
            meta[k] = sum(p.meta[k] for p in parts)
    meta["restructures"] = len(parts) - 1
    meta["restructured_at"] = times
    # when the structure changed, and the states of each stretch
    meta["warnings"] = list(parts[0].meta.get("warnings", []))
    return Result(cols, meta)


def _native_rows(f, ts, xs, out: np.ndarray) -> np.ndarray:
    """out[k] = f(xs[k], ts[k]) for every sample, in one compiled loop (native f)."""
    from .kernel import apply_rows
    apply_rows(f, np.ascontiguousarray(xs, float), np.ascontiguousarray(ts, float), out)
    return out


# the cost model that decides whether the generated LU pays (measured on this kind of machine,
# llvmgen's notes): compiling costs about LU_COMPILE_BASE + LU_COMPILE_PER_FLOP per multiply-add
# of the factorisation; it saves about LU_SAVED_PER_FLOP per multiply-add at each factorisation
# and LU_SAVED_PER_NNZ per non-zero of the factors at each solve
LU_COMPILE_BASE = 0.04
LU_COMPILE_PER_FLOP = 1.5e-4
LU_SAVED_PER_FLOP = 2e-9
LU_SAVED_PER_NNZ = 1e-9
# and never beyond this many multiply-adds (straight-line code of that size takes LLVM minutes
# and gigabytes, whatever the run would win back)
LU_MAX_FLOPS = 200_000


def _generated_lu(s: System, sl, pat, carried, none, stats: np.ndarray, steps_done: int,
                  steps_left: int, flops_seen: dict):
    """Native code for the sparse LU of the kernel's trapezoidal slot of the current marking, in
    the row order and pattern the kernel found for it (:func:`eleves_cir.codegen.llvm.compile_lu`):
    a :class:`~eleves_cir.stepping.kernel.GeneratedLU`, or ``none`` when there is no such slot,
    or when the rest of the run would not win back the compile time, at the rates of
    factorisations and solves (Newton iterations) of the steps done so far (asked again after
    each chunk: a run's first steps are often its easiest; flops_seen keeps the multiply-adds of
    the patterns already counted). The slots (sl: kernel.Slots) of that row order are switched
    to the generated code, which does the kernel's operations in the kernel's order: the numbers
    are the same to the bit either way. pat: the kernel's Pattern, carried: its Carried."""
    from ..codegen.llvm import compile_lu, lu_flops
    from .kernel import KS_CACHE_SLOT, KS_CACHE_VER, KS_MVER, ST_FACTORISATIONS, ST_NEWTON, GeneratedLU
    LUv, LUc, Lptr, Uptr, perm, dinv = sl.LUv, sl.LUc, sl.Lptr, sl.Uptr, sl.perm, sl.dinv
    slot_mark, slot_used, slot_gen, kstate = sl.mark, sl.used, sl.gen, carried.kstate
    n = s.n
    nm = slot_mark.shape[1] - 1
    # the cached trapezoidal slot (step kind 1), if it is for the current marking
    slot = int(kstate[KS_CACHE_SLOT + 1])
    if n == 0 or slot < 0 or kstate[KS_CACHE_VER + 1] != kstate[KS_MVER] or not slot_used[slot]:
        return none
    nnz = int(Lptr[slot, n])
    key = (slot, nnz, perm[slot].tobytes())
    if key not in flops_seen:
        flops_seen[key] = lu_flops(Lptr[slot], Uptr[slot], LUc[slot, :nnz])
    flops = flops_seen[key]
    if flops > LU_MAX_FLOPS:
        return none
    per_step = (stats[ST_FACTORISATIONS] * flops * LU_SAVED_PER_FLOP
                + stats[ST_NEWTON] * nnz * LU_SAVED_PER_NNZ) / max(steps_done, 1)
    if per_step * steps_left < LU_COMPILE_BASE + LU_COMPILE_PER_FLOP * flops:
        return none
    act = np.flatnonzero(s.active(slot_mark[slot, :nm])).astype(np.int64)
    order = perm[slot].copy()
    # the terms of each row of P·J, in the order of the kernel's _scatter_row
    rows = []
    # the entries of G and D that depend on parameters are run-time numbers of the generated
    # code too (kinds 3 and 4, the values in its vector): the code of one pattern then serves
    # every value of the parameters, and a sweep does not compile it again
    Gm, Dm = s.matrices.runtime if s.matrices.runtime is not None else (None, None)
    values: list[float] = []

    def term(col: int, kind: int, v: float, runtime: bool) -> tuple[int, int, float]:
        if not runtime:
            return col, kind, v
        values.append(v)
        return col, kind + 3, float(len(values) - 1)

    for i in range(n):
        r = act[order[i]]
        terms = [term(int(pat.Gc[q]), 0, float(pat.Gv[q]), Gm is not None and bool(Gm[r, pat.Gc[q]]))
                 for q in range(pat.Gp[r], pat.Gp[r + 1])]
        terms += [term(int(pat.Dc[q]), 1, float(pat.Dv[q]), Dm is not None and bool(Dm[r, pat.Dc[q]]))
                  for q in range(pat.Dp[r], pat.Dp[r + 1])]
        terms += [(int(pat.jc[q]), 2, float(q)) for q in range(pat.jp[r], pat.jp[r + 1])]
        rows.append(terms)
    f_fac, f_sol = compile_lu(n, order, rows, Lptr[slot].copy(), Uptr[slot].copy(),
                              LUc[slot, :nnz].copy(), values=values)
    for k in range(LUv.shape[0]):
        if (slot_used[k] and slot_mark[k, nm] != 0 and np.array_equal(perm[k], order)
                and np.array_equal(slot_mark[k, :nm], slot_mark[slot, :nm])):
            LUv[k, nnz:nnz + n] = dinv[k]
            slot_gen[k] = True
    return GeneratedLU(f_fac, f_sol, order, act)


def _csr(M: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    c = sp.csr_matrix(M)
    c.sort_indices()
    return c.indptr.astype(np.int64), c.indices.astype(np.int64), c.data.astype(float)


def _ragged(lists) -> tuple[np.ndarray, np.ndarray]:
    ptr = np.zeros(len(lists) + 1, np.int64)
    for k, li in enumerate(lists):
        ptr[k + 1] = ptr[k] + len(li)
    idx = np.array([i for li in lists for i in li], np.int64)
    return ptr, idx


class _CompiledRun(_Run):
    """The same run as :class:`_Run`, with its time loop in the compiled kernel. Steps run in
    chunks, so that a progress bar and Ctrl-C get a word in between. The kernel's factorisations
    and choices live in a workspace kept across the chunks: the steps, and the results to the
    bit, do not depend on where the chunks end (which depends on the machine's speed)."""

    FIRST_CHUNK = 2000    # steps of the first chunk
    CHUNK_SECONDS = 0.2   # later chunks grow towards this much work each

    STEPPING = "compiled kernel"

    def run(self, segment: _Segment | None = None) -> Result:
        from .jitcache import load_kernel, notice
        channel = notice()
        load_kernel(channel if channel is not None else (lambda _msg: None))  # a word if it compiles
        from . import kernel as K
        o, s = self.o, self.s
        lay, fn = s.layout, s.functions
        h = o.step
        nsteps, every, nrec = self._grid()
        n = s.n
        Gp, Gc, Gv = _csr(s.matrices.G)
        Dp, Dc, Dv = _csr(s.matrices.D)
        rmp, rmi = _ragged(lay.row_modes)
        eip, eii = _ragged(lay.event_in)
        eop, eoi = _ragged(lay.event_out)
        has_nl = np.zeros(len(lay.transition_names), np.bool_)
        has_nl[lay.nl_rows] = True
        jr = lay.jac_rows.astype(np.int64)
        jc = lay.jac_cols.astype(np.int64)
        # the derivative entries are generated row by row: their row pointer per transition
        assert np.all(np.diff(jr) >= 0)
        jp = np.searchsorted(jr, np.arange(len(lay.transition_names) + 1)).astype(np.int64)
        model = K.Model(f_src=fn.f_src, f_nl=fn.f_nl, f_jac=fn.f_jac, f_guard=fn.f_guard,
                        f_res=fn.f_res)
        pat = K.Pattern(is_state=lay.is_state, Gp=Gp, Gc=Gc, Gv=Gv, Dp=Dp, Dc=Dc, Dv=Dv, jr=jr, jp=jp,
                        jc=jc, row_mode_ptr=rmp, row_mode_idx=rmi, has_nl=has_nl)
        events = K.Events(in_ptr=eip, in_idx=eii, out_ptr=eop, out_idx=eoi)
        opts = K.Options(rtol=float(o.rtol), atol=float(o.atol), max_newton=int(o.max_newton),
                         max_firings=int(o.max_firings), damp_steps=int(o.damp_steps),
                         every=int(every), locate=1 if o.locate_events else 0, href=float(o.step))
        # the point, the marking and the kernel's choices, kept between chunks; after a firing
        # that changed the structure, the damped steps due after it
        carried = K.carried(segment.x0 if segment else s.matrices.init,
                            segment.marking if segment else lay.marking0,
                            damp=int(o.damp_steps) if segment else 0)
        x, marking = carried.x, carried.marking
        rec = K.records(nrec, n)
        stats = rec.stats
        # each slot holds a dense n x n factorisation: bound the memory to about 200 MB
        nslots = max(2, min(64 if lay.mode_names else 4, int(2.5e7 // max(n * n, 1))))
        sl = K.workspace(n, len(lay.mode_names), nslots)
        # the generated LU: none until the first chunk has found a row order (never called then)
        none = K.GeneratedLU(fn.f_src, fn.f_src, np.zeros(0, np.int64), np.zeros(0, np.int64))
        gen = none
        flops_seen: dict = {}
        t0_wall = _time.perf_counter()
        krec = 0
        done = segment.step if segment else 0
        chunk = max(1, min(nsteps, self.FIRST_CHUNK))
        reason = None
        self.t = self._t(done)
        # the steps of the full length; a shorter last step (see _grid) is a call of its own
        nfull = nsteps if self.h_last == h else nsteps - 1
        # the steps with breakpoints (stepping/breakpoints.py): each taken in pieces
        breaks = self._break_steps(nsteps)
        later = sorted(breaks)  # (those before a restart's step are passed over below)

        def call(h_, tstart, step0, todo, total, init, predict):
            span = K.Span(h=float(h_), tstart=float(tstart), step0=int(step0), nsteps=int(todo),
                          nsteps_total=int(total), do_init=bool(init), predict=bool(predict))
            status, last, krec = fn.kernel(model, gen, pat, events, opts, span, sl, carried, rec)
            return K.KernelStatus(status), last, krec

        # a restart within a step (a located firing changed the structure, or an initialisation
        # there was handed to the robust path): initialised at its instant (not a sample), then
        # the rest of that step as a call of its own
        mid = None
        handed = None  # (time, marking) of the last initialisation handed to the robust path
        if segment is not None and segment.time is not None and segment.time != self._t(done):
            mid = segment.time
            self.t = mid
        try:
            first = True
            while first or done < nsteps:
                if mid is not None:
                    if first:
                        k0 = krec
                        todo = 0
                        status, last, krec = call(h, mid, 0, 0, 1, True, False)
                        krec, last = k0, done
                        carried.kstate[K.KS_RECORDS] = k0  # (its sample is not on the grid)
                    else:
                        carried.kstate[K.KS_FRESH] = 1  # its own factors (another step length)
                        want = (done + 1) % every == 0 or done + 1 == nsteps
                        todo = 1
                        status, last, krec = call(self._t(done + 1) - mid, mid, 0, 1,
                                                  1 if want else 2, False, False)
                        last = done + 1 if last >= 1 else done
                        mid = None
                elif not first and later and later[0] == done + 1:
                    todo = 1
                    try:
                        status, last, krec = self._break_step(call, K, carried, rec, done, krec,
                                                              breaks[done + 1], nsteps, every,
                                                              marking)
                    except RunError as exc:  # (the robust path's re-solve at a breakpoint)
                        self.step_no, reason = done + 1, exc
                        break
                    later.pop(0)
                elif done < nfull or (first and (done < nsteps or nfull == nsteps)):
                    todo = 0 if first else min(chunk, nfull - done)
                    while later and later[0] <= done:
                        later.pop(0)
                    if later and not first:
                        todo = min(todo, later[0] - 1 - done)
                    status, last, krec = call(h, o.start, done, todo, nsteps, first, bool(o.predictor))
                elif first:
                    # a restart at the end of the shorter last step: its initialisation at the stop
                    # time (the kernel's times are tstart + step·h)
                    todo = 0
                    status, last, krec = call(h, o.stop, 0, 0, 1, True, False)
                    last = done
                else:
                    # the shorter last step: step 1 of a call from the point before it, with its
                    # own factors (those kept are for the full step's matrix) and the plain first
                    # guess (the extrapolation assumes equal steps)
                    carried.kstate[K.KS_FRESH] = 1
                    t_prev = self._t(done)
                    todo = 1
                    status, last, krec = call(o.stop - t_prev, t_prev, 0, 1, 1, False, False)
                    last = nsteps if last >= 1 else done
                self.step_no = last
                self.t = self._t(last)
                if status == K.KernelStatus.INIT_FAILED:
                    # a consistent initialisation (at the start, or after a firing) that the
                    # kernel's Newton did not solve: damped Newton and the homotopies in Python
                    # (numerics) from the point before it, the states held; then the kernel
                    # initialises there again from that point and goes on
                    fail = K.failure(rec)
                    err = self._kernel_error(status, fail, rec.fired, stats, marking, last)
                    here = (fail.time, marking.tobytes())
                    if here == handed:
                        reason = err  # the kernel's Newton fails from the robust path's point too
                        break
                    handed = here
                    try:
                        x[:], extra = self._fallback_start(x.copy(), fail.time, marking, err)
                        stats[K.ST_NEWTON] += extra
                    except RunError as exc:
                        reason = exc
                        break
                    if mid is None:  # (a failed initialisation at a restart's instant keeps it)
                        t_last = self._t(last)
                        if abs(fail.time - t_last) > self._snap(t_last):
                            done, mid = last - 1, fail.time  # after a firing within step `last`
                        else:
                            done = last
                    first = True
                    continue
                if status != K.KernelStatus.DONE:
                    if (status in (K.KernelStatus.SINGULAR, K.KernelStatus.ACTIVE_ROWS)
                            and not s.index1(marking)):
                        # a firing changed which states are tied: the run goes on in the system
                        # reduced for the new marking (simulate); x is the point before it
                        self._counts(stats)
                        r = _Restructure(marking.copy())
                        r.partial = self._finish(rec.t[:krec], rec.x[:krec], None,
                                                 _time.perf_counter() - t0_wall, final=False)
                        r.step, r.time = last, self._t(last)
                        t_fire = K.failure(rec).time
                        if abs(t_fire - r.time) > self._snap(r.time):
                            # a firing located within step `last`: the restart is at its instant
                            r.step, r.time = last - 1, t_fire
                        r.values = self._values(x, r.time)
                        raise r
                    reason = self._failure_error(status, K.failure(rec), rec.fired, stats, marking,
                                                 last)
                    break
                if not first:
                    done += todo
                    if gen is none and done < nfull:
                        gen = _generated_lu(s, sl, pat, carried, none, stats, done, nfull - done,
                                            flops_seen)
                        if gen is not none:
                            self.generated_lu_from = done
                    if self.progress is not None:
                        self.progress(done / nsteps)
                    el = _time.perf_counter() - t0_wall
                    if el > 0:
                        # at most 4 times longer each time: the generated LU is weighed again soon
                        chunk = int(min(max(chunk, done / el * self.CHUNK_SECONDS), 4 * chunk, 10 ** 7))
                first = False
        except KeyboardInterrupt:
            reason = RunError(f"interrupted at t = {self.t:.9g} s")
        self._counts(stats)
        return self._finish(rec.t[:krec], rec.x[:krec], reason, _time.perf_counter() - t0_wall)

    def _break_step(self, call, K, carried, rec, done: int, krec: int,
                    breaks: list[tuple[float, bool]], nsteps: int, every: int, marking):
        """Grid step done + 1 in pieces through its breakpoints, as _Run._through takes it: for
        each, a one-step call to just before it (its own factors, its sample dropped), an
        initialisation just after it (the states held; a failed one solved by the robust
        path here, whose RunError is the run's), then the rest of the step. Returns the
        kernel's (status, last, krec), last the grid step reached (that step on a failure, as
        the reference counts it)."""
        from .breakpoints import pieces, right
        k = done + 1
        t1 = self._t(k)
        cuts, rest = pieces(self._t(done), t1, breaks)
        for start, _h, te, b in cuts:
            h1 = te - start  # (the kernel's time is tstart + h: its length, not past the end)
            while start + h1 > te:
                h1 = math.nextafter(h1, 0.0)
            carried.kstate[K.KS_FRESH] = 1  # (factors of this length)
            status, _, _ = call(h1, start, 0, 1, 2, False, False)
            carried.kstate[K.KS_RECORDS] = krec  # (not a sample)
            if status != K.KernelStatus.DONE:
                return status, k, krec
            self.t = b
            status, _, _ = call(self.o.step, right(b), 0, 0, 1, True, False)
            carried.kstate[K.KS_RECORDS] = krec
            if status == K.KernelStatus.INIT_FAILED:
                fail = K.failure(rec)
                err = self._kernel_error(status, fail, rec.fired, rec.stats, marking, k)
                carried.x[:], extra = self._fallback_start(carried.x.copy(), right(b), marking,
                                                           err)
                rec.stats[K.ST_NEWTON] += extra
                # the kernel takes the robust path's point as its own (an initialisation there)
                status, _, _ = call(self.o.step, right(b), 0, 0, 1, True, False)
                carried.kstate[K.KS_RECORDS] = krec
            if status != K.KernelStatus.DONE:
                return status, k, krec
        want = k % every == 0 or k == nsteps
        if rest is None:
            if want:  # (the point after the jump)
                rec.t[krec], rec.x[krec] = t1, carried.x
                krec += 1
                carried.kstate[K.KS_RECORDS] = krec
        else:
            carried.kstate[K.KS_FRESH] = 1  # (factors of this length)
            status, _, krec = call(rest[1], rest[0], 0, 1, 1 if want else 2, False, False)
            if status != K.KernelStatus.DONE:
                return status, k, krec
            if want:
                rec.t[krec - 1] = t1  # (the grid's time, not the rest's start + its length)
        carried.kstate[K.KS_FRESH] = 1  # (the next steps' own factors, of the grid step)
        return K.KernelStatus.DONE, k, krec

    def _fallback_start(self, x: np.ndarray, t: float, marking: np.ndarray,
                        err: RunError) -> tuple[np.ndarray, int]:
        """The consistent point at t from x (the states held) when the kernel's Newton did not
        find it (numerics.consistent_fallback on the system's own equations), and the Newton
        iterations that took."""
        s = self.s
        act = s.active(marking)
        Ga, Da = numerics.row_matrices(self.ws, act)
        nl_rows = s.layout.nl_rows
        nl_active = bool(len(nl_rows) and np.any(act[nl_rows]))
        residual, jacobian, z0, unpack = numerics.init_equations(self.ws, x, t, Ga, Da, act,
                                                                 nl_active)
        z, stage = numerics.consistent_fallback(self.ws, residual, jacobian, z0, x, t, marking,
                                                self.o, err, self.overrides)
        self.init_stages.append(f"t = {t:.9g} s: {stage.describe()}")
        return unpack(z)[0], stage.iterations

    def _counts(self, stats: np.ndarray) -> None:
        from . import kernel as K
        self.newton_iters = int(stats[K.ST_NEWTON])
        self.nfactor = int(stats[K.ST_FACTORISATIONS])
        self.firings = int(stats[K.ST_FIRINGS])
        self.refreshes = int(stats[K.ST_REFRESHES])
        self.located = int(stats[K.ST_LOCATED])
        self.parts = int(stats[K.ST_PARTS])
        self.substepped = int(stats[K.ST_SUBSTEPPED])
        self.substeps = int(stats[K.ST_SUBSTEPS])

    def _failure_error(self, status, fail, fired_log, stats, marking, step) -> RunError:
        """:meth:`_kernel_error`, and for a step that failed in sub-steps, how far it halved."""
        err = self._kernel_error(status, fail, fired_log, stats, marking, step)
        return _halved(err, fail.halvings, fail.substep) if fail.halvings else err

    def _kernel_error(self, status, fail, fired_log, stats, marking, step) -> RunError:
        """The error a failed call of the kernel stands for: status a KernelStatus, fail its
        account (kernel.Failure)."""
        from .kernel import ST_FIRINGS, KernelStatus
        s = self.s
        lay = s.layout
        t = fail.time
        if status in (KernelStatus.NEWTON_FAILED, KernelStatus.INIT_FAILED):
            row = fail.row
            origin = lay.transition_origins[row]
            if not np.isfinite(fail.size):
                return _nan_error(lay.transition_names[row], origin, t, step)
            return RunError(
                f"Newton did not converge at t = {t:.9g} s (step {step}, {fail.iterations} iterations, "
                f"residual norm {fail.size:.3g}); largest residual in relation "
                f"'{lay.transition_names[row]}'" + (f" ({origin})" if origin else ""),
                hint="try a smaller step, or check that relation for a discontinuity")
        if status == KernelStatus.SINGULAR and fail.nonfinite:
            row, col = fail.row, fail.place
            origin = lay.transition_origins[row]
            return RunError(f"the derivative of relation '{lay.transition_names[row]}'"
                            + (f" ({origin})" if origin else "")
                            + f" with respect to '{lay.names[col]}' is not a number at t = {t:.9g} s "
                            f"(step {step})", hint="a function used at a point where it has no "
                            "derivative (sqrt at 0, a division by zero): guard it with if(); or "
                            "an exponential that overflowed at a Newton iterate far from the "
                            "solution: a smaller step")
        if status in (KernelStatus.SINGULAR, KernelStatus.ACTIVE_ROWS):
            return self._singular(marking, t)
        if status == KernelStatus.NOT_FINITE:
            return RunError(f"the value of place '{lay.names[fail.place]}' became non-finite at "
                            f"t = {t:.9g} s (step {step})",
                            hint="a division by zero or an unstable model; try a smaller step")
        if status == KernelStatus.ACCURACY_LOST:
            return _accuracy_error(lay.transition_names[fail.row], lay.transition_origins[fail.row],
                                   lay.names[fail.place], t, step, fail.size, fail.iterations)
        assert status == KernelStatus.CHATTERING, status
        k = int(stats[ST_FIRINGS])
        ne = len(lay.event_names)
        recent = [int(fired_log[i % len(fired_log)]) for i in range(max(0, k - 2 * ne - 2), k)]
        names = sorted({lay.event_names[e] for e in recent})
        desc = ", ".join(f"{nm} ({lay.event_origins[lay.event_names.index(nm)]})" for nm in names)
        return RunError(f"the discrete net keeps firing at t = {t:.9g} s (chattering): more than "
                        f"{self.o.max_firings} firings in one step, among: {desc}",
                        hint="the guards of these transitions re-enable each other; add hysteresis "
                        "or make them exclusive")


# ---------------------------------------------------------------------------------------------
# the native loop (stepping/native.py): nets without events, loaded without numba

def _native_why(system: System, opts: RunOptions | None = None) -> str | None:
    """Why the native loop cannot step ``system`` (None: it can); with ``opts``, also when its
    cost model finds the run too long for it (the kernel's chord Newton is faster then)."""
    from .native import eligible
    act = system.active(system.layout.marking0)
    nsteps = None
    if opts is not None and opts.step > 0:
        nsteps = int(math.ceil((opts.stop - opts.start) / opts.step))
    return eligible(system, int(act.sum()) if bool(act.all()) else -1, nsteps)


class _NativeGaveUp(Exception):
    """The native loop met what it leaves to the kernel (stepping/native_loop.py)."""


class _NativeRun(_Run):
    """The run of :class:`_Run` for a net without events in one marking, its time loop in the
    native loop (stepping/native.py, native_loop.py): the consistent start here, in Python, as
    the reference makes it; then the steps in chunks (a progress bar and Ctrl-C get a word in
    between; the steps do not depend on where the chunks end). What the loop leaves to the
    kernel (a lost pivot, grown factors, a refinement or Newton that does not settle, a value
    not finite) raises :class:`_NativeGaveUp`, and the kernel runs the net from the start."""

    STEPPING = "native loop"
    FIRST_CHUNK = 2000    # steps of the first chunk
    CHUNK_SECONDS = 0.2   # later chunks grow towards this much work each

    def _rows(self, f, ts, xs, out: np.ndarray) -> np.ndarray:
        return self.loop.rows(f, xs, ts, out)

    def _result(self, ts, xs, complete, wall, reason, full) -> Result:
        result = super()._result(ts, xs, complete, wall, reason, full)
        result.meta["backend"] = "native"
        return result

    def run(self, segment: _Segment | None = None) -> Result:
        from . import native as N
        from .jitcache import notice
        o, s = self.o, self.s
        self.loop = N.loop(notice())
        nsteps, every, nrec = self._grid()
        n = s.n
        lay = s.layout
        rec_t = np.empty(nrec)
        rec_x = np.empty((nrec, n))
        self.t = o.start
        self.step_no = 0
        t0_wall = _time.perf_counter()
        reason = None
        self.set_marking(lay.marking0.astype(int))
        x = s.matrices.init.astype(float).copy()
        iv = np.zeros(N.I_LEN, np.int64)
        fv = np.zeros(N.F_LEN)
        try:
            x, xd = self.consistent(x, o.start)
            rec_t[0], rec_x[0] = o.start, x
            x = np.ascontiguousarray(x, float).copy()
            xd = np.ascontiguousarray(xd, float).copy()
            G = np.ascontiguousarray(s.matrices.G, float)
            D = np.ascontiguousarray(s.matrices.D, float)
            jr = np.ascontiguousarray(lay.jac_rows, np.int64)
            jc = np.ascontiguousarray(lay.jac_cols, np.int64)
            work = np.zeros(N.work_size(n, len(jr)))
            piv = np.zeros(2 * n, np.int64)
            fn = s.functions
            pv = np.zeros(N.P_LEN, np.uint64)
            for slot, arr in ((N.P_G, G), (N.P_D, D), (N.P_X, x), (N.P_XD, xd), (N.P_JROWS, jr),
                              (N.P_JCOLS, jc), (N.P_RECT, rec_t), (N.P_RECX, rec_x),
                              (N.P_WORK, work), (N.P_PIV, piv)):
                pv[slot] = arr.ctypes.data
            pv[N.P_FSRC], pv[N.P_FNL], pv[N.P_FJAC] = (fn.f_src.address, fn.f_nl.address,
                                                       fn.f_jac.address)
            iv[N.I_N] = n
            iv[N.I_MAXNEWTON] = int(o.max_newton)
            iv[N.I_NL] = 1 if self.has_nl_active else 0
            iv[N.I_NJAC] = len(jr)
            iv[N.I_KREC] = 1
            fv[N.F_START], fv[N.F_GRID] = o.start, o.step
            fv[N.F_ATOL], fv[N.F_RTOL] = o.atol, o.rtol
            # the steps of the full length; a shorter last step (see _grid) is a call of its own
            nfull = nsteps if self.h_last == o.step else nsteps - 1
            done = 0
            chunk = max(1, min(nfull, self.FIRST_CHUNK))
            breaks = self._break_steps(nsteps)
            later = sorted(breaks)

            def steps(step0: int, count: int, h: float, t_own: float, record: bool = True):
                """A call of the loop: count steps from the grid point step0, of length h [s]
                (the last of them ending at t_own when it is not NaN)."""
                iv[N.I_STEP0], iv[N.I_NSTEPS] = step0, count
                fv[N.F_H], fv[N.F_T1] = h, t_own
                iv[N.I_EVERY], iv[N.I_LAST] = (every, nsteps) if record else (2 ** 62, -1)
                status = self.loop.step(iv, fv, pv)
                if status != N.OK:
                    raise _NativeGaveUp(
                        f"the native loop left the net to the kernel at t = "
                        f"{fv[N.F_FAILT]:.9g} s (step {int(iv[N.I_FAILSTEP])}): "
                        f"{N.STATUS_WHY.get(status, status)}")
                return int(iv[N.I_DONE])

            try:
                while done < nsteps:
                    while later and later[0] <= done:
                        later.pop(0)
                    if later and later[0] == done + 1:
                        # a step with breakpoints (stepping/breakpoints.py): to each, a re-solve
                        # just after it, then the rest of the step, as _Run._through does
                        from .breakpoints import pieces, right
                        k = done + 1
                        t1 = self._t(k)
                        cuts, rest = pieces(self._t(done), t1, breaks[k])
                        for _start, h, te, b in cuts:
                            steps(done, 1, h, te, record=False)
                            self.t = b
                            x[:], xd[:] = self.consistent(x.copy(), right(b))
                        if rest is not None:
                            steps(done, 1, rest[1], t1)
                        elif k % every == 0 or k == nsteps:  # (the point after the jump)
                            rec_t[iv[N.I_KREC]], rec_x[iv[N.I_KREC]] = t1, x
                            iv[N.I_KREC] += 1
                        done = k
                        self.step_no, self.t = done, t1
                        continue
                    last = done >= nfull
                    todo = 1 if last else min(chunk, nfull - done)
                    if later:
                        todo = min(todo, later[0] - 1 - done)
                    done += steps(done, todo, self.h_last if last else o.step,
                                  o.stop if last else math.nan)
                    self.step_no = done
                    self.t = self._t(done)
                    if self.progress is not None:
                        self.progress(done / nsteps)
                    el = _time.perf_counter() - t0_wall
                    if el > 0:
                        chunk = int(min(max(chunk, done / el * self.CHUNK_SECONDS), 4 * chunk,
                                        10 ** 7))
            except KeyboardInterrupt:
                reason = RunError(f"interrupted at t = {self.t:.9g} s")
        except RunError as exc:
            reason = exc
        self.newton_iters += int(iv[N.I_NEWTON])
        self.nfactor += int(iv[N.I_FACTORS])
        k_rec = int(iv[N.I_KREC])
        return self._finish(rec_t[:k_rec], rec_x[:k_rec], reason, _time.perf_counter() - t0_wall)
