"""Structural reduction before stepping: alias elimination of junction equalities and other
trivial relations.

With the parameters in, a relation that holds in every marking, has no derivative and no
nonlinear part, and involves one or two places linearly (``a = b``, ``a = -b``, ``i1 + i2 = 0``,
``gnd.v = 0``, ``v = V0 + ramp(t)``), gives one place as an affine function of the other place
and time. That place is eliminated: the solver never sees it. It is computed back from the kept
places wherever it is needed: outputs, guards, and a full-state dump. Junction laws from flow
lines are mostly of this kind, so the system that Newton solves shrinks a lot. States are never
eliminated, since their history carries the integration.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from ..language import expr as E
from . import params as P


@dataclass
class Row:
    """One relation with numbers in: Σ lin·p + Σ der·p' + nonlinear = source (paper G·I = H·S).

    The coefficients are numbers (:class:`~eleves_cir.language.expr.Num`, with the tree of the
    parameters they come from) or plain floats (rows made by hand)."""

    name: str
    modes: tuple[str, ...]
    lin: dict[str, E.Num | float]
    der: dict[str, E.Num | float]
    nonlinear: E.Expr
    source: E.Expr
    origin: str | None = None


def coef(w: E.Num | float) -> E.Num:
    """A coefficient as a number."""
    return w if isinstance(w, E.Num) else E.Num(float(w))


def value(w: E.Num | float) -> float:
    """A coefficient's value (for the parameters' values the build is made for)."""
    return w.value if isinstance(w, E.Num) else float(w)


def constant(w: E.Expr) -> E.Num:
    """A constant coefficient of a split relation as a number.  One that folding did not make a
    number is evaluated (an error names what it reads); if parameters reach it, its value is
    fixed for the build (a new value of those parameters needs a new build)."""
    if isinstance(w, E.Num):
        return w
    v = E.Num(E.evaluate(w, {}))
    rec = P.current()
    if rec is not None and P.tree_params([w]):
        rec.fixed(f"the coefficient {E.to_text(w)} is evaluated once", P.tree_params([w]))
    return v


@dataclass(frozen=True)
class Reduction:
    rows: list[Row]
    kept: list[str]
    eliminated: dict[str, E.Expr]  # place -> expression of kept places and time
    removed_rows: list[str]


def _residual(row: Row) -> E.Expr:
    e: E.Expr = E.ZERO
    for p, w in sorted(row.lin.items()):
        e = E.binop("+", e, E.binop("*", coef(w), E.Sym(p)))
    for p, w in sorted(row.der.items()):
        e = E.binop("+", e, E.binop("*", coef(w), E.Call("der", (E.Sym(p),))))
    e = E.binop("+", e, row.nonlinear)
    return E.binop("-", e, row.source)


def _numeric(split: E.Split) -> tuple[dict[str, E.Num], dict[str, E.Num]]:
    lin = {p: constant(w) for p, w in split.lin.items()}
    der = {p: constant(w) for p, w in split.der.items()}
    return ({p: w for p, w in lin.items() if w != E.ZERO},
            {p: w for p, w in der.items() if w != E.ZERO})


def _solve_for(candidates: list[str], lin: dict[str, E.Num | float], rest: E.Expr,
               prefer: frozenset[str] = frozenset()) -> tuple[str, E.Expr]:
    """The place to eliminate from a relation ``Σ lin·p = rest`` (one of ``prefer`` if any, then
    the candidate of largest coefficient: the better-conditioned solve; ties by name) and its
    definition ``(rest - Σ others) / coefficient``, the other terms taken in lin's order."""
    target = max(candidates, key=lambda p: (p in prefer, abs(value(lin[p])), p))
    rec = P.current()
    if rec is not None and len(candidates) > 1:
        nums = {p: coef(lin[p]) for p in candidates}
        names = P.tree_params(nums.values())
        if names:
            def same(b: P.Binding, nums=nums, target=target) -> bool:
                return max(nums, key=lambda p: (p in prefer, abs(b.num(nums[p])), p)) == target
            rec.choice(f"'{target}' is solved for, of the largest coefficient among "
                       + ", ".join(f"'{p}'" for p in candidates), names, same)
    for p, w in lin.items():
        if p != target:
            rest = E.binop("-", rest, E.binop("*", coef(w), E.Sym(p)))
    return target, E.binop("/", rest, coef(lin[target]))


def eliminate_aliases(rows: list[Row], places: list[str], states: set[str],
                      prefer: frozenset[str] = frozenset()) -> Reduction:
    """Eliminate places fixed by trivial relations; return the reduced rows.

    Eliminated places are reconstructed wherever they are read (outputs, guards), so no place
    needs to be kept for their sake.  ``prefer``: places eliminated rather than their alias
    (declared states whose derivative weight is zero, such as a machine's rotor speed with
    Jm = 0: the shaft's own place stays, so the net is the one it was without that state).
    """
    sub: dict[str, E.Expr] = {}
    removed: set[int] = set()
    for k, row in enumerate(rows):
        if row.modes or row.der or row.nonlinear != E.ZERO or not 1 <= len(row.lin) <= 2:
            continue
        # express the row through what is already eliminated
        expr = _residual(row)
        if any(p in sub for p in row.lin):
            expr = E.substitute(expr, lambda s: sub.get(s.name))
        sp = E.split_relation(expr, lambda n: n in places)
        if sp.der or sp.nonlinear != E.ZERO:
            continue
        lin, _ = _numeric(sp)
        candidates = [p for p in sorted(lin) if p not in states and p not in sub]
        if not candidates or len(lin) > 2:
            continue
        target, sub[target] = _solve_for(candidates, lin, sp.source, prefer)
        removed.add(k)
    # resolve chains once: every eliminated place in terms of kept places only
    final: dict[str, E.Expr] = {}
    for p in sub:
        final[p] = _resolve(p, sub, final)
    kept = [p for p in places if p not in final]
    out_rows = _substituted(rows, removed, final, set(kept))
    return Reduction(out_rows, kept, final, [rows[k].name for k in sorted(removed)])


def _substituted(rows: list[Row], removed: set[int], final: dict[str, E.Expr],
                 kept: set[str]) -> list[Row]:
    """The rows that remain, with the eliminated places replaced by their expressions."""
    out_rows = []
    for k, row in enumerate(rows):
        if k in removed:
            continue
        if not (set(row.lin) | set(row.der) | E.symbols(row.nonlinear)) & final.keys():
            out_rows.append(row)
            continue
        expr = E.substitute(_residual(row), lambda s: final.get(s.name))
        sp = E.split_relation(expr, kept.__contains__)
        lin, der = _numeric(sp)
        out_rows.append(Row(row.name, row.modes, lin, der, sp.nonlinear, sp.source, row.origin))
    return out_rows


def _resolve(name: str, sub: dict[str, E.Expr], memo: dict[str, E.Expr] | None = None) -> E.Expr | None:
    """The expression of ``name`` in kept places (iterative: long chains do not recurse)."""
    if name not in sub:
        return None
    memo = {} if memo is None else memo
    if name in memo:
        return memo[name]
    # depth-first over the chain, resolving the deepest first
    stack = [name]
    while stack:
        top = stack[-1]
        pending = [s for s in E.symbols(sub[top]) if s in sub and s not in memo]
        if pending:
            stack.extend(pending)
            continue
        memo[top] = E.substitute(sub[top], lambda s: memo.get(s.name))
        stack.pop()
    return memo[name]


GROWN_SIZE = 8  # a definition may grow to this many times max_size by later substitutions
# Threshold pivoting, as sparse LU codes do (MA48's u): a place is computed from a relation only
# if its coefficient there is at least this fraction of the largest coefficient on a place of
# the same unit (coefficients of one unit compare; a volt's and an ampere's do not).  Below it,
# the definition amplifies the others' rounding: on a random switched net (1.75e-7 Ω beside
# 3.06 Ω, tests/validation/test_ill_conditioned.py seed 114) a node voltage came out as the
# difference of 1.4e7-volt terms, 6.8e7 tolerances wrong.  The place stays for the solver's
# pivoted, equilibrated LU.  No elimination of the library's nets is below 0.01 (the paper EV
# steps to the bit as before).
PIVOT_THRESHOLD = 0.01


def _record_threshold(target: str, same_unit: dict[str, E.Num], small: bool) -> None:
    """The pivot threshold decided on values: replayed for other values of the parameters."""
    rec = P.current()
    names = P.tree_params(same_unit.values()) if rec is not None else frozenset()
    if not names:
        return

    def same(b: P.Binding) -> bool:
        largest = max(abs(b.num(w)) for w in same_unit.values())
        return (abs(b.num(same_unit[target])) < PIVOT_THRESHOLD * largest) == small
    rec.choice(f"'{target}' is {'not ' if small else ''}computed from its relation, its "
               f"coefficient {'below' if small else 'at least'} {PIVOT_THRESHOLD} of the largest of "
               "its unit (the pivot threshold)", names, same)  # type: ignore[union-attr]


def _size(e: E.Expr) -> int:
    return sum(1 for _ in E.walk(e))


def eliminate_explicit(red: Reduction, states: set[str], max_size: int = 60,
                       max_uses: int = 6, units: Mapping[str, str | None] | None = None) -> Reduction:
    """Second pass: eliminate places that a relation defines explicitly (``v = f(others)``).

    A relation that holds in every marking, has no derivative, and has a place v that enters
    only linearly with a constant coefficient defines v explicitly. When v is not a state, its
    definition is small (at most ``max_size`` nodes), and few other relations use it (at most
    ``max_uses``), v is computed from the others wherever it is needed, and the relation leaves
    the Newton system. This is a limited form of block-triangular ordering: the places computed
    in order never reach the linear solver, and the expression growth stays bounded.

    What it buys: Newton iterates on fewer places, and above all not on those that only follow
    the states through a fast nonlinear map. The phase currents of an inverter fed by a dq
    machine turn with the electrical angle (17° a step at 1 ms on UDDS); solved for, they spoil
    the first guess and the chord Jacobian every step (3 Newton iterations and 0.8 refreshes a
    step), computed from the dq states they cost nothing (1 iteration a step). The bounds
    (definitions of at most 60 nodes, used at most 6 times) keep the expressions small for the
    plain-Python reference: with 400 and 10 the generated Jacobian of a builder net grew to
    40,000 table lookups an evaluation.  ``units`` (place -> unit) enables the pivot threshold
    (:data:`PIVOT_THRESHOLD`) between coefficients of one unit.
    """
    rows, kept = red.rows, red.kept
    uses: dict[str, int] = {}
    for row in rows:
        for p in set(row.lin) | set(row.der) | E.symbols(row.nonlinear):
            uses[p] = uses.get(p, 0) + 1
    kept_set = set(kept)
    sub: dict[str, E.Expr] = {}  # eliminated place -> its definition, in kept places only
    users: dict[str, set[str]] = {}  # place -> the eliminated places whose definitions use it
    removed: set[int] = set()
    for k, row in enumerate(rows):
        if row.modes or row.der:
            continue
        expr = _residual(row)
        if any(p in sub for p in set(row.lin) | E.symbols(row.nonlinear)):
            expr = E.substitute(expr, lambda s: sub.get(s.name))
            sp = E.split_relation(expr, kept_set.__contains__)
            if sp.der:
                continue
            lin, _ = _numeric(sp)
            nonlinear, source = sp.nonlinear, sp.source
        else:
            lin, nonlinear, source = row.lin, row.nonlinear, row.source
        nl_syms = E.symbols(nonlinear)
        candidates = [p for p in sorted(lin) if p not in states and p not in nl_syms and p not in sub
                      and uses.get(p, 0) - 1 <= max_uses]
        if not candidates:
            continue
        target, definition = _solve_for(candidates, lin, E.binop("-", source, nonlinear))
        if _size(definition) > max_size:
            continue
        if units is not None:
            unit = units.get(target)
            same_unit = {q: coef(w) for q, w in lin.items() if units.get(q) == unit}
            largest = max(abs(w.value) for w in same_unit.values())
            small = abs(value(lin[target])) < PIVOT_THRESHOLD * largest
            _record_threshold(target, same_unit, small)
            if small:
                continue
        # the definitions made so far that use target take its definition, and must stay within
        # a bound too (GROWN_SIZE times the first): else a chain of definitions grows with the
        # chain of components (a battery string of 2,000 cells took 14 GB and 100 s)
        grown: dict[str, E.Expr] = {}
        for u in sorted(users.get(target, ())):
            g = E.substitute(sub[u], lambda s, t=target, d=definition: d if s.name == t else None)
            if _size(g) > GROWN_SIZE * max_size:
                break
            grown[u] = g
        else:
            sub.update(grown)
            sub[target] = definition
            users.pop(target, None)
            for u, e in list(grown.items()) + [(target, definition)]:
                for q in E.symbols(e):
                    users.setdefault(q, set()).add(u)
            removed.add(k)
    if not sub:
        return red
    final = sub  # every definition is in kept places only
    new_kept = [p for p in kept if p not in final]
    out_rows = _substituted(rows, removed, final, set(new_kept))
    eliminated = {p: E.substitute(e, lambda s: final.get(s.name)) for p, e in red.eliminated.items()}
    eliminated.update(final)
    return Reduction(out_rows, new_kept, eliminated,
                     red.removed_rows + [rows[k].name for k in sorted(removed)])


def eliminate_terminal(red: Reduction, states: set[str]) -> Reduction:
    """Third pass: eliminate the places that only their own relation reads, whatever the size of
    their definition (``v = f(others)`` with v in no other relation).

    Nothing that Newton solves depends on such a place: it is an output of the net, such as the
    current of an ideal source that four inverters share. Solved for, it costs an unknown and
    the evaluation of its whole relation at every Newton iteration; eliminated, it is computed
    from the kept places where it is read (outputs, guards, the full state), and only at the
    recorded samples. Removing one relation may leave another place terminal: the pass repeats
    until none is left (a worklist, linear in the number of relations).
    """
    rows = list(red.rows)
    readers: dict[str, set[int]] = {}
    for k, row in enumerate(rows):
        for p in set(row.lin) | set(row.der) | E.symbols(row.nonlinear):
            readers.setdefault(p, set()).add(k)
    kept = set(red.kept)
    sub: dict[str, E.Expr] = {}
    removed: set[int] = set()
    work = sorted(k for k, row in enumerate(rows) if not row.modes and not row.der)
    while work:
        k = work.pop()
        if k in removed:
            continue
        row = rows[k]
        nl_syms = E.symbols(row.nonlinear)
        candidates = [p for p in sorted(row.lin) if p in kept and p not in states
                      and p not in nl_syms and readers.get(p) == {k}]
        if not candidates:
            continue
        target, sub[target] = _solve_for(candidates, dict(sorted(row.lin.items())),
                                         E.binop("-", row.source, row.nonlinear))
        removed.add(k)
        kept.discard(target)
        for p in set(row.lin) | nl_syms:
            rd = readers.get(p)
            if rd is not None:
                rd.discard(k)
                if len(rd) == 1:
                    (j,) = rd
                    if not rows[j].modes and not rows[j].der:
                        work.append(j)
    if not sub:
        return red
    # a terminal place may be defined through another one removed later: resolve the chains
    final: dict[str, E.Expr] = {}
    for p in sub:
        final[p] = _resolve(p, sub, final)
    eliminated = {p: E.substitute(e, lambda s: final.get(s.name)) for p, e in red.eliminated.items()}
    eliminated.update(final)
    return Reduction([row for k, row in enumerate(rows) if k not in removed],
                     [p for p in red.kept if p in kept], eliminated,
                     red.removed_rows + [rows[k].name for k in sorted(removed)])
