"""The numeric system of a net: its relations with the parameter values in, reduced (aliases,
index, explicit places), as matrices G and D, generated functions and their layout.

:func:`build_system` makes a :class:`System` from a :class:`~eleves_cir.net.Net` (the build
itself is :mod:`eleves_cir.stepping.build`: made once, bound to the parameters' values); the runs
(:mod:`eleves_cir.stepping.solver`) read it and never change it.  A System is frozen and made of
four frozen parts, each filled by keyword:

- :class:`Layout`: what the indices mean (the solved places, the relations, the modes, the
  events, the outputs, the pattern of the Jacobian's derivatives);
- :class:`Matrices`: the numbers of the linear part (G, D) and the starting point;
- :class:`Functions`: the generated code (sources, nonlinear parts, derivatives, guards,
  outputs, every place), the kernel, and the expressions they were generated from;
- :class:`Diagnostics`: what the reduction did and the warnings said before a run.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import RunError, UsageError, did_you_mean
from ..language import expr as E
from ..net import Net
from ..reduction.index import IndexReduction

# ---------------------------------------------------------------------------------------------
# parameters

def param_values(net: Net, overrides: Mapping[str, float] | None = None) -> dict[str, float]:
    """Evaluate the net's parameters (in dependency order) after ``--set`` overrides."""
    exprs = {p.name: p.expr for p in net.params}
    overrides = dict(overrides or {})
    for k in overrides:
        if k not in exprs:
            raise UsageError(f"--set {k}: the net has no parameter '{k}'",
                             hint=did_you_mean(k, exprs))
    values: dict[str, float] = {}
    visiting: set[str] = set()

    def value(name: str) -> float:
        if name in values:
            return values[name]
        if name in overrides:
            values[name] = float(overrides[name])
            return values[name]
        if name in visiting:
            raise RunError(f"parameter '{name}' depends on itself")
        visiting.add(name)
        env = {s: value(s) for s in E.symbols(exprs[name]) if s in exprs}
        try:
            v = E.evaluate(exprs[name], env)
        except (E.ExprError, ArithmeticError, ValueError) as exc:
            raise RunError(f"parameter '{name}': {exc}") from None
        if not math.isfinite(v):
            raise RunError(f"parameter '{name}' evaluates to {v}")
        values[name] = v
        return v

    for name in exprs:
        value(name)
    return values


# ---------------------------------------------------------------------------------------------
# the numeric system

# The parts are frozen (no field is re-bound after the build) and compare by identity
# (eq=False): their numpy arrays have no truth value to compare by, and a System is a value
# made once per (net, overrides, backend, marking), kept in dictionaries by its marking.  The
# arrays are not flagged read-only: the kernel is compiled for writeable arrays, and a
# read-only one would be a second signature in numba's cache; nothing writes to them.

@dataclass(frozen=True, eq=False)
class Layout:
    """What the indices of the system mean.  Places are solved places unless said otherwise;
    rows are the relations (the net's transitions) left after the reduction, in the order of
    the rows of G and D; modes are the net's discrete places, in the net's order."""

    net: Net                                   # the net the system was built from
    names: tuple[str, ...]                     # the solved places, in column order
    index: Mapping[str, int]                   # solved place -> column
    is_state: np.ndarray                       # per column: a state (its derivative is solved)
    all_names: tuple[str, ...]                 # every place of the net, eliminated ones included
    transition_names: tuple[str, ...]          # per row: the relation's name
    transition_origins: tuple[str | None, ...]  # per row: file:line of the relation, if known
    row_modes: tuple[tuple[int, ...], ...]     # per row: mode indices (empty: always active)
    nl_rows: np.ndarray                        # the rows with a nonlinear part (int)
    jac_rows: np.ndarray                       # per derivative entry of ∂f/∂I: its row (sorted)
    jac_cols: np.ndarray                       # ... and its column
    mode_names: tuple[str, ...]                # the modes (discrete places)
    marking0: np.ndarray                       # the initial marking: tokens per mode (int)
    reduced_for: tuple[int, ...]               # the marking the index reduction was made for
    event_names: tuple[str, ...]               # the events (discrete transitions)
    event_in: tuple[tuple[int, ...], ...]      # per event: the modes whose tokens it takes
    event_out: tuple[tuple[int, ...], ...]     # per event: the modes it marks
    event_origins: tuple[str | None, ...]      # per event: file:line, if known
    output_names: tuple[str, ...]              # the net's .output columns

    @property
    def n(self) -> int:
        """The number of solved places."""
        return len(self.names)


@dataclass(frozen=True, eq=False)
class Matrices:
    """The linear part of the rows, Σj G_ij·I_j + Σj D_ij·I_j' (units of each row: its
    relation's), and the starting point of the solved places (each in its place's unit)."""

    G: np.ndarray      # rows x solved places: the weights of the places
    D: np.ndarray      # rows x solved places: the weights of their time derivatives [per s]
    init: np.ndarray   # per solved place: its initial value (projected onto tied states)
    # (G, D) masks: the entries that depend on parameters, run-time numbers of the generated
    # code (stepping/build.py); None: none is
    runtime: tuple[np.ndarray, np.ndarray] | None = None


@dataclass(frozen=True, eq=False)
class Functions:
    """The generated code, each ``f(x, t, out) -> out`` with x the solved places and t [s]:
    f_src the sources s(t) per row, f_nl the nonlinear parts f(I, t) per row, f_jac their
    derivatives (the entries of Layout.jac_rows/jac_cols), f_guard the events' guards (non-zero:
    true), f_out the outputs, f_all every place (Layout.all_names); and what they came from."""

    backend: str                          # "numpy" (Python source) or "numba" (native code)
    f_src: Callable
    f_nl: Callable
    f_jac: Callable
    f_guard: Callable
    f_out: Callable
    f_all: Callable
    nl_exprs: tuple                       # (row, expression) of the nonlinear parts
    src_exprs: tuple                      # (row, expression) of the sources
    elim_exprs: Mapping[str, E.Expr]      # eliminated place -> expression of the kept ones
    # the solved places' starting point from the values of places (by name), projected onto the
    # constraints that tie states: a restart where a firing changed the structure
    start_from: Callable[[Mapping[str, float]], np.ndarray]
    f_res: Callable | None = None         # numba: the linear and nonlinear parts of a step's rows
    kernel: Callable | None = None        # numba: the compiled stepping kernel (kernel.py)
    # the net's relations with the values in, before any reduction, when explicit formulas
    # compute some places: a run's accepted points are checked against them (accuracy.py)
    relations: tuple = ()
    # the value of each number of the expressions above that depends on parameters (a Num with
    # a tree) for the values the system is bound to: the expressions keep the values of the
    # build they come from (stepping/build.py); None: those values
    nums: Callable[[E.Num], float] | None = None


@dataclass(frozen=True, eq=False)
class Diagnostics:
    """What the build has to tell: the index reduction's account, and the warnings said to the
    user before the run (initial values of tied states that were moved), and of the build
    (stepping/build.py): whether it was reused, its structural and conditional parameters."""

    index_reduction: IndexReduction = IndexReduction()
    warnings: tuple[str, ...] = ()
    build: Mapping = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class System:
    """The net with numbers in (see the module's docstring for the parts)."""

    layout: Layout
    matrices: Matrices
    functions: Functions
    diagnostics: Diagnostics = Diagnostics()
    # index1's answers per marking: the one mutable thing, a cache of a pure function of the
    # frozen parts (a dict field filled in place; not part of the value)
    _index1: dict = field(default_factory=dict, init=False, repr=False)

    @property
    def n(self) -> int:
        """The number of solved places."""
        return len(self.layout.names)

    def index1(self, marking: np.ndarray) -> bool:
        """Whether the active rows of ``marking`` determine the algebraic places and the state
        derivatives with the states held (square, and a perfect matching of the pattern)."""
        key = tuple(int(v) for v in marking)
        memo = self._index1
        if key not in memo:
            lay, mat = self.layout, self.matrices
            act = self.active(marking)
            rows = np.flatnonzero(act)
            ok = len(rows) == self.n
            if ok and self.n:
                st = lay.is_state
                pat = (np.abs(mat.G[rows]) > 0) & ~st[None, :] | (np.abs(mat.D[rows]) > 0) & st[None, :]
                if len(lay.jac_rows):
                    pos = {int(r): k for k, r in enumerate(rows)}
                    for r, c in zip(lay.jac_rows, lay.jac_cols):
                        if int(r) in pos and not st[c]:
                            pat[pos[int(r)], c] = True
                import scipy.sparse as sp
                from scipy.sparse.csgraph import maximum_bipartite_matching
                match = maximum_bipartite_matching(sp.csr_matrix(pat.astype(float)),
                                                   perm_type="column")
                ok = bool(np.all(np.asarray(match) >= 0))
            memo[key] = ok
        return memo[key]

    def init_matrix(self, marking: np.ndarray, x: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The consistent initialisation's matrix at x (dense; the active rows of ``marking``):
        ∂/∂p of the algebraic places, ∂/∂p' of the states; and the active rows."""
        lay, mat = self.layout, self.matrices
        act = np.flatnonzero(self.active(marking))
        J = mat.G[act].copy()
        J[:, lay.is_state] = mat.D[act][:, lay.is_state]
        if len(lay.jac_rows):
            try:
                vals = self.functions.f_jac(np.asarray(x, float), t, np.zeros(len(lay.jac_rows)))
            except (ArithmeticError, ValueError):
                vals = np.full(len(lay.jac_rows), np.nan)
            pos = {int(r): k for k, r in enumerate(act)}
            for r, c, v in zip(lay.jac_rows, lay.jac_cols, vals):
                if int(r) in pos and not lay.is_state[c]:
                    J[pos[int(r)], c] += v
        return J, act

    def active(self, marking: np.ndarray) -> np.ndarray:
        """Per row: whether it is active in ``marking`` (one of its modes marked, or none)."""
        return np.array([not m or any(marking[k] > 0 for k in m) for m in self.layout.row_modes], bool)


def index_analysis(net: Net, overrides: Mapping[str, float] | None = None,
                   markings: list[Mapping[str, int]] | None = None,
                   numeric: bool = True) -> list[tuple[IndexReduction, list[str]]]:
    """What the index reduction does in each of ``markings`` (the initial one by default), and
    the warnings on tied initial values, without generating code (``elevesc check`` and
    ``elevesc compile --explain``).  ``numeric``: also the numeric checks (hidden constraints,
    singular starts) for the first marking; the others get the structural analysis.  Raises
    :class:`RunError` for a singular net."""
    from ..reduction.elimination import eliminate_aliases
    from .build import numeric_rows, reduce_index
    _, all_names, rows, states, declared, start, _ = numeric_rows(net, param_values(net, overrides))
    red = eliminate_aliases(rows, all_names, states, frozenset(declared - states))
    if markings is None:
        markings = [{md.name: md.tokens for md in net.modes}]
    out = []
    for k, mk in enumerate(markings):
        res = reduce_index(net, red.rows, red.kept, states, declared, start, mk,
                           numeric and k == 0)
        out.append((res[3], res[4]))
    return out


def reachable_markings(net: Net, limit: int = 64) -> tuple[list[dict[str, int]], bool]:
    """The markings reachable from the initial one by firing events (guards taken as true),
    breadth first, at most ``limit``; and whether there are more."""
    first = {md.name: md.tokens for md in net.modes}
    seen = {tuple(sorted(first.items()))}
    out, queue = [first], [first]
    while queue:
        mk = queue.pop(0)
        for ev in net.events:
            if all(mk.get(m, 0) > 0 for m in ev.inputs):
                nxt = dict(mk)
                for m in ev.inputs:
                    nxt[m] -= 1
                for m in ev.outputs:
                    nxt[m] = nxt.get(m, 0) + 1
                key = tuple(sorted(nxt.items()))
                if key not in seen:
                    if len(out) >= limit:
                        return out, True
                    seen.add(key)
                    out.append(nxt)
                    queue.append(nxt)
    return out, False


# the run's backends (solver.RunOptions.backend): the choice of loop; the build is one of two
BACKENDS = ("auto", "native", "numba", "numpy")


def built_for(backend: str) -> str:
    """The build a backend steps: native generated functions ("numba") for all but numpy."""
    if backend not in BACKENDS:
        raise UsageError(f"unknown backend '{backend}'", hint="use " + ", ".join(BACKENDS))
    return "numpy" if backend == "numpy" else "numba"


def build_system(net: Net, overrides: Mapping[str, float] | None = None,
                 backend: str = "numpy", reduce: bool = True, explicit: bool = True,
                 marking: Mapping[str, int] | None = None, numeric: bool = False,
                 reuse: bool = False) -> System:
    """Substitute parameter values, reduce (alias elimination, index reduction for ``marking``,
    the initial one by default), build matrices, generate code: a new build
    (:func:`eleves_cir.stepping.build.build`).  ``reuse``: from a build of this process that
    serves these values when there is one (:func:`eleves_cir.stepping.build.system_for`, what
    :func:`~eleves_cir.stepping.solver.simulate` does).

    The initialisation's matrix of the result is checked at its starting point (one dense LU
    of the solved places); only when it is singular does the build run again with the numeric
    part of the index reduction (``numeric=True``: hidden constraints, or the named error).
    ``backend``: any of :data:`BACKENDS`; all but numpy build native code (the kernel's and the
    native loop's)."""
    from .build import build, system_for
    backend = built_for(backend)
    if reuse and not numeric:
        return system_for(net, overrides, backend, marking, reduce, explicit)
    return build(net, overrides, backend, reduce, explicit, marking, numeric)


def band_order(rows, names: list[str]) -> list[str]:
    """The solved places in reverse Cuthill-McKee order of their coupling (two places are
    coupled when a relation uses both), so that the Jacobian is banded: a chain of N cells
    then factorises in O(N), where the alphabetical order of the names (``C1``, ``C10``,
    ``C100``, ...) filled the factors of a 256-cell chain with 4.5 times more non-zeros."""
    # scipy.sparse here, not at the module's top: what imports this module for its types or
    # index_analysis (elevesc check) may not need the bandwidth order
    import scipy.sparse as sp
    from scipy.sparse.csgraph import reverse_cuthill_mckee
    if len(names) < 3:
        return list(names)
    col = {nm: j for j, nm in enumerate(names)}
    ri: list[int] = []
    ci: list[int] = []
    for i, row in enumerate(rows):
        for p in sorted((set(row.lin) | set(row.der) | E.symbols(row.nonlinear)) & col.keys()):
            ri.append(i)
            ci.append(col[p])
    S = sp.csr_matrix((np.ones(len(ri)), (ri, ci)), shape=(len(rows), len(names)))
    perm = reverse_cuthill_mckee((S.T @ S).tocsr(), symmetric_mode=True)
    return [names[k] for k in perm]


def codegen_eval(e: E.Expr, x: np.ndarray, t: float, system: System) -> float:
    """Evaluate one expression of the system at the point x (slow path, for diagnostics)."""
    env = {nm: float(x[j]) for j, nm in enumerate(system.layout.names)}
    env[E.TIME] = t
    tables = {tb.name: (tb.xs, tb.ys) for tb in system.layout.net.tables}
    return E.evaluate(e, env, tables, system.functions.nums)


class _Kernel:
    """The compiled stepping kernel, imported at its first call (compiled once per machine, then
    loaded from numba's cache; a run of the kernel says so first: solver._CompiledRun): a build
    made for native code is also what the native loop steps (stepping/native.py), which never
    loads numba."""

    def __init__(self) -> None:
        self._kernel: Callable | None = None

    def __call__(self, *args):
        if self._kernel is None:
            from .kernel import kernel
            self._kernel = kernel
        return self._kernel(*args)


_KERNEL = _Kernel()


def _kernel():
    """The stepping kernel of native builds (see :class:`_Kernel`)."""
    return _KERNEL


