"""One build of a net for many values of its parameters: :func:`prepare` reduces the net and
generates its code once, :func:`bind` makes a :class:`~eleves_cir.stepping.system.System` of it
for given parameter values, and :func:`system_for` keeps the builds of a process, so that a run
with another value of a parameter compiles nothing (a parameter sweep).

Why: the parameters' values used to be written into the generated code, so that every new value
was a new build (0.2 s for the paper EV in a warm process, 0.3-0.7 s from a cold one, against
0.15 s to step 2 s of it).  Now every number a parameter reaches is a run-time number
(:mod:`eleves_cir.reduction.params`): the code reads it from a vector, and G, D and the initial
values are computed from their trees at each bind.  A bind costs the evaluation of those trees,
the check of the build's decisions and the loading of the machine code made before (about 1 ms
a module): 6.6 ms for the paper EV on a quiet machine, against 0.215 s for a build (24 ms
against 0.75 s with a load average of 6; benchmarks/run.py --only rebind).

Where a reduction depends on a value (a coefficient zero at the build's values and dropped, a
place solved for by the magnitude of its coefficient, the dummy derivatives of the index
reduction, the weights of a hidden constraint), the decision was recorded while the build ran;
:func:`bind` checks them for the new values and refuses with :class:`Rebuild` (naming the
decision and the parameters) a value that breaks one; :func:`system_for` then builds the net
again for those values, and keeps both builds.  The numbers of a bound system are those of a
build made for its values, to the bit: each number is its tree's value, the same float operations
as the folding that made it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import struct
import weakref
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import RunError, UsageError
from ..language import expr as E
from ..net import Net, write_net
from ..reduction import params as P
from ..reduction.index import IndexReduction

if TYPE_CHECKING:
    from .system import Layout, System


class Rebuild(RunError):
    """A build that does not serve these parameter values: a decision of the build that they
    break (``broken``), or an initialisation that is singular for them (``numeric``: a build
    with the numeric part of the index reduction is needed)."""

    def __init__(self, broken: P.Broken | str, numeric: bool = False):
        text = broken if isinstance(broken, str) else broken.message()
        super().__init__(f"the build of this net does not serve these parameter values: {text}",
                         hint="build the net for these values (simulate does it by itself)")
        self.broken = broken
        self.numeric = numeric


# ---------------------------------------------------------------------------------------------
# the relations with the parameters' values in, as numbers that keep their trees

def numeric_rows(net: Net, values: Mapping[str, float]):
    """The net's relations with the parameter values in, as rows (Σ lin·p + Σ der·p' + f = s),
    with the states, the declared states and every place's initial value (as floats, and as
    numbers that keep the trees of the parameters they read)."""
    from ..reduction.elimination import Row, constant
    pnum = {k: E.Num(v, tree=E.Sym(k)) for k, v in values.items()}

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
        w = constant(num(a.weight)) if a.weight is not None else E.ZERO
        bucket = rows_by_name[a.transition].lin if a.kind == "lin" else rows_by_name[a.transition].der
        bucket[a.place] = E.binop("+", bucket.get(a.place, E.ZERO), w)  # type: ignore[arg-type]
    # a derivative of weight zero (a rotor inertia Jm = 0) is no derivative: the place is a
    # state only where some relation keeps a non-zero weight on its derivative
    for row in rows:
        if any(w == E.ZERO for w in row.der.values()):
            row.der = {p: w for p, w in row.der.items() if w != E.ZERO}
    declared = states
    states = {p for row in rows for p in row.der}
    start_nums = {p.name: constant(num(p.init)) for p in net.places}
    start = {k: v.value for k, v in start_nums.items()}
    return num, all_names, rows, states, declared, start, start_nums


def reduce_index(net: Net, rows: list, places: list[str], states: set[str], declared: set[str],
                 start: dict[str, float], marking: Mapping[str, int], numeric: bool = True):
    """Index reduction for ``marking`` (eleves_cir/reduction/index.py): the rows, places and
    states of the index-1 system, its account, the warnings on tied initial values, the initial
    values (the declared ones projected onto the constraints that tie states), and the function
    ``project(values, binding=None) -> (values, warnings)`` that does that projection from other
    values of the places (a restart after a firing changed the structure) and of the parameters
    (``binding``); None when nothing ties states."""
    from ..reduction.elimination import coef
    from ..reduction.index import consistent_start
    from ..reduction.index import reduce_index as reduce
    marking0 = {m for m, k in marking.items() if k > 0}
    weights: dict[str, E.Num] = {}
    for row in rows:
        for p, w in row.der.items():
            weights[p] = E.binop("+", weights.get(p, E.ZERO), E.call("abs", (coef(w),)))  # type: ignore[assignment]
    tables = {t.name: (t.xs, t.ys) for t in net.tables}
    t0 = float(net.analysis_dict.get("start", 0.0))
    try:
        red = reduce(rows, places, states, marking0, start, weights, t0, tables,
                     tuple(sorted(marking0)) if net.modes else (), numeric)
    except E.ExprError as exc:
        raise RunError(f"index reduction: {exc}") from None
    if not red.report.changed:
        return rows, places, states, red.report, [], start, None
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

    def project(values: Mapping[str, float], binding: P.Binding | None = None,
                t: float = t0) -> tuple[dict[str, float], list[str]]:
        out = {p: float(values.get(p, 0.0)) for p in red.places}
        moved, warnings = consistent_start(red, out, weights, declared, t, tables, origin_of,
                                           binding)
        out.update(moved)
        return out, warnings

    new_start, warnings = project(start)
    return red.rows, red.places, red.states, report, warnings, new_start, project


def residual_assign(G_rows: list, D_rows: list, names: list[str],
                    nl_assign: list) -> list[tuple[int, E.Expr]]:
    """The assignments of the kernel's residual function for a step (paper: G·I + H'·dI/dt
    terms of the global net): ``out[r] = Σ G[r, c]·x_c + f_r(x, t)`` and
    ``out[m + r] = Σ D[r, c]·x_c`` for each of the m rows.  With the matrices' numbers in the
    code, a Newton iteration of the paper's EV evaluates its residual about four times faster
    than through the row-compressed loops (which the initialisation still uses).

    ``G_rows[r]``: the (column, number) of the entries of row r of G, by column (likewise
    ``D_rows``): a number that depends on parameters is a run-time number of the code, the
    others constants; an entry whose number is zero is left out (a decision of the build when
    it depends on parameters)."""
    m = len(G_rows)
    nl = dict(nl_assign)
    out: list[tuple[int, E.Expr]] = []

    def dot(entries) -> E.Expr | None:
        acc: E.Expr | None = None
        for c, w in entries:
            if w == E.ZERO:
                continue
            term = E.binop("*", w, E.Sym(names[c]))
            acc = term if acc is None else E.binop("+", acc, term)
        return acc

    for r in range(m):
        lin = dot(G_rows[r])
        f = nl.get(r)
        e = lin if f is None else (f if lin is None else E.binop("+", lin, f))
        if e is not None:
            out.append((r, e))
        d = dot(D_rows[r])
        if d is not None:
            out.append((m + r, d))
    return out


def _tree_key(t: E.Expr, memo: dict[int, tuple[E.Expr, tuple]]) -> tuple:
    """A structural key of a number's tree (equal trees, one run-time number); ``memo``: node
    identity -> (node, key), the node kept alive with its identity."""
    stack: list[tuple[E.Expr, bool]] = [(t, False)]
    while stack:
        n, ready = stack.pop()
        if id(n) in memo:
            continue
        tn = type(n)
        if tn is E.Num:
            memo[id(n)] = (n, ("n", struct.pack("<d", float(n.value))))  # type: ignore[attr-defined]
            continue
        if tn is E.Sym:
            memo[id(n)] = (n, ("s", n.name))  # type: ignore[attr-defined]
            continue
        kids = (n.a,) if tn is E.Neg else (n.a, n.b) if tn is E.Bin else n.args  # type: ignore[attr-defined]
        if not ready:
            stack.append((n, True))
            stack.extend((k, False) for k in kids)
            continue
        head = ("-",) if tn is E.Neg else ("b", n.op) if tn is E.Bin else ("c", n.fn)  # type: ignore[attr-defined]
        memo[id(n)] = (n, (*head, *(memo[id(k)][1] for k in kids)))
    return memo[id(t)][1]


# ---------------------------------------------------------------------------------------------
# the build

@dataclass(frozen=True, eq=False)
class Prepared:
    """A net reduced and its code generated, for any values of its parameters that keep its
    decisions (``decisions``, made for the values ``nominal``).  :func:`bind` makes a system of
    it.  ``structural``: the parameters any other value of which needs a new build (the
    parameters they are computed from included); ``conditional``: those for which only a value
    that crosses a limit does (a coefficient that would become zero, the order of two
    magnitudes)."""

    net: Net
    backend: str
    options: tuple              # (reduce, explicit, marking as a tuple of tokens)
    numeric: bool
    nominal: Mapping[str, float]
    decisions: P.Decisions
    structural: frozenset[str]
    conditional: frozenset[str]
    layout: Layout              # what the system's indices mean (no value changes it)
    exprs: dict                 # the expressions of the system's Functions
    G_entries: tuple            # (row, column, number) of G
    D_entries: tuple
    start_nums: Mapping[str, E.Num]   # every place's initial value, before any projection
    project: Callable | None    # the projection onto the constraints that tie states
    slots: tuple                # the trees of the run-time numbers, by index
    code: object                # the numba backend's NativeCode, or the Python module
    n_params: int
    index_report: IndexReduction
    build_seconds: float


def _same(a: Mapping[str, float], b: Mapping[str, float]) -> bool:
    return a.keys() == b.keys() and all(
        struct.pack("<d", a[k]) == struct.pack("<d", b[k]) for k in a)


def prepare(net: Net, overrides: Mapping[str, float] | None = None, backend: str = "numpy",
            reduce: bool = True, explicit: bool = True, marking: Mapping[str, int] | None = None,
            numeric: bool = False) -> Prepared:
    """Reduce ``net`` for the parameter values ``overrides`` (alias elimination, index reduction
    for ``marking``, the initial one by default, explicit and terminal elimination), and
    generate its code with every parameter-dependent number a run-time number; record the
    decisions made on values (:mod:`eleves_cir.reduction.params`).  ``numeric``: also the
    numeric part of the index reduction (hidden constraints)."""
    import time

    from ..codegen import pysource as codegen
    from ..reduction.elimination import (
        Reduction,
        coef,
        eliminate_aliases,
        eliminate_explicit,
        eliminate_terminal,
    )
    from .system import band_order, param_values
    t_start = time.perf_counter()
    if backend not in ("numpy", "numba"):
        raise UsageError(f"unknown backend '{backend}'", hint="use numpy or numba")
    pv = param_values(net, overrides)
    rec = P.Decisions(pv)
    if marking is None:
        marking = {md.name: md.tokens for md in net.modes}
    with rec.active():
        with rec.during("the net's weights with the parameters' values in"):
            num, all_names, rows, states, declared, start, start_nums = numeric_rows(net, pv)
        relations = tuple(rows)  # no pass changes a row in place: they make new ones
        rec.start_params = P.tree_params(start_nums.values())
        if reduce:
            with rec.during("alias elimination"):
                red = eliminate_aliases(rows, all_names, states, frozenset(declared - states))
            rows, names = red.rows, red.kept
        else:
            names = all_names
        with rec.during("index reduction"):
            rows, names, states, index_report, warnings, start, project = reduce_index(
                net, rows, names, states, declared, start, marking, numeric)
        if reduce:
            if index_report.changed:
                # the states made algebraic are often aliases now (C2.v = C1.v): a second pass
                with rec.during("alias elimination after the index reduction"):
                    red2 = eliminate_aliases(rows, names, states)
                    first = red.eliminated
                    composed = {p: E.substitute(e, lambda s: red2.eliminated.get(s.name))
                                for p, e in first.items()}
                composed.update(red2.eliminated)
                red = Reduction(red2.rows, red2.kept, composed, red.removed_rows + red2.removed_rows)
            else:
                red = Reduction(rows, names, red.eliminated, red.removed_rows)
            if explicit:
                with rec.during("explicit elimination"):
                    red = eliminate_explicit(red, states, units={p.name: p.unit for p in net.places})
                with rec.during("terminal elimination"):
                    red = eliminate_terminal(red, states)
            rows, names, elim = red.rows, red.kept, red.eliminated
        else:
            elim = {}

        def kept(e: E.Expr) -> E.Expr:
            return E.substitute(num(e), lambda s: elim.get(s.name)) if elim else num(e)

        names = band_order(rows, names)
        index = {nm: j for j, nm in enumerate(names)}
        tables = {t.name: k for k, t in enumerate(net.tables)}
        G_entries, D_entries = [], []
        G_rows: list[list] = []
        D_rows: list[list] = []
        for i, row in enumerate(rows):
            G_rows.append(sorted((index[p], coef(w)) for p, w in row.lin.items()))
            D_rows.append(sorted((index[p], coef(w)) for p, w in row.der.items()))
            G_entries += [(i, j, w) for j, w in G_rows[-1]]
            D_entries += [(i, j, w) for j, w in D_rows[-1]]
        mode_names = [md.name for md in net.modes]
        mindex = {nm: k for k, nm in enumerate(mode_names)}
        row_modes = [tuple(mindex[x] for x in row.modes) for row in rows]
        src_assign, nl_assign, jac_assign = [], [], []
        jr, jc = [], []
        nl_rows = []
        with rec.during("the generated functions"):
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
            model = (("f_src", src_assign), ("f_nl", nl_assign), ("f_jac", jac_assign),
                     ("f_guard", guards), ("f_out", outs), ("f_all", places_all))
            # the run-time numbers: one per distinct tree
            slots: list[E.Expr] = []
            slot_of: dict[tuple, int] = {}
            keys: dict[int, tuple[E.Expr, tuple]] = {}

            def slot(n: E.Num) -> int:
                k = _tree_key(n.tree, keys)  # type: ignore[arg-type]
                s = slot_of.get(k)
                if s is None:
                    s = slot_of[k] = len(slots)
                    slots.append(n.tree)  # type: ignore[arg-type]
                return s

            table_data = [(t.xs, t.ys) for t in net.tables]
            if backend == "numpy":
                # the reference: plain Python source, lazy if()
                src, _ = codegen.module_source(model, index, table_data, tables, slot)
                code: object = codegen.load_module(src, "py")
            else:
                # native code straight from the trees (LLVM, milliseconds): the kernel's
                # functions, and the outputs and full state evaluated on the samples after the run
                from ..codegen.llvm import native_code
                model += (("f_res", residual_assign(G_rows, D_rows, names, nl_assign)),)
                code = native_code(model, index, table_data, tables, cold=("f_out", "f_all"),
                                   params=slot)
    structural, conditional = rec.parameters()
    exprs = {p.name: p.expr for p in net.params}
    structural = P.closure(structural, exprs)
    conditional = P.closure(conditional, exprs) - structural
    from .system import Layout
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
    exprs_of = dict(nl_exprs=tuple(nl_assign), src_exprs=tuple(src_assign),
                    elim_exprs={k: kept(E.Sym(k)) for k in elim},
                    relations=relations if reduce and explicit else ())
    return Prepared(net, backend, (reduce, explicit, layout.reduced_for), numeric, pv, rec,
                    structural, conditional, layout, exprs_of, tuple(G_entries), tuple(D_entries),
                    start_nums, project, tuple(slots), code, len(slots), index_report,
                    time.perf_counter() - t_start)


def bind(prep: Prepared, overrides: Mapping[str, float] | None = None, reused: bool = True,
         because: str | None = None) -> System:
    """The system of ``prep`` for the parameter values ``overrides``: G, D, the initial values
    and the run-time numbers computed from their trees (the same numbers, to the bit, as a build
    made for these values), the generated functions loaded with them.  Raises
    :class:`Rebuild` when the values break a decision of the build (naming it), or make its
    initialisation singular.  ``reused``: what the system's ``diagnostics.build`` says of it;
    ``because``: why the builds kept before did not serve (``rebuilt_because``)."""
    import time

    from .system import Diagnostics, Functions, Matrices, System, _kernel, param_values
    t_start = time.perf_counter()
    lay = prep.layout
    pv = param_values(prep.net, overrides)
    b = P.Binding(pv)
    b.start = {nm: b.num(w) for nm, w in prep.start_nums.items()}
    if not _same(pv, prep.nominal):
        broken = prep.decisions.broken(b)
        if broken is not None:
            raise Rebuild(broken)
    m, n = len(lay.transition_names), len(lay.names)
    try:
        values = [b.value(t) for t in prep.slots]
        G = np.zeros((m, n))
        D = np.zeros((m, n))
        Gm = np.zeros((m, n), bool)
        Dm = np.zeros((m, n), bool)
        for i, j, w in prep.G_entries:
            G[i, j] += b.num(w)
            Gm[i, j] = w.tree is not None
        for i, j, w in prep.D_entries:
            D[i, j] += b.num(w)
            Dm[i, j] = w.tree is not None
        if prep.project is not None:
            start, warnings = prep.project(b.start, b)
        else:
            start, warnings = b.start, []
    except E.ExprError as exc:
        raise Rebuild(f"a number of the build cannot be computed for these values ({exc})") from None
    names = lay.names
    init = np.array([start.get(nm, 0.0) for nm in names]) if n else np.zeros(0)
    if prep.backend == "numpy":
        mod = prep.code
        made = ("f_src", "f_nl", "f_jac", "f_guard", "f_out", "f_all")  # prepare's model
        funcs = (dict(zip(made, mod._bind(values))) if prep.n_params  # type: ignore[attr-defined]
                 else {f: getattr(mod, f) for f in made})
    else:
        funcs = prep.code.functions(values)  # type: ignore[attr-defined]
    project = prep.project
    if project is not None:
        def start_from(vals: Mapping[str, float]) -> np.ndarray:
            out = project(vals, b)[0]
            return np.array([out.get(nm, 0.0) for nm in names])
    else:
        def start_from(vals: Mapping[str, float]) -> np.ndarray:
            return np.array([vals.get(nm, 0.0) for nm in names])
    info = {"reused": reused, "structural": sorted(prep.structural),
            "conditional": sorted(prep.conditional), "decisions": len(prep.decisions),
            "runtime_numbers": prep.n_params, "build_s": round(prep.build_seconds, 4)}
    if because is not None:
        info["rebuilt_because"] = because
    functions = Functions(
        backend=prep.backend, f_src=funcs["f_src"], f_nl=funcs["f_nl"], f_jac=funcs["f_jac"],
        f_guard=funcs["f_guard"], f_out=funcs["f_out"], f_all=funcs["f_all"],
        start_from=start_from, f_res=funcs.get("f_res"),
        kernel=_kernel() if prep.backend == "numba" else None, nums=b.num, **prep.exprs)
    system = System(layout=lay,
                    matrices=Matrices(G=G, D=D, init=init, runtime=(Gm, Dm)),
                    functions=functions,
                    diagnostics=Diagnostics(index_reduction=prep.index_report,
                                            warnings=tuple(warnings), build=info))
    if not prep.numeric and n <= 1000:
        from ..reduction.index import singular_matrix
        t0 = float(prep.net.analysis_dict.get("start", 0.0))
        # with no place left to solve, every place was computed explicitly: a singular net
        # would have been divided by a rounding residue, so the numeric checks run on the rows
        if n == 0 or singular_matrix(system.init_matrix(np.array(lay.reduced_for, int),
                                                        init, t0)[0]):
            raise Rebuild("the initialisation is singular: the numeric part of the index "
                          "reduction is needed", numeric=True)
    info["bind_s"] = round(time.perf_counter() - t_start, 4)
    return system


def build(net: Net, overrides: Mapping[str, float] | None = None, backend: str = "numpy",
          reduce: bool = True, explicit: bool = True, marking: Mapping[str, int] | None = None,
          numeric: bool = False) -> System:
    """A new build of ``net`` for these values, bound to them (what ``build_system`` does):
    the initialisation's matrix is checked at its starting point, and only when it is singular
    does the build run again with the numeric part of the index reduction."""
    prep = prepare(net, overrides, backend, reduce, explicit, marking, numeric)
    try:
        return bind(prep, overrides, reused=False)
    except Rebuild as exc:
        if not exc.numeric or numeric:
            raise
    return build(net, overrides, backend, reduce, explicit, marking, numeric=True)


# ---------------------------------------------------------------------------------------------
# the builds of a process

BUILDS_PER_NET = 8    # builds kept per (net, backend, marking): one per region of decisions
NETS_KEPT = 16        # (net, backend, marking) kept, the least recently used dropped first
_builds: dict[tuple, list[Prepared]] = {}
_digests: dict[int, tuple[weakref.ref, str]] = {}
counters = {"prepared": 0, "bound": 0}  # builds made and binds done in this process (tests)


def net_digest(net: Net) -> str:
    """The SHA-256 of the net's canonical text (kept per net object: 7 ms for the paper EV)."""
    got = _digests.get(id(net))
    if got is not None and got[0]() is net:
        return got[1]
    digest = hashlib.sha256(write_net(net).encode()).hexdigest()
    key = id(net)
    try:
        ref = weakref.ref(net, lambda _r: _digests.pop(key, None))
    except TypeError:
        return digest
    _digests[id(net)] = (ref, digest)
    return digest


def system_for(net: Net, overrides: Mapping[str, float] | None = None, backend: str = "numpy",
               marking: Mapping[str, int] | None = None, reduce: bool = True,
               explicit: bool = True) -> System:
    """The system of ``net`` for these parameter values, from a build of this process when one
    serves them (its decisions hold), else from a new build, which is kept.  Its
    ``build_info`` says whether a build was reused, the parameters that are structural and
    conditional, and why the builds kept did not serve (``rebuilt_because``)."""
    if marking is None:
        marking = {md.name: md.tokens for md in net.modes}
    key = (net_digest(net), backend, tuple(int(marking.get(md.name, 0)) for md in net.modes),
           reduce, explicit)
    kept = _builds.pop(key, [])
    _builds[key] = kept  # the most recently used last
    while len(_builds) > NETS_KEPT:
        del _builds[next(iter(_builds))]
    reasons = []
    for prep in list(kept):
        try:
            system = bind(prep, overrides)
        except Rebuild as exc:
            reasons.append(str(exc.broken) if isinstance(exc.broken, str) else exc.broken.message())
            continue
        counters["bound"] += 1
        kept.remove(prep)
        kept.append(prep)
        return system
    numeric = False
    while True:
        prep = prepare(net, overrides, backend, reduce, explicit, marking, numeric)
        counters["prepared"] += 1
        try:
            system = bind(prep, overrides, reused=False,
                          because=reasons[-1] if reasons else None)
        except Rebuild as exc:
            if not exc.numeric or numeric:
                raise
            numeric = True
            continue
        break
    kept.append(prep)
    del kept[:-BUILDS_PER_NET]
    return system


def clear() -> None:
    """Forget the builds of this process."""
    _builds.clear()
