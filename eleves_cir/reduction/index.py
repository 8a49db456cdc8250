"""Structural index reduction: Pantelides' algorithm, then dummy derivatives (state selection).

Why: the solver integrates G·I + D·I' + f(I, t) = s(t) (the paper's G·I = H·S) as a DAE of
index 1: with the states held, the relations must determine every algebraic place and every
state derivative (the consistent initialisation at t = 0 and after a firing solves exactly
that).  The most ordinary connections break it: two capacitors in parallel (``C1.v = C2.v``), two
inductors in series (``L1.i = L2.i``), a capacitor across a voltage source (``C1.v = V(t)``), two
inertias on one shaft or on the two sides of a gear (``J1.w = N·J2.w``), an inertia held by a speed
source.  Such a relation constrains states: it holds for all t, so its time derivative holds too,
and that derivative is the relation the initialisation misses.

How (Pantelides 1988; Mattsson and Söderlind 1993, as ModelingToolkit and OpenModelica do):

1. Matching.  Variables are the places and their derivatives; a relation is matched to one of the
   highest-order variables it contains.  A relation that finds no augmenting path is part of a
   structurally singular subset: Pantelides differentiates every relation of that subset and
   introduces the derivatives of the variables it visited, then tries again.  It ends with each
   relation's number of differentiations.
2. State selection (dummy derivatives).  Of the highest derivatives that the differentiated
   relations contain, as many as there are such relations become *dummy derivatives*: algebraic
   places of their own (``der(C2.v)``).  Their places stop being states.  The choice is made level
   by level on the Jacobian of the differentiated relations (a non-singular square block), in an
   order of preference a user would pick: places that are not declared states first, then
   declared states of the smallest derivative weight (the smaller capacitor, inertia, inductor),
   then by name; so the choice does not depend on the order of the lines.
3. The relations are differentiated symbolically (total time derivative: the expression trees
   give the partial derivatives) and written back as rows of the same form.
4. What structure cannot see: a constraint that only a sum of linear relations states (two
   inductors in series through a parallel R-C: the two junction laws add up to L1.i = L2.i).
   When the initialisation's matrix is singular, the left null space of the relations affine in
   the unknowns gives those sums (:func:`hidden_constraints`); each replaces one of the
   relations it sums, and the reduction runs again.  What stays singular is named: relations
   that contradict (0 = 0.7, a cut of current sources) or repeat one another, or the relations
   and places of the smallest singular vectors.

The result is an index-1 system of the same form, which the rest of the pipeline (alias and
explicit elimination, code generation, the kernel) handles unchanged.  A net that needs no
reduction is returned as it was (checked first with one maximum matching): it steps exactly as
before, to the bit.

Initial values of tied states (:func:`consistent_start`): the declared initial values of the
states are projected onto the constraints in the metric of the derivative weights, the rule of
an impulsive connection: minimise Σ w_s·(x_s - x0_s)² subject to the constraints, with w_s the
weight of der(x_s) in its relations (C, L, J).  Two capacitors in parallel share their charge,
v = (C1·v1 + C2·v2)/(C1 + C2); series inductors keep their flux linkage; tied inertias their
angular momentum (through the ratio for a gear); a state tied to a source takes the source's
value.  When the declared values do not already agree, the result names every state moved, with
its line, in a warning (never a silent choice).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching

from ..errors import RunError
from ..language import expr as E
from . import params as P
from .elimination import Row, coef, constant
from .elimination import value as coef_value


def der_name(place: str, order: int = 1) -> str:
    """The name of the order-th derivative of ``place`` as a place of its own."""
    return "der(" * order + place + ")" * order


@dataclass(frozen=True)
class IndexReduction:
    """What the reduction did (for ``elevesc compile --explain`` and the result's metadata).

    ``differentiated``: (relation, times) of every relation differentiated; ``demoted``: the
    declared states that became algebraic; ``derived``: places that became states although not
    declared as such; ``dummies``: the new algebraic places (dummy derivatives); ``states``: the
    states after the reduction; ``marking``: the modes marked when it was computed."""

    differentiated: tuple[tuple[str, int], ...] = ()
    demoted: tuple[str, ...] = ()
    derived: tuple[str, ...] = ()
    dummies: tuple[str, ...] = ()
    states: tuple[str, ...] = ()
    marking: tuple[str, ...] = ()
    origins: tuple[tuple[str, str], ...] = ()  # (relation or place, file:line)
    combined: tuple[tuple[str, tuple[str, ...]], ...] = ()  # relation -> the relations summed

    @property
    def changed(self) -> bool:
        return bool(self.differentiated or self.combined)

    def lines(self) -> list[str]:
        """A readable account, one fact a line."""
        org = dict(self.origins)

        def named(n: str) -> str:
            return n + (f"  ({org[n]})" if org.get(n) else "")

        where = f" in the marking {', '.join(self.marking) or 'none'}" if self.marking else ""
        if not self.changed:
            return [f"index reduction{where}: none needed (index 1 as written); "
                    f"{len(self.states)} states"]
        out = [f"index reduction{where}: {len(self.differentiated)} relation(s) differentiated, "
               f"{len(self.demoted)} declared state(s) made algebraic; {len(self.states)} states"]
        for name, parts in self.combined:
            out.append(f"  combined into {name} (a constraint no relation states alone): "
                       + " + ".join(parts))
        for name, k in self.differentiated:
            out.append(f"  differentiated {'once' if k == 1 else f'{k} times'}: {named(name)}")
        for p in self.demoted:
            out.append(f"  state made algebraic: {named(p)} (its derivative is the dummy {der_name(p)})")
        for p in self.derived:
            out.append(f"  place made a state: {named(p)}")
        for p in self.dummies:
            if not any(p == der_name(q) for q in self.demoted):
                out.append(f"  dummy derivative: {p}")
        out.append("  states kept: " + (", ".join(self.states) or "none"))
        return out

    def as_meta(self) -> dict:
        return {"differentiated": [list(x) for x in self.differentiated],
                "demoted": list(self.demoted), "derived": list(self.derived),
                "dummies": list(self.dummies), "states": len(self.states),
                "combined": {k: list(v) for k, v in self.combined}}


def _places_of(row, places: set[str]) -> set[str]:
    return (set(row.lin) | E.symbols(row.nonlinear)) & places


def needs_reduction(rows: list, active: list[bool], places: list[str], states: set[str]) -> bool:
    """True when the active rows do not determine the algebraic places and the state
    derivatives with the states held (one maximum matching, ``scipy.sparse.csgraph``)."""
    pset = set(places)
    col = {p: j for j, p in enumerate(places)}  # the column of a state stands for its derivative
    r, c = [], []
    act = [k for k, a in enumerate(active) if a]
    for i, k in enumerate(act):
        row = rows[k]
        for p in _places_of(row, pset):
            if p not in states:
                r.append(i)
                c.append(col[p])
        for p in row.der:
            if p in col:
                r.append(i)
                c.append(col[p])
    if len(act) != len(places):
        return True
    if not act:
        return False
    m = csr_matrix((np.ones(len(r)), (r, c)), shape=(len(act), len(places)))
    match = maximum_bipartite_matching(m, perm_type="column")
    return bool(np.any(np.asarray(match) < 0))


class _Graph:
    """Pantelides' bipartite graph: variables (place, order), equations (row, order)."""

    def __init__(self):
        self.var_key: list[tuple[str, int]] = []
        self.var_id: dict[tuple[str, int], int] = {}
        self.var_diff: list[int] = []
        self.eq_key: list[tuple[int, int]] = []
        self.eq_inc: list[list[int]] = []
        self.eq_diff: list[int] = []
        self.assign: list[int] = []  # var -> equation

    def var(self, place: str, order: int) -> int:
        key = (place, order)
        v = self.var_id.get(key)
        if v is None:
            v = self.var_id[key] = len(self.var_key)
            self.var_key.append(key)
            self.var_diff.append(-1)
            self.assign.append(-1)
            if order > 0:
                self.var_diff[self.var(place, order - 1)] = v
        return v

    def equation(self, row: int, order: int, inc: list[int]) -> int:
        self.eq_key.append((row, order))
        self.eq_inc.append(sorted(set(inc)))
        self.eq_diff.append(-1)
        return len(self.eq_key) - 1

    def highest(self, v: int) -> bool:
        return self.var_diff[v] < 0

    def augment(self, i: int, colored_eqs: set[int], colored_vars: set[int]) -> bool:
        """An augmenting path from equation i over the highest variables (iterative DFS)."""
        assign = self.assign
        colored_eqs.add(i)
        for j in self.eq_inc[i]:
            if self.highest(j) and assign[j] < 0:
                assign[j] = i
                return True
        stack: list[tuple[int, int]] = [(i, 0)]  # (equation, next position in its incidence)
        via: list[int] = []  # via[k]: the variable that led from stack[k] to stack[k + 1]
        while stack:
            e, pos = stack[-1]
            inc = self.eq_inc[e]
            while pos < len(inc):
                j = inc[pos]
                pos += 1
                if not self.highest(j) or j in colored_vars:
                    continue
                colored_vars.add(j)
                e2 = assign[j]
                colored_eqs.add(e2)
                free = next((j2 for j2 in self.eq_inc[e2] if self.highest(j2) and assign[j2] < 0), -1)
                if free >= 0:
                    # flip the path: e2 takes the free variable, each equation the one below it
                    assign[free] = e2
                    assign[j] = e
                    for k in range(len(via) - 1, -1, -1):
                        assign[via[k]] = stack[k][0]
                    return True
                stack[-1] = (e, pos)
                stack.append((e2, 0))
                via.append(j)
                break
            else:
                stack.pop()
                if via:
                    via.pop()
        return False


def _row_places(row, pset: set[str]) -> tuple[list[str], list[str]]:
    """(places of order 0, places whose derivative appears) of a row."""
    return sorted(_places_of(row, pset)), sorted(p for p in row.der if p in pset)


def pantelides(rows: list, active: list[bool], places: list[str]) -> tuple[_Graph, dict[int, int]]:
    """Run Pantelides' algorithm on the active rows; return the graph and, per row index, the
    number of times it is differentiated (rows not differentiated are absent)."""
    g = _Graph()
    pset = set(places)
    for p in places:
        g.var(p, 0)
    for k, row in enumerate(rows):
        if not active[k]:
            continue
        p0, p1 = _row_places(row, pset)
        g.equation(k, 0, [g.var(p, 0) for p in p0] + [g.var(p, 1) for p in p1])
    # a maximum matching first (scipy), so that only the equations left over run the DFS
    n_eq, n_var = len(g.eq_key), len(g.var_key)
    r = [e for e in range(n_eq) for j in g.eq_inc[e] if g.highest(j)]
    c = [j for e in range(n_eq) for j in g.eq_inc[e] if g.highest(j)]
    if n_eq and r:
        m = csr_matrix((np.ones(len(r)), (r, c)), shape=(n_eq, n_var))
        match = np.asarray(maximum_bipartite_matching(m, perm_type="column"))
        for e, j in enumerate(match):
            if j >= 0:
                g.assign[int(j)] = e
    matched = {g.assign[j] for j in range(n_var) if g.assign[j] >= 0}
    limit = 2 * len(places) + 8  # differentiations; a structurally singular net would loop
    for k0 in range(n_eq):
        if k0 in matched:
            continue
        i = k0
        rounds = 0
        while True:
            colored_eqs: set[int] = set()
            colored_vars: set[int] = set()
            if g.augment(i, colored_eqs, colored_vars):
                break
            rounds += 1
            if rounds > limit or not colored_vars and not any(g.eq_inc[e] for e in colored_eqs):
                raise _Singular([g.eq_key[e][0] for e in sorted(colored_eqs)],
                                sorted({g.var_key[v][0] for e in colored_eqs for v in g.eq_inc[e]}))
            for v in sorted(colored_vars):
                p, o = g.var_key[v]
                g.var(p, o + 1)
            for e in sorted(colored_eqs):
                row, o = g.eq_key[e]
                inc = [g.var(*_up(g.var_key[v])) for v in g.eq_inc[e]] + list(g.eq_inc[e])
                g.eq_diff[e] = g.equation(row, o + 1, inc)
            for v in sorted(colored_vars):
                g.assign[g.var_diff[v]] = g.eq_diff[g.assign[v]]
            i = g.eq_diff[i]
    times: dict[int, int] = {}
    for row, o in g.eq_key:
        if o > times.get(row, 0):
            times[row] = o
    return g, times


def _up(key: tuple[str, int]) -> tuple[str, int]:
    return key[0], key[1] + 1


class _Singular(Exception):
    """Pantelides found a subset of relations that no differentiation makes regular."""

    def __init__(self, rows: list[int], places: list[str]):
        super().__init__("structurally singular")
        self.rows = rows
        self.places = places


# ---------------------------------------------------------------------------------------------
# the relations as expressions of the variables of every order

def residual_expr(row) -> E.Expr:
    """Σ lin·p + Σ der·der(p) + nonlinear - source, with der(p) a symbol ``der(p)``."""
    e: E.Expr = E.ZERO
    for p, w in sorted(row.lin.items()):
        e = E.binop("+", e, E.binop("*", coef(w), E.Sym(p)))
    for p, w in sorted(row.der.items()):
        e = E.binop("+", e, E.binop("*", coef(w), E.Sym(der_name(p))))
    e = E.binop("+", e, row.nonlinear)
    return E.binop("-", e, row.source)


def time_derivative(e: E.Expr, order_of: dict[str, tuple[str, int]]) -> E.Expr:
    """d e / dt: Σ ∂e/∂x·x' over the variables x of ``order_of`` (name -> (place, order)), plus
    ∂e/∂t.  New derivative names are added to ``order_of``."""
    out = E.diff(e, E.TIME)
    for name in sorted(E.symbols(e) & order_of.keys()):
        d = E.diff(e, name)
        if d == E.ZERO:
            continue
        p, k = order_of[name]
        nxt = der_name(p, k + 1)
        order_of[nxt] = (p, k + 1)
        out = E.binop("+", out, E.binop("*", d, E.Sym(nxt)))
    return out


@dataclass(frozen=True)
class Reduced:
    """The index-1 rows, their places and states, and the account of the reduction."""

    rows: list
    places: list[str]
    states: set[str]
    report: IndexReduction
    constraints: tuple[int, ...]  # indices into rows of the relations that tie states (order 0)
    init_guess: dict[str, float]


def _active(rows: list, marked: set[str]) -> list[bool]:
    return [not r.modes or any(m in marked for m in r.modes) for r in rows]


def reduce_index(rows: list, places: list[str], states: set[str], marked: set[str],
                 init: dict[str, float], weights: dict[str, float], t0: float = 0.0,
                 tables: dict | None = None, marking: tuple[str, ...] = (),
                 numeric: bool = True) -> Reduced:
    """Reduce the rows active in the marking ``marked`` (the modes holding a token) to index 1
    (see the module's docstring).

    ``init``: the initial values (or guesses) of the places, where the Jacobians that choose
    the dummy derivatives are evaluated; ``weights``: the derivative weight of each state.

    Structure alone misses constraints that only a combination of linear relations shows (two
    inductors in series through a resistor and a capacitor in parallel: the two junction laws
    add up to L1.i = L2.i).  So the initialisation's Jacobian is also checked numerically; when
    it is singular, the left null space of the relations that are affine in the unknowns gives
    those combinations, each replaces one of its relations, and the reduction runs again.
    Raises :class:`RunError` naming the relations and places of what stays singular.
    ``numeric=False`` skips that check (build_system makes it on the compiled system, where it
    costs a factorisation of the solved places only, and comes back here when it fails).
    """
    origins = tuple((r.name, r.origin) for r in rows if r.origin)
    combined: dict[str, tuple[str, ...]] = {}
    current = rows
    J, row_ids, cols, red = None, [], places, None
    for _ in range(4):
        active = _active(current, marked)
        if not needs_reduction(current, active, places, states):
            red = Reduced(current, places, states,
                          IndexReduction(states=tuple(p for p in places if p in states),
                                         marking=marking, origins=origins), (), {})
        else:
            try:
                red = _pantelides_reduction(current, places, states, active, init, weights,
                                            t0, tables, marking, origins)
            except RunError:
                # dependent constraints: a combination of relations may say more (0 = 0.7)
                found = hidden_constraints(current, active, places, states, init, t0, tables)
                if found is None:
                    raise
                current, more = found
                combined.update(more)
                continue
        if not numeric:
            return red
        guess = {**init, **red.init_guess}
        J, row_ids, cols = init_jacobian(red.rows, _active(red.rows, marked), red.places,
                                         red.states, guess, t0, tables)
        if not singular_matrix(J):
            _record_regular(red, marked, t0, tables)
            if combined:
                rep = red.report
                red = Reduced(red.rows, red.places, red.states, IndexReduction(
                    rep.differentiated, rep.demoted, rep.derived, rep.dummies, rep.states,
                    rep.marking, rep.origins, tuple(sorted(combined.items()))),
                    red.constraints, red.init_guess)
            return red
        found = hidden_constraints(current, active, places, states, init, t0, tables)
        if found is None:
            raise _numeric_singular_error(J, [red.rows[i] for i in row_ids], cols, red.states)
        current, more = found
        combined.update(more)
    raise _numeric_singular_error(J, [red.rows[i] for i in row_ids] if red else [], cols,
                                  red.states if red else states)


def _record_regular(red: Reduced, marked: set[str], t0: float, tables: dict | None) -> None:
    """The numeric check found the initialisation's Jacobian regular at the start: replayed for
    other values of the parameters (and of the start they give)."""
    rec = P.current()
    if rec is None:
        return
    names = (P.tree_params(x for r in red.rows for x in (*r.lin.values(), *r.der.values(),
                                                         r.nonlinear))
             | rec.start_params)
    if not names:
        return
    active = _active(red.rows, marked)

    def regular(b: P.Binding) -> bool:
        guess = {**b.start, **{p: float(b.start.get(p, 0.0)) for p in red.init_guess}}
        J, _, _ = init_jacobian(red.rows, active, red.places, red.states, guess, t0, tables, b)
        return not singular_matrix(J)
    rec.choice("the initialisation's Jacobian of the index-reduced relations is regular at the "
               "start", names, regular)


def _pantelides_reduction(rows, places, states, active, init, weights, t0, tables, marking,
                          origins) -> Reduced:
    try:
        g, times = pantelides(rows, active, places)
    except _Singular as exc:
        raise _singular_error(rows, exc.rows, exc.places) from None
    # every derivative of every order, as a symbol name -> (place, order)
    order_of: dict[str, tuple[str, int]] = {}
    for (p, o) in g.var_key:
        order_of[der_name(p, o) if o else p] = (p, o)
    # the differentiated relations, as expressions
    exprs: dict[tuple[int, int], E.Expr] = {}
    for k, n in sorted(times.items()):
        e = residual_expr(rows[k])
        exprs[(k, 0)] = e
        for o in range(1, n + 1):
            e = time_derivative(e, order_of)
            exprs[(k, o)] = e
    wv = {p: coef_value(w) for p, w in weights.items()}
    dummies = _select_dummies(g, rows, times, exprs, order_of, states, init, wv, t0, tables)
    rec = P.current()
    if rec is not None:
        # the choice is made on numbers: the Jacobian of the differentiated relations at the
        # start, and the derivative weights; replayed for other values of what they read
        names = (P.tree_params(exprs.values()) | P.tree_params(weights.values())
                 | rec.start_params)
        if names:
            def same(b: P.Binding) -> bool:
                try:
                    return _select_dummies(g, rows, times, exprs, order_of, states, b.start,
                                           {p: b.coef(w) for p, w in weights.items()}, t0,
                                           tables, b.num) == dummies
                except RunError:
                    return False
            rec.choice("the dummy derivatives " + ", ".join(sorted(der_name(p, o) for p, o in dummies))
                       + " are chosen on the Jacobian at the start and on the derivative weights",
                       names, same)
    return _rebuild(rows, places, states, times, exprs, order_of, dummies, marking, origins, init)


# ---------------------------------------------------------------------------------------------
# the numbers: the initialisation's Jacobian, hidden constraints, what stays singular

DENSE_CHECK = 1000  # above this many places the numeric checks are skipped (the run still checks)


def init_jacobian(rows: list, active: list[bool], places: list[str], states: set[str],
                  values: dict[str, float], t0: float, tables: dict | None,
                  binding: P.Binding | None = None):
    """The Jacobian of the consistent initialisation at ``values``: per active row, ∂/∂p of the
    algebraic places and ∂/∂p' of the states (dense; None beyond DENSE_CHECK places).
    ``binding``: other values of the parameters than those the rows were built with."""
    val = binding.coef if binding is not None else coef_value
    nums = binding.num if binding is not None else None
    row_ids = [k for k, a in enumerate(active) if a]
    if len(places) > DENSE_CHECK:
        return None, row_ids, places
    col = {p: j for j, p in enumerate(places)}
    J = np.zeros((len(row_ids), len(places)))
    env = {p: float(values.get(p, 0.0)) for p in places}
    env[E.TIME] = t0
    for i, k in enumerate(row_ids):
        row = rows[k]
        for p, w in row.lin.items():
            if p in col and p not in states:
                J[i, col[p]] += val(w)
        for p, w in row.der.items():
            if p in col:
                J[i, col[p]] += val(w)
        if row.nonlinear != E.ZERO:
            for p in sorted(E.symbols(row.nonlinear) & col.keys()):
                if p in states:
                    continue
                d = E.diff(row.nonlinear, p)
                if d != E.ZERO:
                    try:
                        J[i, col[p]] += E.evaluate(d, env, tables, nums)
                    except E.ExprError:
                        J[i, col[p]] = np.nan
    return J, row_ids, places


def _equilibrated(J: np.ndarray) -> np.ndarray:
    """Rows, then columns, scaled to a largest entry of one (units of every size mix here)."""
    A = np.where(np.isfinite(J), J, 0.0)
    r = np.max(np.abs(A), axis=1) if A.size else np.zeros(0)
    A = A / np.where(r > 0, r, 1.0)[:, None]
    c = np.max(np.abs(A), axis=0) if A.size else np.zeros(0)
    return A / np.where(c > 0, c, 1.0)[None, :]


def singular_matrix(J: np.ndarray | None) -> bool:
    """Whether the (equilibrated) initialisation Jacobian is singular: a zero row or column, or
    a pivot of a partially pivoted LU below 1e-13 (the kernel refuses pivots below 1e-13 of
    their column too)."""
    if J is None or J.size == 0:
        return False
    if J.shape[0] != J.shape[1]:
        return True
    import scipy.linalg as sla
    A = _equilibrated(J)
    if np.any(np.max(np.abs(A), axis=1) == 0) or np.any(np.max(np.abs(A), axis=0) == 0):
        return True
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sla.LinAlgWarning)  # a zero pivot is the answer here
        lu, _ = sla.lu_factor(A, check_finite=False)
    return bool(np.any(np.abs(np.diag(lu)) <= 1e-13))


def hidden_constraints(rows: list, active: list[bool], places: list[str], states: set[str],
                       init: dict[str, float], t0: float, tables: dict | None):
    """Combinations of relations that tie states although no relation does alone.

    Among the rows that hold in every marking and are affine in the unknowns (their nonlinear
    part reads states and time only), the left null space of their Jacobian in the unknowns
    (algebraic places, state derivatives) gives combinations free of every unknown: relations
    between states and sources.  Each replaces one of the rows it combines (a pivoted QR of the
    null space picks rows whose replacement is invertible).  Returns the new rows and, per
    replaced row, the rows combined; None when there is no such combination.
    """
    import scipy.linalg as sla
    algebraic = set(places) - states
    cand = [k for k, a in enumerate(active)
            if a and not rows[k].modes and not (E.symbols(rows[k].nonlinear) & algebraic)]
    if not cand or len(places) > DENSE_CHECK:
        return None
    _no_place_left(rows, [k for k in cand if rows[k].nonlinear == E.ZERO], places, t0, tables)
    J, _, _ = init_jacobian([rows[k] for k in cand], [True] * len(cand), places, states, init,
                            t0, tables)
    # rows and columns scaled to a largest entry of one (a capacitor's 1e-6 F derivative
    # column beside unit junction laws would otherwise blur the null space); a left null
    # vector of the scaled matrix, scaled back by the rows' factors, is one of J
    scale = np.max(np.abs(J), axis=1)
    scale = np.where(scale > 0, scale, 1.0)
    A = J / scale[:, None]
    cs = np.max(np.abs(A), axis=0)
    A = A / np.where(cs > 0, cs, 1.0)[None, :]
    U, S, _ = np.linalg.svd(A, full_matrices=True)
    rank = int(np.sum(S > 1e-10 * (S[0] if len(S) else 1.0)))
    if rank >= len(cand):
        return None
    W = U[:, rank:].T / scale[None, :]  # combinations of the rows themselves
    _, _, piv = sla.qr(W, pivoting=True, mode="economic")
    piv = piv[:W.shape[0]]
    W = np.linalg.solve(W[:, piv], W)  # each combination: 1 on its own row, 0 on the others'
    W[np.abs(W) < 1e-9 * np.max(np.abs(W))] = 0.0
    out = list(rows)
    combined: dict[str, tuple[str, ...]] = {}
    changed = False
    for j, p in enumerate(piv):
        used = [(cand[i], float(W[j, i])) for i in np.flatnonzero(W[j])]
        if len(used) == 1:
            continue  # a relation that ties states by itself: the structure sees it already
        changed = True
        row = _combination(rows, used, algebraic)
        if row is None:
            return None
        base = rows[cand[p]]
        out[cand[p]] = Row(base.name, (), row.lin, row.der, row.nonlinear, row.source,
                                base.origin)
        combined[base.name] = tuple(rows[k].name for k, _ in used)
        rec = P.current()
        if rec is not None:
            # the weights come from the coefficients of the candidates' places (their
            # nonlinear parts read no unknown); their sources and nonlinear parts enter the
            # combination as numbers that keep their trees
            names = P.tree_params(x for k in cand for x in (*rows[k].lin.values(),
                                                             *rows[k].der.values()))
            if names:
                rec.fixed(f"relation {base.name} is replaced by a combination of "
                          + ", ".join(combined[base.name]) + " whose weights (a null space of "
                          "the initialisation's Jacobian) are computed from the values", names)
        if not row.lin and row.nonlinear == E.ZERO:
            # no place left: the relations contradict each other (0 = s) or repeat one another
            names = [rows[k] for k, _ in used]
            try:
                value = E.evaluate(row.source, {E.TIME: t0}, tables)
            except E.ExprError:
                value = float("nan")
            raise _dependent_error(names, value)
    return (out, combined) if changed else None


def _no_place_left(rows: list, linear: list[int], places: list[str], t0: float,
                   tables: dict | None) -> None:
    """Raise when a combination of the linear rows leaves no place at all: 0 = s (relations
    that contradict each other, such as a cut of current sources) or 0 = 0 (relations that
    repeat one another, leaving a place undetermined)."""
    if not linear:
        return
    col = {p: j for j, p in enumerate(places)}
    A = np.zeros((len(linear), 2 * len(places)))  # values, then derivatives
    for i, k in enumerate(linear):
        for p, w in rows[k].lin.items():
            A[i, col[p]] += coef_value(w)
        for p, w in rows[k].der.items():
            A[i, len(places) + col[p]] += coef_value(w)
    scale = np.max(np.abs(A), axis=1)
    scale = np.where(scale > 0, scale, 1.0)
    U, S, _ = np.linalg.svd(A / scale[:, None], full_matrices=True)
    rank = int(np.sum(S > 1e-10 * (S[0] if len(S) and S[0] > 0 else 1.0)))
    if rank >= len(linear):
        return
    w = U[:, rank] / scale
    w = w / w[np.argmax(np.abs(w))]  # the largest weight one: 0 = 1 A - 0.3 A reads 0 = 0.7
    w[np.abs(w) < 1e-12] = 0.0
    used = [k for k, wk in zip(linear, w) if wk != 0]
    src: E.Expr = E.ZERO
    for k, wk in zip(linear, w):
        if wk != 0 and rows[k].source != E.ZERO:
            src = E.binop("+", src, E.binop("*", E.Num(float(wk)), rows[k].source))
    try:
        value = E.evaluate(src, {E.TIME: t0}, tables)
    except E.ExprError:
        value = float("nan")
    size = 0.0
    for k in used:
        try:
            size = max(size, abs(E.evaluate(rows[k].source, {E.TIME: t0}, tables)))
        except E.ExprError:
            pass
    raise _dependent_error([rows[k] for k in used], value if abs(value) > 1e-9 * size else 0.0)


def _combination(rows: list, used: list[tuple[int, float]], algebraic: set[str]):
    """Σ w·row over ``used``; the unknowns' coefficients must cancel (then set to zero)."""
    lin: dict[str, float] = {}
    size: dict[str, float] = {}
    der: dict[str, float] = {}
    dsize: dict[str, float] = {}
    nl: E.Expr = E.ZERO
    src: E.Expr = E.ZERO
    for k, w in used:
        r = rows[k]
        for p, c in r.lin.items():
            lin[p] = lin.get(p, 0.0) + w * coef_value(c)
            size[p] = max(size.get(p, 0.0), abs(w * coef_value(c)))
        for p, c in r.der.items():
            der[p] = der.get(p, 0.0) + w * coef_value(c)
            dsize[p] = max(dsize.get(p, 0.0), abs(w * coef_value(c)))
        if r.nonlinear != E.ZERO:
            nl = E.binop("+", nl, E.binop("*", E.Num(w), r.nonlinear))
        if r.source != E.ZERO:
            src = E.binop("+", src, E.binop("*", E.Num(w), r.source))
    for p in list(lin):
        if p in algebraic:
            if abs(lin[p]) > 1e-9 * size[p]:
                return None
            del lin[p]
        elif abs(lin[p]) <= 1e-12 * size[p]:
            del lin[p]
    for p in list(der):
        if abs(der[p]) > 1e-9 * dsize[p]:
            return None
        del der[p]
    return Row("", (), lin, der, nl, src, None)


def _dependent_error(rows: list, value: float) -> RunError:
    notes = [f"relation {r.name}" + (f"  ({r.origin})" if r.origin else "") for r in rows]
    if np.isfinite(value) and value != 0:
        what = (f"contradict each other: combined, they say 0 = {value:.6g} (ideal sources "
                "that impose different values on one variable: a loop of voltage sources, a cut "
                "of current sources, a torque into a shaft that nothing holds)")
    else:
        what = ("repeat one another: combined, they say 0 = 0, so some place is left "
                "undetermined (a node or a shaft that nothing fixes)")
    return RunError("singular system: these relations " + what + ":\n  " + "\n  ".join(notes))


def singular_notes(J: np.ndarray | None, relations: list[tuple[str, str | None]], cols: list[str],
                   states: set[str]) -> list[str]:
    """Notes naming the relations that are dependent and the places they leave undetermined,
    from the smallest singular vectors of the equilibrated initialisation Jacobian ``J`` (rows:
    ``relations`` as (name, origin); columns: places, a state's column its derivative)."""
    if J is None or not J.size or J.shape[0] != J.shape[1]:
        return []
    U, _, Vt = np.linalg.svd(_equilibrated(J))
    u, v = np.abs(U[:, -1]), np.abs(Vt[-1])
    notes = [f"relation {name}" + (f"  ({origin})" if origin else "")
             for name, origin in (relations[i] for i in np.flatnonzero(u >= 0.2 * u.max()))]
    named = [cols[j] + ("'" if cols[j] in states else "") for j in np.flatnonzero(v >= 0.2 * v.max())]
    notes.append("they leave undetermined: " + ", ".join(named)
                 + " (a trailing ' is the derivative of a state)")
    return notes


SINGULAR_WHY = ("the relations below are dependent, so they do not determine every place (a shaft "
                "or a node that nothing holds, a torque or a current with nowhere to go, ideal "
                "sources in conflict)")


NEARLY_SINGULAR_WHY = (
    "the relations below are independent in exact arithmetic perhaps, but not in double "
    "precision: the smallest singular value of the equilibrated matrix is {ratio:.2g} of the "
    "largest, where rounding leaves about {floor:.1g}, so they do not determine every place to "
    "any useful accuracy (values whose scales differ by more than about 1e15 in one loop or "
    "cut: a 1 pΩ switch beside 1e18 Ω; bring the extreme values closer)")


def _numeric_singular_error(J, rows: list, cols: list[str], states: set[str]) -> RunError:
    notes = singular_notes(J, [(r.name, r.origin) for r in rows], cols, states)
    why = SINGULAR_WHY
    if J is not None and J.size and J.shape[0] == J.shape[1] and np.all(np.isfinite(J)):
        # not a rounding-level zero: ill-conditioned beyond double precision, not dependent
        sv = np.linalg.svd(_equilibrated(J), compute_uv=False)
        floor = 16 * J.shape[0] * np.finfo(float).eps
        if sv[0] > 0 and sv[-1] / sv[0] > floor:
            why = NEARLY_SINGULAR_WHY.format(ratio=sv[-1] / sv[0], floor=floor)
        elif sv[0] > 0 and sv[-1] > 0:
            why = SINGULAR_WHY + (f" (to double precision: the smallest singular value of the "
                                  f"equilibrated matrix is {sv[-1] / sv[0]:.2g} of the largest)")
    return RunError("singular system at the start: " + why
                    + (":\n  " + "\n  ".join(notes) if notes else ""))


def _select_dummies(g: _Graph, rows, times, exprs, order_of, states, init, weights, t0,
                    tables, nums=None) -> set[tuple[str, int]]:
    """Mattsson-Söderlind: level by level, a non-singular square block of the Jacobian of the
    differentiated relations with respect to their highest derivatives; its columns become
    dummy derivatives.  Candidates are taken in the order of preference described above."""
    env = {name: float(init.get(p, 0.0)) if o == 0 else 0.0 for name, (p, o) in order_of.items()}
    env[E.TIME] = t0
    highest_order: dict[str, int] = {}
    for (p, o) in g.var_key:
        highest_order[p] = max(highest_order.get(p, 0), o)
    # level 1: the relations at their highest differentiation, the highest derivatives in them
    level = sorted((k, n) for k, n in times.items() if n > 0)
    cands = sorted({(p, highest_order[p]) for (k, n) in level
                    for (p, o) in _vars_in(exprs[(k, n)], order_of)
                    if o >= 1 and o == highest_order[p]})
    dummies: set[tuple[str, int]] = set()
    while level:
        chosen = _independent_columns(level, cands, exprs, order_of, env, states, weights, tables,
                                      nums)
        if chosen is None:
            names = [rows[k].name for k, _ in level]
            raise RunError(
                "singular system: the relations " + ", ".join(names) + " tie the places "
                + ", ".join(sorted({p for p, _ in cands})) + " in a way that leaves them "
                "dependent: no choice of states satisfies them (conflicting constraints, such as "
                "two rigid couplings of different ratios between the same shafts)",
                hint="remove one of the couplings or make one of them compliant")
        dummies |= set(chosen)
        level = [(k, n - 1) for (k, n) in level if n - 1 >= 1]
        cands = sorted((p, o - 1) for (p, o) in chosen if o - 1 >= 1)
    return dummies


def _vars_in(e: E.Expr, order_of) -> list[tuple[str, int]]:
    return [order_of[s] for s in E.symbols(e) if s in order_of]


def _independent_columns(level, cands, exprs, order_of, env, states, weights, tables, nums=None):
    """As many candidates as relations in ``level`` whose Jacobian block is non-singular,
    chosen greedily in order of preference (None when the block is rank-deficient).
    ``nums``: the values of the numbers that depend on parameters (other values than those the
    trees were built with; :func:`eleves_cir.language.expr.evaluate`)."""
    # ∂(d^n R / dt^n)/∂x^(o) equals ∂R/∂x^(o-n): the Jacobian of the differentiated relation
    # in its highest derivatives; evaluated on the relation at its own order
    J = np.zeros((len(level), len(cands)))
    for i, (k, n) in enumerate(level):
        e = exprs[(k, n)]
        for j, (p, o) in enumerate(cands):
            d = E.diff(e, der_name(p, o) if o else p)
            if d != E.ZERO:
                J[i, j] = E.evaluate(d, env, tables, nums)

    def preference(j: int):
        p, o = cands[j]
        declared = p in states and o == 1
        # made dummy first: places that are not declared states, then the smaller weight
        return (declared, weights.get(p, 0.0), [-ord(ch) for ch in p])

    order = sorted(range(len(cands)), key=preference)
    basis: list[np.ndarray] = []
    chosen = []
    scale = max(float(np.max(np.abs(J))) if J.size else 0.0, 1e-300)
    for j in order:
        v = J[:, j].copy()
        for b in basis:
            v -= (b @ v) * b
        nv = float(np.linalg.norm(v))
        if nv > 1e-10 * scale:
            basis.append(v / nv)
            chosen.append(cands[j])
            if len(chosen) == len(level):
                return chosen
    return None


def _rebuild(rows, places, states, times, exprs, order_of, dummies, marking, origins,
             init) -> Reduced:
    """Write the reduced system back as rows: dummy derivatives become algebraic places,
    non-dummy derivatives stay derivatives (D entries) of the place one order below."""
    demoted = sorted(p for (p, o) in dummies if o == 1 and p in states)
    new_places = list(places)
    place_set = set(places)
    link_rows: list[Row] = []
    derived: set[str] = set()

    def place_for(p: str, o: int) -> str:
        """The place that holds (p, o): itself, a dummy, or a linked derivative place."""
        name = der_name(p, o) if o else p
        if o == 0 or (p, o) in dummies:
            if name not in place_set:
                place_set.add(name)
                new_places.append(name)
            return name
        # a true derivative used as a value (nonlinearly, or of order 2+): a place linked to
        # the derivative of the place one order below
        if name not in place_set:
            below = place_for(p, o - 1)
            place_set.add(name)
            new_places.append(name)
            link_rows.append(Row(f"link({name})", (), {name: E.ONE}, {below: E.Num(-1.0)},
                                 E.ZERO, E.ZERO, None))
            derived.add(below)
        return name

    def as_row(base, name: str, e: E.Expr) -> Row:
        known = set(order_of)
        sp = E.split_relation(e, known.__contains__)
        lin: dict[str, E.Num] = {}
        der: dict[str, E.Num] = {}
        for s, w in sp.lin.items():
            c = constant(w)
            if c == E.ZERO:
                continue
            p, o = order_of[s]
            if o == 0 or (p, o) in dummies:
                tgt = place_for(p, o)
                lin[tgt] = E.binop("+", lin.get(tgt, E.ZERO), c)  # type: ignore[assignment]
            else:
                below = place_for(p, o - 1)
                der[below] = E.binop("+", der.get(below, E.ZERO), c)  # type: ignore[assignment]
                if o >= 2 or below not in states:
                    derived.add(below)
        ren = {}
        for s in sorted(E.symbols(sp.nonlinear) & known):
            p, o = order_of[s]
            tgt = place_for(p, o)
            if tgt != s:
                ren[s] = tgt
        nonlinear = E.rename(sp.nonlinear, ren) if ren else sp.nonlinear
        return Row(name, base.modes, lin, der, nonlinear, sp.source, base.origin)

    out = []
    constraints = []
    for k, row in enumerate(rows):
        if k in times:
            constraints.append(len(out))
            out.append(as_row(row, row.name, exprs[(k, 0)]))
            for o in range(1, times[k] + 1):
                out.append(as_row(row, der_name(row.name, o), exprs[(k, o)]))
        elif any((p, 1) in dummies for p in row.der):
            out.append(as_row(row, row.name, residual_expr(row)))
        else:
            out.append(row)
    out.extend(link_rows)
    new_states = {p for r in out for p in r.der}
    dummy_places = sorted(der_name(p, o) for (p, o) in dummies)
    report = IndexReduction(
        differentiated=tuple(sorted((rows[k].name, n) for k, n in times.items() if n > 0)),
        demoted=tuple(demoted), derived=tuple(sorted(derived - states)),
        dummies=tuple(dummy_places), states=tuple(p for p in new_places if p in new_states),
        marking=marking, origins=origins)
    guess = {p: float(init.get(p, 0.0)) for p in new_places}
    return Reduced(out, new_places, new_states, report, tuple(constraints), guess)


def _singular_error(rows, row_ids: list[int], places: list[str]) -> RunError:
    notes = []
    for k in sorted(set(row_ids)):
        r = rows[k]
        notes.append(f"relation {r.name}" + (f"  ({r.origin})" if r.origin else ""))
    msg = ("structurally singular: no differentiation of these relations determines "
           + (", ".join(places) if places else "any place")
           + " (a loop of ideal sources, two sources imposing one variable, or a place that "
           "nothing determines)")
    return RunError(msg + ":\n  " + "\n  ".join(notes))


# ---------------------------------------------------------------------------------------------
# initial values of tied states

def consistent_start(red: Reduced, init: dict[str, float], weights: dict,
                     declared: set[str], t0: float = 0.0, tables: dict | None = None,
                     origin_of: dict[str, str] | None = None,
                     binding: P.Binding | None = None) -> tuple[dict[str, float], list[str]]:
    """The initial values projected onto the constraints that tie states (module docstring):
    minimise Σ w·(x - x0)² subject to the constraint relations at t0, by Newton on the
    Lagrange (KKT) system.  Places of the constraints that are not declared states weigh
    nothing (the constraints set them).  Returns the new values and the warnings.
    ``binding``: other values of the parameters than those the rows were built with."""
    nums = binding.num if binding is not None else None
    weights = {p: (binding.coef(w) if binding is not None else coef_value(w)) for p, w in weights.items()}
    cons = [red.rows[i] for i in red.constraints]
    if not cons:
        return {}, []
    exprs = [residual_expr(r) for r in cons]
    not_vars = {E.TIME} | set(tables or ())
    names = sorted(set().union(*(E.symbols(e) for e in exprs)) - not_vars)
    # weights relative to the largest (the KKT matrix then has entries of order one); places
    # that are not declared states weigh nothing: the constraints set them (least squares
    # keeps their guesses in the directions nothing sets)
    wmax = max([weights.get(p, 0.0) for p in names if p in declared] + [0.0]) or 1.0
    w = np.array([weights.get(p, 0.0) / wmax if p in declared else 0.0 for p in names])
    x0 = np.array([float(init.get(p, 0.0)) for p in names])
    x = x0.copy()
    jac = [[E.diff(e, p) for p in names] for e in exprs]
    for _ in range(20):
        env = dict(zip(names, x))
        env[E.TIME] = t0
        r = np.array([E.evaluate(e, env, tables, nums) for e in exprs])
        J = np.array([[E.evaluate(d, env, tables, nums) if d != E.ZERO else 0.0 for d in row]
                      for row in jac])
        n, m = len(names), len(exprs)
        K = np.zeros((n + m, n + m))
        K[:n, :n] = np.diag(w)
        K[:n, n:] = J.T
        K[n:, :n] = J
        rhs = np.concatenate([-w * (x - x0), -r])
        sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        dx = sol[:n]
        x = x + dx
        if np.max(np.abs(dx) / (1e-12 + np.abs(x))) < 1e-13 and np.max(np.abs(r)) < 1e-12 * (
                1 + np.max(np.abs(x))):
            break
    out = {p: float(v) for p, v in zip(names, x)}
    warnings = []
    moved = [(p, float(a), float(b)) for p, a, b in zip(names, x0, x)
             if p in declared and abs(b - a) > 1e-9 * max(1.0, abs(a), abs(b))]
    if moved:
        origin_of = origin_of or {}
        tied = ", ".join(f"{p} = {a:.6g}" + (f" ({origin_of[p]})" if origin_of.get(p) else "")
                         for p, a, _ in moved)
        now = ", ".join(f"{p} = {b:.6g}" for p, _, b in moved)
        warnings.append(
            f"initial values that the relations tying these states do not allow: {tied}; the "
            f"run starts from {now} instead: the declared values projected onto those relations, "
            "weighted by the derivative weights (tied capacitors share their charge, inductors "
            "their flux, inertias their momentum)")
    return out, warnings
