"""The numeric system of a net: its relations with the parameter values in, reduced (aliases,
index, explicit places), as matrices G and D, generated functions and their layout.

:func:`build_system` makes a :class:`System` from a :class:`~eleves_cir.net.Net`; the runs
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

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import maximum_bipartite_matching

from ..codegen import pysource as codegen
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


@dataclass(frozen=True, eq=False)
class Diagnostics:
    """What the build has to tell: the index reduction's account, and the warnings said to the
    user before the run (initial values of tied states that were moved)."""

    index_reduction: IndexReduction = IndexReduction()
    warnings: tuple[str, ...] = ()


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


def _numeric_rows(net: Net, overrides: Mapping[str, float] | None):
    """The net's relations with the parameter values in, as rows (Σ lin·p + Σ der·p' + f = s),
    with the states, the declared states and every place's initial value."""
    from ..reduction.elimination import Row
    pv = param_values(net, overrides)
    pnum = {k: E.Num(v) for k, v in pv.items()}

    def num(e: E.Expr) -> E.Expr:
        return E.substitute(e, lambda s: pnum.get(s.name))

    all_names = [p.name for p in net.places]
    states = {p.name for p in net.places if p.kind == "state"}
    rows_by_name: dict[str, Row] = {}
    rows: list[Row] = []
    for t in net.transitions:
        row = Row(t.name, t.modes, {}, {}, num(t.nonlinear), num(t.source), t.origin)
        rows_by_name[t.name] = row
        rows.append(row)
    for a in net.arcs:
        if a.kind == "nl":
            continue
        w = E.evaluate(num(a.weight), {}) if a.weight is not None else 0.0
        bucket = rows_by_name[a.transition].lin if a.kind == "lin" else rows_by_name[a.transition].der
        bucket[a.place] = bucket.get(a.place, 0.0) + w
    # a derivative of weight zero (a rotor inertia Jm = 0) is no derivative: the place is a
    # state only where some relation keeps a non-zero weight on its derivative
    for row in rows:
        if any(w == 0 for w in row.der.values()):
            row.der = {p: w for p, w in row.der.items() if w != 0}
    declared = states
    states = {p for row in rows for p in row.der}
    start = {p.name: E.evaluate(num(p.init), {}) for p in net.places}
    return num, all_names, rows, states, declared, start


def index_analysis(net: Net, overrides: Mapping[str, float] | None = None,
                   markings: list[Mapping[str, int]] | None = None,
                   numeric: bool = True) -> list[tuple[IndexReduction, list[str]]]:
    """What the index reduction does in each of ``markings`` (the initial one by default), and
    the warnings on tied initial values, without generating code (``elevesc check`` and
    ``elevesc compile --explain``).  ``numeric``: also the numeric checks (hidden constraints,
    singular starts) for the first marking; the others get the structural analysis.  Raises
    :class:`RunError` for a singular net."""
    from ..reduction.elimination import eliminate_aliases
    _, all_names, rows, states, declared, start = _numeric_rows(net, overrides)
    red = eliminate_aliases(rows, all_names, states, frozenset(declared - states))
    if markings is None:
        markings = [{md.name: md.tokens for md in net.modes}]
    out = []
    for k, mk in enumerate(markings):
        res = _reduce_index(net, red.rows, red.kept, states, declared, start, mk,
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


def build_system(net: Net, overrides: Mapping[str, float] | None = None,
                 backend: str = "numpy", reduce: bool = True, explicit: bool = True,
                 marking: Mapping[str, int] | None = None, numeric: bool = False) -> System:
    """Substitute parameter values, reduce (alias elimination, index reduction for ``marking``,
    the initial one by default), build matrices, generate code.

    The initialisation's matrix of the result is checked at its starting point (one dense LU
    of the solved places); only when it is singular does the build run again with the numeric
    part of the index reduction (``numeric=True``: hidden constraints, or the named error)."""
    from ..reduction.elimination import Reduction, eliminate_aliases, eliminate_explicit, eliminate_terminal
    num, all_names, rows, states, declared, start = _numeric_rows(net, overrides)
    relations = tuple(rows)  # no pass changes a row in place: they make new ones
    if reduce:
        red = eliminate_aliases(rows, all_names, states, frozenset(declared - states))
        rows, names = red.rows, red.kept
    else:
        names = all_names
    if marking is None:
        marking = {md.name: md.tokens for md in net.modes}
    rows, names, states, index_report, warnings, start, restart = _reduce_index(
        net, rows, names, states, declared, start, marking, numeric)
    if reduce:
        if index_report.changed:
            # the states made algebraic are often aliases now (C2.v = C1.v): a second pass
            red2 = eliminate_aliases(rows, names, states)
            first = red.eliminated
            composed = {p: E.substitute(e, lambda s: red2.eliminated.get(s.name))
                        for p, e in first.items()}
            composed.update(red2.eliminated)
            red = Reduction(red2.rows, red2.kept, composed, red.removed_rows + red2.removed_rows)
        else:
            red = Reduction(rows, names, red.eliminated, red.removed_rows)
        if explicit:
            red = eliminate_explicit(red, states, units={p.name: p.unit for p in net.places})
            red = eliminate_terminal(red, states)
        rows, names, elim = red.rows, red.kept, red.eliminated
    else:
        elim = {}

    def kept(e: E.Expr) -> E.Expr:
        return E.substitute(num(e), lambda s: elim.get(s.name)) if elim else num(e)

    names = band_order(rows, names)
    index = {n: j for j, n in enumerate(names)}
    tables = {t.name: k for k, t in enumerate(net.tables)}
    n = len(names)
    m = len(rows)
    G = np.zeros((m, n))
    D = np.zeros((m, n))
    for i, row in enumerate(rows):
        for p, w in row.lin.items():
            G[i, index[p]] += w
        for p, w in row.der.items():
            D[i, index[p]] += w
    mode_names = [md.name for md in net.modes]
    mindex = {nm: k for k, nm in enumerate(mode_names)}
    row_modes = [tuple(mindex[x] for x in row.modes) for row in rows]
    src_assign, nl_assign, jac_assign = [], [], []
    jr, jc = [], []
    nl_rows = []
    for i, row in enumerate(rows):
        if row.source != E.ZERO:
            src_assign.append((i, row.source))
        f = row.nonlinear
        if f != E.ZERO:
            nl_rows.append(i)
            nl_assign.append((i, f))
            for pname in sorted(E.symbols(f) & index.keys()):
                d = E.diff(f, pname)
                if d != E.ZERO:
                    jac_assign.append((len(jr), d))
                    jr.append(i)
                    jc.append(index[pname])
    guards = [(k, kept(ev.guard)) for k, ev in enumerate(net.events)]
    outs = [(k, kept(o.expr)) for k, o in enumerate(net.outputs)]
    places_all = [(k, kept(E.Sym(nm))) for k, nm in enumerate(all_names)]
    init = np.array([start.get(nm, 0.0) for nm in names]) if n else np.zeros(0)
    model = (("f_src", src_assign), ("f_nl", nl_assign), ("f_jac", jac_assign), ("f_guard", guards),
             ("f_out", outs), ("f_all", places_all))
    if backend == "numpy":
        # the reference: plain Python source, lazy if()
        src = codegen.HELPERS + codegen.table_source([(t.xs, t.ys) for t in net.tables])
        for fname, assign in model:
            src += "\n" + codegen.function_source(fname, assign, index, tables)
        mod = codegen.load_module(src, "py")
        funcs = {fname: getattr(mod, fname) for fname, _ in model}
    elif backend == "numba":
        # native code straight from the trees (LLVM, milliseconds): the kernel's functions, and
        # the outputs and full state evaluated on the samples after the run
        from ..codegen.llvm import compile_native
        model += (("f_res", _residual_assign(G, D, names, nl_assign)),)
        funcs = compile_native(model, index, [(t.xs, t.ys) for t in net.tables], tables,
                               cold=("f_out", "f_all"))
    else:
        raise UsageError(f"unknown backend '{backend}'", hint="use numpy or numba")
    layout = Layout(
        net=net, names=tuple(names), index=index,
        is_state=np.array([nm in states for nm in names], bool), all_names=tuple(all_names),
        transition_names=tuple(row.name for row in rows),
        transition_origins=tuple(row.origin for row in rows),
        row_modes=tuple(row_modes), nl_rows=np.array(nl_rows, int), jac_rows=np.array(jr, int),
        jac_cols=np.array(jc, int), mode_names=tuple(mode_names),
        marking0=np.array([md.tokens for md in net.modes], int),
        reduced_for=tuple(int(marking.get(md.name, 0)) for md in net.modes),
        event_names=tuple(ev.name for ev in net.events),
        event_in=tuple(tuple(mindex[x] for x in ev.inputs) for ev in net.events),
        event_out=tuple(tuple(mindex[x] for x in ev.outputs) for ev in net.events),
        event_origins=tuple(ev.origin for ev in net.events),
        output_names=tuple(o.name for o in net.outputs))
    functions = Functions(
        backend=backend, f_src=funcs["f_src"], f_nl=funcs["f_nl"], f_jac=funcs["f_jac"],
        f_guard=funcs["f_guard"], f_out=funcs["f_out"], f_all=funcs["f_all"],
        nl_exprs=tuple(nl_assign), src_exprs=tuple(src_assign),
        elim_exprs={k: kept(E.Sym(k)) for k in elim},
        start_from=lambda values: np.array([restart(values).get(nm, 0.0) for nm in names]),
        f_res=funcs.get("f_res"), kernel=_kernel() if backend == "numba" else None,
        relations=relations if reduce and explicit else ())
    system = System(layout=layout, matrices=Matrices(G=G, D=D, init=init), functions=functions,
                    diagnostics=Diagnostics(index_reduction=index_report, warnings=tuple(warnings)))
    if not numeric and n <= 1000:
        from ..reduction.index import singular_matrix
        t0 = float(net.analysis_dict.get("start", 0.0))
        # with no place left to solve, every place was computed explicitly: a singular net
        # would have been divided by a rounding residue, so the numeric checks run on the rows
        if n == 0 or singular_matrix(system.init_matrix(np.array(layout.reduced_for, int),
                                                        init, t0)[0]):
            # a constraint that structure does not show, or a net that is singular: the
            # numeric part of the index reduction finds the first or names the second
            return build_system(net, overrides, backend, reduce, explicit, marking, numeric=True)
    return system


def _reduce_index(net: Net, rows: list, places: list[str], states: set[str], declared: set[str],
                  start: dict[str, float], marking: Mapping[str, int], numeric: bool = True):
    """Index reduction for ``marking`` (eleves_cir/reduction/index.py): the rows, places and states of the
    index-1 system, its account, the warnings on tied initial values, the initial values (the
    declared ones projected onto the constraints that tie states), and the function that does
    that projection again from other values (a restart after a firing changed the structure)."""
    from ..reduction.index import consistent_start, reduce_index
    marking0 = {m for m, k in marking.items() if k > 0}
    weights: dict[str, float] = {}
    for row in rows:
        for p, w in row.der.items():
            weights[p] = weights.get(p, 0.0) + abs(w)
    tables = {t.name: (t.xs, t.ys) for t in net.tables}
    t0 = float(net.analysis_dict.get("start", 0.0))
    try:
        red = reduce_index(rows, places, states, marking0, start, weights, t0, tables,
                           tuple(sorted(marking0)) if net.modes else (), numeric)
    except E.ExprError as exc:
        raise RunError(f"index reduction: {exc}") from None
    if not red.report.changed:
        return rows, places, states, red.report, [], start, lambda values: values
    # the states named in the account carry their declaration's line too
    report = dataclasses.replace(red.report, origins=red.report.origins + tuple(
        (p.name, p.origin) for p in net.places if p.origin and p.kind == "state"))
    # a state's initial value is named where it was given: the line of the parameter its
    # initial value reads (an instance's v0=5), else the state's own declaration
    params = {q.name: q for q in net.params}
    origin_of = {}
    for p in net.places:
        src = params.get(p.init.name) if isinstance(p.init, E.Sym) else None
        if src is not None and src.origin:
            origin_of[p.name] = f"{src.name}, {src.origin}"
        elif p.origin:
            origin_of[p.name] = p.origin

    def project(values: Mapping[str, float], t: float = t0) -> tuple[dict[str, float], list[str]]:
        out = {p: float(values.get(p, 0.0)) for p in red.places}
        moved, warnings = consistent_start(red, out, weights, declared, t, tables, origin_of)
        out.update(moved)
        return out, warnings

    new_start, warnings = project(start)
    return (red.rows, red.places, red.states, report, warnings, new_start,
            lambda values: project(values)[0])


def _residual_assign(G: np.ndarray, D: np.ndarray, names: list[str],
                     nl_assign: list) -> list[tuple[int, E.Expr]]:
    """The assignments of the kernel's residual function for a step (paper: G·I + H'·dI/dt
    terms of the global net): ``out[r] = Σ G[r, c]·x_c + f_r(x, t)`` and
    ``out[m + r] = Σ D[r, c]·x_c`` for each of the m rows. With the matrices' numbers in the
    code, a Newton iteration of the paper's EV evaluates its residual about four times faster
    than through the row-compressed loops (which the initialisation still uses)."""
    m = G.shape[0]
    nl = dict(nl_assign)
    out: list[tuple[int, E.Expr]] = []

    def dot(row: np.ndarray) -> E.Expr | None:
        acc: E.Expr | None = None
        for c in np.flatnonzero(row):
            term = E.binop("*", E.Num(float(row[c])), E.Sym(names[c]))
            acc = term if acc is None else E.binop("+", acc, term)
        return acc

    for r in range(m):
        lin = dot(G[r])
        f = nl.get(r)
        e = lin if f is None else (f if lin is None else E.binop("+", lin, f))
        if e is not None:
            out.append((r, e))
        d = dot(D[r])
        if d is not None:
            out.append((m + r, d))
    return out


def band_order(rows, names: list[str]) -> list[str]:
    """The solved places in reverse Cuthill-McKee order of their coupling (two places are
    coupled when a relation uses both), so that the Jacobian is banded: a chain of N cells
    then factorises in O(N), where the alphabetical order of the names (``C1``, ``C10``,
    ``C100``, ...) filled the factors of a 256-cell chain with 4.5 times more non-zeros."""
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
    return E.evaluate(e, env, tables)


def _kernel():
    """The compiled stepping kernel (compiled once per machine, then loaded from numba's cache)."""
    from .kernel import kernel
    return kernel


