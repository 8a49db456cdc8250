"""The numerics that the runs and the analyses share: plain functions on a
:class:`~eleves_cir.stepping.solver.System`, without a run.

- :class:`Workspace`: the buffers of the generated functions and a cache of factorisations, over
  one system: the nonlinear parts f(x, t), the sources s(t), the Jacobian G + ∂f/∂x (dense or
  sparse), the rows of a marking.  A run (:class:`~eleves_cir.stepping.solver._Run`) keeps one;
  ``elevesc op``, ``ac`` and ``linearize`` make their own.
- :func:`init_equations`: the consistent initialisation's equations (the states held; solved:
  the algebraic places and the state derivatives), the ones the transient solves at t = 0 and
  after each firing; :func:`dc_equations`: the equilibrium's (every derivative zero; solved: every
  place but the held ones).
- :func:`damped_newton`: Newton's method with a line search on the residual norm (the rows
  scaled by their Jacobian's largest entries, so that volts and amperes weigh alike).
- Homotopies (:func:`homotopy_path`), as SPICE does when Newton fails: source stepping (every
  source of the net scaled by λ from 0 to 1), then gmin stepping (a conductance to ground on every
  electrical node and a small damper on every rotational and translational node, from 1e-2
  down to 0 in stages).  They are built on an augmented net (:func:`augmented_net`) where λ and
  g are places held like states (``@lambda``, ``@gmin``: a relation ``der(@lambda) = 0``
  each): one reduction and one code generation serve every stage, and the sources that the
  reduction substituted into nonlinear parts (a source's 5 V inside a diode's exponential) are
  scaled too.  The path gives a starting point; the last Newton runs on the system itself.
- :func:`consistent_fallback`: what a run's consistent initialisation does when its Newton does
  not converge: damped Newton, then the homotopies, then the original error.  Nets whose plain
  Newton converges are not touched: their results stay the same to the bit.

The same held-place construction gives the small-signal inputs of ``elevesc linearize`` and
``ac`` (:func:`augmented_net`'s ``inputs``: a place ``@in.NAME`` added to the source of an
instance's relations).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..errors import RunError
from ..language import expr as E

HELD = "@"                    # the first character of the places and relations augmented_net adds
LAMBDA = "@lambda"            # the sources' scale of source stepping
GMIN = "@gmin"                # the conductance [S] (or damping [N·m·s/rad], [N·s/m]) of gmin stepping
HOLD_SUFFIX = ".hold"         # the relation der(place) = 0 of a held place
GMIN_START = 1e-2             # gmin stepping starts here ...
GMIN_END = 1e-12              # ... divides by GMIN_FACTOR down to here, then takes 0
GMIN_FACTOR = 10.0
DAMPED_ITERATIONS = 200       # damped Newton's budget (the plain Newton's is max_newton)
STAGE_ITERATIONS = 40         # Newton iterations at one stage of a homotopy
MIN_LAMBDA_STEP = 1e-6        # source stepping gives up below this step of λ


class NotConverged(RunError):
    """Newton's method did not converge (or its residual is not a number): the error a damped
    Newton or a homotopy may still answer."""


@dataclass(frozen=True)
class Stage:
    """How a solve succeeded: ``name`` is one of ``newton``, ``damped newton``, ``source
    stepping``, ``gmin stepping``; ``iterations`` counts the Newton iterations of every attempt;
    ``notes``: what was tried before."""

    name: str
    iterations: int
    notes: tuple[str, ...] = ()

    def describe(self) -> str:
        return f"{self.name} ({self.iterations} Newton iterations in all)"


# ---------------------------------------------------------------------------------------------
# the generated functions, with their buffers

class Workspace:
    """Buffers of the generated functions and a factorisation cache, over one system.

    ``f`` (the nonlinear parts), ``src`` (the sources) and ``jac`` (a base matrix plus ∂f/∂x)
    return views of buffers that the next call overwrites, as the run's loop wants them."""

    def __init__(self, system):
        s = system
        self.s = s
        self.m = len(s.layout.transition_names)
        self.n = s.n
        self.fbuf = np.zeros(self.m)
        self.sbuf = np.zeros(self.m)
        self.jbuf = np.zeros(len(s.layout.jac_rows))
        self.factors: dict[tuple, object] = {}
        self.nfactor = 0
        self._sparse: tuple | None = None

    # residual pieces --------------------------------------------------------------------------
    def f(self, x: np.ndarray, t: float) -> np.ndarray:
        """The nonlinear parts f(x, t) of every row (a row that fails to evaluate is NaN)."""
        self.fbuf[:] = 0.0
        try:
            return self.s.functions.f_nl(x, t, self.fbuf)
        except (ArithmeticError, ValueError):
            # as numba's error model does: a domain error or a division by zero is a NaN/Inf,
            # which the Newton loop then reports with the relation that produced it
            return self._nan_rows(x, t)

    def _nan_rows(self, x, t):
        from .system import codegen_eval
        out = np.zeros(self.m)
        for k, e in self.s.functions.nl_exprs:
            try:
                out[k] = codegen_eval(e, x, t, self.s)
            except (ArithmeticError, ValueError):
                out[k] = np.nan
        self.fbuf[:] = out
        return self.fbuf

    def src(self, t: float, step_no: int = 0) -> np.ndarray:
        """The sources s(t) of every row; a source that is not a number is a RunError."""
        from .solver import _nan_error
        from .system import codegen_eval
        self.sbuf[:] = 0.0
        try:
            return self.s.functions.f_src(self.fbuf, t, self.sbuf)
        except (ArithmeticError, ValueError):
            for k, e in self.s.functions.src_exprs:
                try:
                    self.sbuf[k] = codegen_eval(e, self.fbuf, t, self.s)
                except (ArithmeticError, ValueError):
                    self.sbuf[k] = np.nan
            bad = int(np.flatnonzero(~np.isfinite(self.sbuf))[0])
            name, origin = self.s.layout.transition_names[bad], self.s.layout.transition_origins[bad]
            raise _nan_error(name, origin, t, step_no) from None

    def jac(self, x: np.ndarray, t: float, base, rows_active: np.ndarray):
        """base plus the derivatives of the nonlinear parts at x (dense, or sparse as base);
        ``rows_active``: the rows of base (a boolean mask or indices of the system's rows)."""
        J = base.copy()
        if len(self.jbuf):
            try:
                vals = self.s.functions.f_jac(x, t, self.jbuf)
            except (ArithmeticError, ValueError):
                vals = np.full(len(self.jbuf), np.nan)
            if sp.issparse(base):
                lay = self.s.layout
                full = sp.csr_matrix((vals, (lay.jac_rows, lay.jac_cols)), shape=(self.m, self.n))
                return (J + full[rows_active]).tocsr()
            full = np.zeros((self.m, self.n))
            np.add.at(full, (self.s.layout.jac_rows, self.s.layout.jac_cols), vals)
            J += full[rows_active]
        return J

    def jac_values(self, x: np.ndarray, t: float) -> np.ndarray:
        """The values of ∂f/∂x at the system's (jac_rows, jac_cols), NaN where they fail."""
        if not len(self.jbuf):
            return self.jbuf
        try:
            return self.s.functions.f_jac(x, t, self.jbuf).copy()
        except (ArithmeticError, ValueError):
            return np.full(len(self.jbuf), np.nan)

    def sparse(self) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """G and D as CSR matrices (made once)."""
        if self._sparse is None:
            self._sparse = (sp.csr_matrix(self.s.matrices.G), sp.csr_matrix(self.s.matrices.D))
        return self._sparse

    def all_values(self, x: np.ndarray, t: float) -> np.ndarray:
        """Every place of the net (the eliminated ones computed back) at the point x."""
        s = self.s
        out = np.zeros(len(s.layout.all_names))
        x = np.ascontiguousarray(x, float)
        try:
            return s.functions.f_all(x, t, out)
        except (ArithmeticError, ValueError):
            from .system import codegen_eval
            for j, nm in enumerate(s.layout.all_names):
                e = s.functions.elim_exprs.get(nm)
                try:
                    out[j] = x[s.layout.index[nm]] if e is None else codegen_eval(e, x, t, s)
                except (ArithmeticError, ValueError):
                    out[j] = np.nan
            return out

    def factor(self, key, matrix: Callable[[], object], growth: bool = True):
        """The factors kept for ``key``, or those of matrix() (kept unless key is None); a
        singular matrix raises numpy's LinAlgError."""
        fac = self.factors.get(key) if key is not None else None
        if fac is None:
            self.nfactor += 1
            fac = factorise(matrix(), growth)
            if key is not None:
                self.factors[key] = fac
        return fac


class LU:
    """LU factors of a square matrix for the analyses and the fallbacks: LAPACK's partial
    pivoting below DENSE_LIMIT rows, SuperLU above (the run's own factors, with their growth
    checks, are :class:`~eleves_cir.stepping.solver._Factor`'s).  A pivot below 1e-13 of its
    column's largest entry, or not finite, is a singular matrix (numpy's LinAlgError)."""

    def __init__(self, A):
        import scipy.linalg as sla
        import scipy.sparse.linalg as spla

        from .solver import DENSE_LIMIT
        n = A.shape[0]
        if A.shape[0] != A.shape[1]:
            raise np.linalg.LinAlgError("not square")
        self.dense = n <= DENSE_LIMIT
        if self.dense:
            M = A.toarray() if sp.issparse(A) else np.asarray(A)
            if not np.all(np.isfinite(M)):
                raise np.linalg.LinAlgError("not finite")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", sla.LinAlgWarning)
                self.lu = sla.lu_factor(M, check_finite=False)
            if n:
                piv = np.abs(np.diag(self.lu[0]))
                big = np.max(np.abs(M), axis=0)
                if np.any((piv <= 1e-13 * big) | (piv == 0)) or not np.all(np.isfinite(piv)):
                    raise np.linalg.LinAlgError("singular")
        else:
            M = sp.csc_matrix(A)
            if not np.all(np.isfinite(M.data)):
                raise np.linalg.LinAlgError("not finite")
            try:
                self.lu = spla.splu(M)
            except RuntimeError as exc:  # "Factor is exactly singular"
                raise np.linalg.LinAlgError(str(exc)) from None

    def solve(self, b: np.ndarray) -> np.ndarray:
        import scipy.linalg as sla
        if self.dense:
            return sla.lu_solve(self.lu, b, check_finite=False)
        return self.lu.solve(b)


def factorise(A, growth: bool = True) -> LU:
    """:class:`LU` of A (``growth`` is accepted for the run's signature and not used)."""
    return LU(A)


def active_rows(system, marking: np.ndarray) -> np.ndarray:
    """The rows that hold in ``marking`` (a boolean mask over the system's rows)."""
    return system.active(np.asarray(marking))


def row_matrices(ws: Workspace, act: np.ndarray, sparse: bool | None = None):
    """G and D restricted to the rows ``act`` (dense below DENSE_LIMIT places, else CSR)."""
    from .solver import DENSE_LIMIT
    s = ws.s
    if sparse is None:
        sparse = s.n > DENSE_LIMIT
    if sparse:
        Gs, Ds = ws.sparse()
        rows = np.flatnonzero(act) if act.dtype == bool else act
        return Gs[rows], Ds[rows]
    return s.matrices.G[act], s.matrices.D[act]


# ---------------------------------------------------------------------------------------------
# the equations

def init_equations(ws: Workspace, x: np.ndarray, t: float, Ga, Da, act: np.ndarray,
                   nl_active: bool, s_t: np.ndarray | None = None):
    """The consistent initialisation at t with the states of x held: ``(residual, jacobian,
    z0, unpack)``; z holds the algebraic places and the states' derivatives, ``unpack(z)`` gives
    (x, x').  ``Ga``, ``Da``: the rows ``act`` of G and D (dense or sparse); ``nl_active``:
    whether any of these rows has a nonlinear part."""
    st = ws.s.layout.is_state
    if sp.issparse(Ga):
        keep, take = sp.diags((~st).astype(float)), sp.diags(st.astype(float))
        base = (Ga @ keep + Da @ take).tocsr()
    else:
        base = Ga.copy()
        base[:, st] = Da[:, st]
        keep = take = None
    if s_t is None:
        s_t = ws.src(t)[act]
    z0 = x.copy()
    z0[st] = 0.0

    def unpack(z):
        xx = x.copy()
        xx[~st] = z[~st]
        xd = np.zeros_like(x)
        xd[st] = z[st]
        return xx, xd

    def residual(z):
        xx, xd = unpack(z)
        return Ga @ xx + Da @ xd + ws.f(xx, t)[act] - s_t

    def jacobian(z):
        xx, _ = unpack(z)
        J = ws.jac(xx, t, base, act)
        if nl_active:
            if sp.issparse(J):
                return (J @ keep + Da @ take).tocsr()
            J[:, st] = Da[:, st]
        return J

    return residual, jacobian, z0, unpack


@dataclass
class DCEquations:
    """The equilibrium at t: every derivative zero, the places of ``held`` at their values in
    ``x``; rows ``rows`` (indices of the system's rows), columns ``cols`` (the places solved)."""

    ws: Workspace
    t: float
    x: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    scale: float = 1.0          # the sources' scale (source stepping on the system itself)
    _G: sp.csr_matrix | None = None
    _s: np.ndarray | None = None

    def __post_init__(self):
        Gs, _ = self.ws.sparse()
        self._G = Gs[self.rows]
        self._s = self.ws.src(self.t)[self.rows].copy()

    def point(self, z: np.ndarray) -> np.ndarray:
        xx = self.x.copy()
        xx[self.cols] = z
        return xx

    def residual(self, z: np.ndarray) -> np.ndarray:
        xx = self.point(z)
        return self._G @ xx + self.ws.f(xx, self.t)[self.rows] - self.scale * self._s

    def jacobian(self, z: np.ndarray) -> sp.csc_matrix:
        J = self.full_jacobian(self.point(z))
        return J[:, self.cols].tocsc()

    def full_jacobian(self, xx: np.ndarray) -> sp.csr_matrix:
        """∂F/∂x of the rows at the point xx, every column (CSR)."""
        s = self.ws.s
        vals = self.ws.jac_values(xx, self.t)
        J = sp.csr_matrix((vals, (s.layout.jac_rows, s.layout.jac_cols)), shape=(self.ws.m, self.ws.n))
        return (sp.csr_matrix(self._G) + J[self.rows]).tocsr()


def dc_pattern(ws: Workspace, rows: np.ndarray, cols: np.ndarray) -> sp.csr_matrix:
    """The structure of the equilibrium's Jacobian: G's entries and the nonlinear parts'
    derivatives, rows ``rows`` and columns ``cols`` (1 where an entry may be non-zero)."""
    s = ws.s
    Gs, _ = ws.sparse()
    P = (Gs != 0).astype(float)
    if len(s.layout.jac_rows):
        P = P + sp.csr_matrix((np.ones(len(s.layout.jac_rows)), (s.layout.jac_rows, s.layout.jac_cols)),
                              shape=P.shape)
    P = P.tocsr()[rows][:, cols]
    P.data[:] = 1.0
    return P.tocsr()


# ---------------------------------------------------------------------------------------------
# damped Newton

def _norm(F: np.ndarray, w: np.ndarray) -> float:
    """The weighted 2-norm of the residual, scaled by its largest entry so that a residual of
    1e200 (a diverging iterate) gives its norm, not an overflow; inf where it is not finite."""
    v = F * w
    if not np.all(np.isfinite(v)):
        return math.inf
    big = float(np.max(np.abs(v))) if v.size else 0.0
    if big == 0.0:
        return 0.0
    u = v / big
    return big * float(np.sqrt(u @ u))


def _row_weights(J) -> np.ndarray:
    """1 / the largest entry of each row of J (1 for an empty row): residuals measured in the
    units of the places they move."""
    if sp.issparse(J):
        big = np.asarray(abs(J).max(axis=1).todense()).ravel()
    else:
        big = np.max(np.abs(J), axis=1) if J.size else np.zeros(J.shape[0])
    big = np.where(np.isfinite(big) & (big > 0), big, 1.0)
    return 1.0 / big


def damped_newton(residual: Callable, jacobian: Callable, z0: np.ndarray, rtol: float,
                  atol: float, max_iter: int, ws: Workspace | None = None,
                  counter: list[int] | None = None, damped: bool = True) -> np.ndarray | None:
    """Newton's method with a backtracking line search on the scaled residual norm (Armijo,
    halving the step down to 2^-30): the step is taken in full when it lowers the norm, as
    much of it as does otherwise.  Converged when a full step moves every place by less than
    its tolerance (atol + rtol·|z|), as the run's Newton decides; None when it does not converge
    in ``max_iter`` iterations, when no fraction of a step lowers the norm, or when the
    Jacobian is singular.  ``counter[0]`` counts the iterations; ``damped=False``: every step in
    full (plain Newton)."""
    z = np.array(z0, float)
    if not len(z):
        return z
    F = residual(z)
    if np.all(F == 0.0):
        return z  # a root already (the Jacobian may be singular there: a homotopy's first stage)
    w = None
    norm = math.inf
    for _ in range(max_iter):
        try:
            J = jacobian(z)
            if w is None:
                w = _row_weights(J)
                norm = _norm(F, w)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                fac = ws.factor(None, lambda: J, growth=False) if ws is not None else factorise(J, False)
            dz = fac.solve(-F)
        except (np.linalg.LinAlgError, RuntimeError, ValueError):
            return None
        if counter is not None:
            counter[0] += 1
        if not np.all(np.isfinite(dz)):
            return None
        size = float(np.max(np.abs(dz) / (atol + rtol * np.abs(z + dz))))
        lam = 1.0
        while True:
            z1 = z + lam * dz
            F1 = residual(z1)
            n1 = _norm(F1, w)
            if (n1 <= (1.0 - 1e-4 * lam) * norm or (lam == 1.0 and size <= 1.0 and n1 < math.inf)
                    or (not damped and n1 < math.inf)):
                break
            if not damped:
                return None
            lam *= 0.5
            if lam < 2.0 ** -30:
                # no fraction of the step lowers the norm: at a minimum of the norm that is not
                # a root, or at the rounding floor of a root (then the full step is within
                # tolerance and was taken above)
                return None
        z, F, norm = z1, F1, n1
        if lam == 1.0 and size <= 1.0:
            return z
        if norm == 0.0:
            return z
    return None


# ---------------------------------------------------------------------------------------------
# the augmented net: held places for the homotopies and the small-signal inputs

@dataclass(frozen=True)
class Injection:
    """A small-signal input: the place ``@in.NAME`` enters each relation of ``rows`` with the
    weight ``c``: Σ lin·I + ... + f = s + c·u."""

    name: str
    place: str
    rows: tuple[tuple[str, float], ...]
    unit: str | None = None


def augmented_net(net, homotopy: bool = False, injections: Sequence[Injection] = ()):
    """``net`` with held places added (each a state with the relation ``der(place) = 0``, so that
    the reduction keeps it and a solve holds it at its value):

    - ``homotopy``: ``@lambda`` multiplies every relation's source (the source moves into the
      nonlinear part: f - @lambda·s = 0), and ``@gmin`` adds a conductance to ground on the
      junction relation (``N.kcl``) of every physical node: ``+ @gmin·N.v`` (a damper
      ``@gmin·N.w`` on a rotational node, ``@gmin·N.v`` on a translational one);
    - ``injections``: ``@in.NAME`` enters its relations linearly (weight -c on the left: s + c·u).
    """
    import dataclasses

    from ..net import NetArc, NetPlace, NetTransition
    places = list(net.places)
    transitions = []
    arcs = list(net.arcs)
    added: list[str] = []
    if homotopy:
        across = {}
        for p in net.places:
            if p.kind == "across":
                node, _, _ = p.name.rpartition(".")
                across[node] = p.name
        lam, g = E.Sym(LAMBDA), E.Sym(GMIN)
        names = {q.name for q in places}
        nl_arcs: dict[str, set[str]] = {}
        for a in net.arcs:
            if a.kind == "nl":
                nl_arcs.setdefault(a.transition, set()).add(a.place)
        for tr in net.transitions:
            nl, src = tr.nonlinear, tr.source
            extra: list[str] = []
            if src != E.ZERO:
                scaled = E.binop("*", lam, src)
                nl = E.binop("-", nl, scaled) if nl != E.ZERO else E.Neg(scaled)
                src = E.ZERO
                extra.append(LAMBDA)
            if tr.name.endswith(".kcl"):
                node = tr.name[:-len(".kcl")]
                v = across.get(node)
                if v is not None:
                    term = E.binop("*", g, E.Sym(v))
                    nl = term if nl == E.ZERO else E.binop("+", nl, term)
                    extra += [GMIN, v]
            if extra:
                syms = E.symbols(nl)
                have = nl_arcs.get(tr.name, set())
                for pl in sorted(syms - have - {E.TIME}):
                    if pl in names or pl in (LAMBDA, GMIN):
                        arcs.append(NetArc(tr.name, pl, "nl", None))
                tr = dataclasses.replace(tr, nonlinear=nl, source=src)
            transitions.append(tr)
        added += [LAMBDA, GMIN]
        places += [NetPlace(LAMBDA, "state", E.Num(1.0), None, None),
                   NetPlace(GMIN, "state", E.ZERO, None, None)]
    else:
        transitions = list(net.transitions)
    for inj in injections:
        places.append(NetPlace(inj.place, "state", E.ZERO, inj.unit, None))
        added.append(inj.place)
        for row, c in inj.rows:
            arcs.append(NetArc(row, inj.place, "lin", E.Num(-c)))
    for pl in added:
        transitions.append(NetTransition(pl + HOLD_SUFFIX, (), E.ZERO, E.ZERO, None))
        arcs.append(NetArc(pl + HOLD_SUFFIX, pl, "der", E.Num(1.0)))
    return dataclasses.replace(net, places=tuple(places), transitions=tuple(transitions),
                               arcs=tuple(arcs))


def held_columns(system) -> np.ndarray:
    """The columns of the held places (``@...``) of a system built from an augmented net."""
    return np.array([j for j, nm in enumerate(system.layout.names) if nm.startswith(HELD)], int)


def hold_rows(system) -> np.ndarray:
    """The rows ``der(@...) = 0`` of the held places."""
    return np.array([i for i, nm in enumerate(system.layout.transition_names)
                     if nm.startswith(HELD) and nm.endswith(HOLD_SUFFIX)], int)


def check_held(system, names: Sequence[str]) -> list[str]:
    """The held places that the reduction did not keep as states (it tied them to others)."""
    idx = system.layout.index
    return [nm for nm in names if nm not in idx or not system.layout.is_state[idx[nm]]]


# ---------------------------------------------------------------------------------------------
# homotopies

@dataclass
class _Path:
    """The augmented system and what a solve on it needs."""

    system: object
    ws: Workspace
    marking: np.ndarray
    t: float
    mode: str                  # "init": the states held; "dc": every derivative zero
    x: np.ndarray              # its point (held values in)
    rtol: float
    atol: float
    counter: list[int] = field(default_factory=lambda: [0])
    hold_mask: np.ndarray | None = None   # dc: further places held (free places), by column
    drop_rows: np.ndarray | None = None   # dc: rows left out (over-determined, checked after)

    def set(self, lam: float, g: float) -> None:
        idx = self.system.layout.index
        self.x[idx[LAMBDA]] = lam
        self.x[idx[GMIN]] = g

    def solve(self, max_iter: int) -> bool:
        s, ws = self.system, self.ws
        act = active_rows(s, self.marking)
        if self.mode == "init":
            Ga, Da = row_matrices(ws, act, sparse=True)
            residual, jacobian, z0, unpack = init_equations(ws, self.x, self.t, Ga, Da, act, True)
            z = damped_newton(residual, jacobian, z0, self.rtol, self.atol, max_iter, ws, self.counter)
            if z is None:
                return False
            self.x = unpack(z)[0]
            return True
        held = np.zeros(s.n, bool)
        held[held_columns(s)] = True
        held |= self.hold_mask
        rows = np.setdiff1d(np.flatnonzero(act), hold_rows(s))
        rows = np.setdiff1d(rows, self.drop_rows)
        eq = DCEquations(ws, self.t, self.x.copy(), rows, np.flatnonzero(~held))
        z = damped_newton(eq.residual, eq.jacobian, self.x[~held], self.rtol, self.atol, max_iter,
                          ws, self.counter)
        if z is None:
            return False
        self.x = eq.point(z)
        return True


def homotopy_path(net, overrides: Mapping[str, float] | None, marking: np.ndarray, t: float,
                  mode: str, values: Mapping[str, float], rtol: float, atol: float,
                  held_places: Sequence[str] = (), drop_relations: Sequence[str] = (),
                  stages: Sequence[str] = ("source", "gmin")
                  ) -> tuple[dict[str, float] | None, str | None, list[str], int]:
    """Source stepping, then gmin stepping, on the augmented net (:func:`augmented_net`) at
    time t: ``(every place's value by name, the stage that got there, notes, iterations)``, or
    ``(None, None, notes, iterations)`` when neither reaches λ = 1, g = 0.  ``values``: the
    places' values to start from (the held states' values in ``init`` mode); ``held_places``
    and ``drop_relations``: in ``dc`` mode, places held at their values and relations left out
    (those the equilibrium's structure does not determine)."""
    from .solver import build_system
    notes: list[str] = []
    mk = {}
    for k, md in enumerate(net.modes):
        mk[md.name] = int(marking[k])
    try:
        aug = build_system(augmented_net(net, homotopy=True), overrides, "numpy", marking=mk)
    except RunError as exc:
        return None, None, [f"the homotopies' augmented net does not build: "
                            f"{exc.diagnostics[0].message}"], 0
    bad = check_held(aug, (LAMBDA, GMIN))
    if bad:
        return None, None, ["the homotopies are not available: the reduction ties "
                            + ", ".join(bad) + " to other places"], 0
    x0 = np.array([float(values.get(nm, v)) for nm, v in zip(aug.layout.names, aug.matrices.init)])
    p = _Path(aug, Workspace(aug), np.asarray(marking), t, mode, x0, rtol, atol)
    hold = np.zeros(aug.n, bool)
    for nm in held_places:
        if nm in aug.layout.index:
            hold[aug.layout.index[nm]] = True
    p.hold_mask = hold
    p.drop_rows = np.array([i for i, nm in enumerate(aug.layout.transition_names)
                            if nm in set(drop_relations)], int)
    start = p.x.copy()

    def values_out() -> dict[str, float]:
        full = p.ws.all_values(p.x, t)
        return {nm: float(v) for nm, v in zip(aug.layout.all_names, full)}

    # source stepping: λ from 0 to 1, the step halved after a failure, doubled after a success
    p.set(0.0, 0.0)
    if "source" not in stages:
        pass
    elif p.solve(STAGE_ITERATIONS):
        lam, step = 0.0, 0.1
        good = p.x.copy()
        while lam < 1.0:
            nxt = min(1.0, lam + step)
            p.set(nxt, 0.0)
            if p.solve(STAGE_ITERATIONS):
                lam, good = nxt, p.x.copy()
                step = min(2.0 * step, 0.5)
            else:
                p.x = good.copy()
                step *= 0.5
                if step < MIN_LAMBDA_STEP:
                    break
        if lam >= 1.0:
            return values_out(), "source stepping", notes, p.counter[0]
        notes.append(f"source stepping stopped at λ = {lam:.6g} (steps below {MIN_LAMBDA_STEP:g} "
                     "failed)")
    else:
        notes.append("source stepping: no solution with every source at zero")
    if "gmin" not in stages:
        return None, None, notes, p.counter[0]
    # gmin stepping: from GMIN_START down by decades (a failed decade is split), then 0
    p.x = start.copy()
    g = GMIN_START
    p.set(1.0, g)
    if not p.solve(STAGE_ITERATIONS):
        notes.append(f"gmin stepping: no solution with {GMIN_START:g} S on every node")
        return None, None, notes, p.counter[0]
    good, g_good = p.x.copy(), g
    factor = GMIN_FACTOR
    while True:
        g_next = 0.0 if g_good <= GMIN_END * (1 + 1e-9) else g_good / factor
        p.set(1.0, g_next)
        if p.solve(STAGE_ITERATIONS):
            if g_next == 0.0:
                return values_out(), "gmin stepping", notes, p.counter[0]
            good, g_good = p.x.copy(), g_next
            factor = min(factor * 2.0, GMIN_FACTOR)
        else:
            p.x = good.copy()
            factor = math.sqrt(factor)
            if factor < 1.01:
                notes.append(f"gmin stepping stopped at {g_good:.3g} S")
                return None, None, notes, p.counter[0]


# ---------------------------------------------------------------------------------------------
# the run's consistent initialisation, when its Newton fails

def consistent_fallback(ws: Workspace, residual, jacobian, z0: np.ndarray, x: np.ndarray,
                        t: float, marking: np.ndarray, opts, error: RunError,
                        overrides: Mapping[str, float] | None = None) -> tuple[np.ndarray, Stage]:
    """The consistent initialisation after the plain Newton of a run failed with ``error``:
    damped Newton from the same first guess, then the homotopies (states held, at the values
    of x), then a damped Newton on the system itself from where they arrived.  Returns
    (z, the stage that succeeded); raises ``error`` with what was tried when nothing does."""
    s = ws.s
    count = [0]
    z = damped_newton(residual, jacobian, z0, opts.rtol, opts.atol, DAMPED_ITERATIONS, ws, count)
    if z is not None:
        return z, Stage("damped newton", count[0])
    tried = [f"damped Newton from the same first guess: no convergence in {count[0]} iterations"]
    # the homotopies hold the states at their values (every place by name: an eliminated state
    # is computed from the kept ones)
    full = ws.all_values(x, t)
    values = {nm: float(v) for nm, v in zip(s.layout.all_names, full) if np.isfinite(v)}
    values.update({nm: float(v) for nm, v in zip(s.layout.names, x)})
    got, stage, notes, iters = homotopy_path(s.layout.net, overrides, marking, t, "init", values,
                                             opts.rtol, opts.atol)
    count[0] += iters
    tried += notes
    if got is not None:
        st = s.layout.is_state
        z1 = np.where(st, 0.0, np.array([got.get(nm, v) for nm, v in zip(s.layout.names, x)]))
        z = damped_newton(residual, jacobian, z1, opts.rtol, opts.atol, DAMPED_ITERATIONS, ws, count)
        if z is not None:
            return z, Stage(stage, count[0], tuple(tried))
        tried.append(f"{stage} arrived, but Newton on the net itself did not converge from there")
    d = error.diagnostics[0]
    raise RunError(d.message + " (and the consistent initialisation's fallbacks failed too)",
                   hint="; ".join(tried) + (f"; {d.hint}" if d.hint else ""))
