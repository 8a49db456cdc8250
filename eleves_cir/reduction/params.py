"""Run-time parameters: what a build decided on the values of the net's parameters, and the
values of its numbers for other values.

The solver builds a net with its parameters as numbers (every reduction and every folding of
constants works on numbers), but each number that a parameter reaches carries its ``tree``
(:class:`eleves_cir.language.expr.Num`): the folding operations that made it, in their order.
The generated code reads such numbers from a run-time vector, and G, D and the initial values
are kept as those numbers, so one build serves other values of the parameters: each number is
computed again from its tree (:func:`eleves_cir.language.expr.tree_value`, the same float
operations, so the nominal values give the same numbers to the bit).

What the build decided on a value is recorded here (a :class:`Decisions`, active while the
build runs), and checked for the new values before a build is reused (:meth:`Decisions.broken`):

- every comparison of such a number with another (``Num.__eq__``): a coefficient found zero
  and dropped (a rotor inertia ``Jm = 0`` removes a derivative), a factor of one or minus one
  folded away, a branch of ``if()`` chosen, and also the comparisons that did not hold (a
  coefficient kept because it was not zero: for a value that makes it zero a fresh build would
  drop it);
- choices by magnitude, replayed for the new values (:meth:`Decisions.choice`): the place
  solved for by an elimination (the largest coefficient), the dummy derivatives of the index
  reduction (chosen on the Jacobian at the start and on the derivative weights);
- numbers computed from values outside any tree (:meth:`Decisions.fixed`): the combination of
  relations that a hidden constraint sums (a null space of the initialisation's Jacobian), for
  which any other value of the parameters involved needs a new build.

A parameter is *structural* when some decision held only at its value (a zero, a one, two equal
values) or was made from its value outside any tree: any other value needs a new build.  It is
*conditional* when its decisions hold over a range (a non-zero coefficient, the order of two
magnitudes): a new build only for a value that crosses a limit.  Otherwise it is free.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass

from ..language import expr as E


def _key(t: E.Expr) -> tuple:
    """A literal by its bits, a tree by its identity (the decisions keep the trees alive)."""
    if type(t) is E.Num and t.tree is None:
        return ("n", struct.pack("<d", float(t.value)))
    return ("t", id(t))


@dataclass(frozen=True)
class Broken:
    """A decision the new values break: where it was made, what it was, the parameters involved
    with their nominal and new values."""

    stage: str
    what: str
    params: tuple[tuple[str, float, float], ...]

    def message(self) -> str:
        vals = ", ".join(f"{p} = {new:.9g} (built for {old:.9g})" for p, old, new in self.params)
        return f"{self.stage}: {self.what}" + (f"; {vals}" if vals else "")


@dataclass(frozen=True)
class _Choice:
    stage: str
    what: str
    params: frozenset[str]
    check: Callable[[Binding], bool]
    structural: bool = False


class Binding:
    """Values of the parameters, and the values of the build's numbers for them (memoised by
    tree)."""

    def __init__(self, values: Mapping[str, float]):
        self.values = dict(values)
        self._memo: dict[int, tuple[E.Expr, float]] = {}  # tree_value's (it keeps the trees)
        # the places' initial values before any projection, for the choices replayed on them
        self.start: dict[str, float] = {}

    def value(self, tree: E.Expr) -> float:
        """The value of a number's tree (ExprError when it cannot be computed)."""
        return E.tree_value(tree, self.values, self._memo)

    def num(self, n: E.Num) -> float:
        """The value of a number: a literal's own, or its tree's."""
        return n.value if n.tree is None else self.value(n.tree)

    def coef(self, w) -> float:
        """A coefficient's value (a number, or a float of a row made by hand)."""
        return self.num(w) if isinstance(w, E.Num) else float(w)


class Decisions:
    """The decisions a build makes on the parameters' values (see the module's docstring);
    ``nominal``: the values it is built for."""

    def __init__(self, nominal: Mapping[str, float]):
        self.nominal = dict(nominal)
        self._equal: dict[tuple, tuple[E.Expr, E.Expr, bool, str]] = {}
        self._choices: list[_Choice] = []
        self.stage = "the build"
        # the parameters the places' initial values read (the choices made at the start
        # depend on them too)
        self.start_params: frozenset[str] = frozenset()

    # recording ----------------------------------------------------------------------------
    @contextmanager
    def active(self) -> Iterator[Decisions]:
        """Record the comparisons made on parameter-dependent numbers in this block."""
        E._RECORDER.append(self)
        try:
            yield self
        finally:
            E._RECORDER.pop()

    @contextmanager
    def during(self, stage: str) -> Iterator[None]:
        """Name the stage of the build that the decisions of this block belong to."""
        before, self.stage = self.stage, stage
        try:
            yield
        finally:
            self.stage = before

    def compared(self, a: E.Num, b: E.Num, same: bool) -> None:
        """``a == b`` was ``same`` (Num.__eq__ calls this when either depends on parameters)."""
        ta, tb = E._leaf(a), E._leaf(b)
        key = (_key(ta), _key(tb))
        if key not in self._equal:
            self._equal[key] = (ta, tb, same, self.stage)

    def choice(self, what: str, params: frozenset[str], check: Callable[[Binding], bool],
               structural: bool = False) -> None:
        """A choice made on values: ``check(binding)`` tells whether the new values make the
        same choice (it is replayed); ``structural``: listed among the structural parameters
        (any value may change it) rather than the conditional ones."""
        self._choices.append(_Choice(self.stage, what, frozenset(params), check, structural))

    def fixed(self, what: str, params: frozenset[str]) -> None:
        """Numbers computed from the values of ``params`` outside any tree: any other value of
        one of them needs a new build."""
        nominal = {p: self.nominal.get(p) for p in params}

        def same(b: Binding) -> bool:
            return all(_bits(b.values.get(p)) == _bits(v) for p, v in nominal.items())
        self._choices.append(_Choice(self.stage, what, frozenset(params), same, True))

    # what was recorded ----------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._equal) + len(self._choices)

    def parameters(self) -> tuple[frozenset[str], frozenset[str]]:
        """(structural, conditional) parameters, by the names the trees read (see the module's
        docstring); :func:`closure` adds the parameters these are computed from.

        An equality that held is structural unless it holds for any values: ``Mv*0 == 0``,
        a coefficient divided by itself, which the folding of a relation makes; told apart by
        evaluating it at two points far from the build's values (every parameter moved by
        tens of percent and an offset).  This is the account given to the user; the check of
        a bind evaluates every decision, identities included."""
        return self._account()[:2]

    def reasons(self) -> dict[str, str]:
        """Per structural parameter, one decision that holds only at its value (for the user)."""
        return self._account()[2]

    def _account(self) -> tuple[frozenset[str], frozenset[str], dict[str, str]]:
        if getattr(self, "_memo_account", None) is not None:
            return self._memo_account  # type: ignore[has-type]
        structural: set[str] = set()
        conditional: set[str] = set()
        why: dict[str, str] = {}
        nominal = sorted(self.nominal.items())

        def moved(only: str | None, seed: int) -> Binding:
            vals = dict(self.nominal)
            for (p, v), (u, w) in zip(nominal, _noise(seed)):
                if only is None or p == only:
                    vals[p] = v * (1 + 0.37 * u) + 0.29 * w
            return Binding(vals)

        everywhere = [moved(None, k) for k in (1, 2)]
        alone: dict[str, list[Binding]] = {}
        for ta, tb, same, stage in self._equal.values():
            names = E.symbols(ta) | E.symbols(tb)
            if not same:
                conditional.update(names)
                continue
            if all(_holds(ta, tb, b) for b in everywhere):
                continue  # an identity
            for p in sorted(names):
                if p not in alone:
                    alone[p] = [moved(p, k) for k in (3, 4)]
                if not all(_holds(ta, tb, b) for b in alone[p]):
                    structural.add(p)
                    why.setdefault(p, f"{stage}: {_text(ta)} == {_text(tb)}")
                else:
                    conditional.add(p)
        for c in self._choices:
            if c.structural:
                structural.update(c.params)
                for p in c.params:
                    why.setdefault(p, f"{c.stage}: {c.what}")
            else:
                conditional.update(c.params)
        self._memo_account = (frozenset(structural), frozenset(conditional - structural), why)
        return self._memo_account

    def broken(self, binding: Binding) -> Broken | None:
        """The first decision that the values of ``binding`` break, or None when the build
        serves them as it is."""
        for ta, tb, same, stage in self._equal.values():
            try:
                va, vb = _value(ta, binding), _value(tb, binding)
            except E.ExprError as exc:
                return self._broken(stage, f"{E.to_text(ta)} cannot be computed ({exc})",
                                    E.symbols(ta) | E.symbols(tb), binding)
            if (va == vb) != same:
                rel = "==" if same else "!="
                what = (f"the build relies on {_text(ta)} {rel} {_text(tb)} (a term "
                        + ("folded away" if same else "kept") + f"), which the new values make "
                        f"{va:.9g} {'!=' if same else '=='} {vb:.9g}")
                return self._broken(stage, what, E.symbols(ta) | E.symbols(tb), binding)
        for c in self._choices:
            try:
                ok = c.check(binding)
            except (E.ExprError, ArithmeticError, ValueError):
                ok = False
            if not ok:
                return self._broken(c.stage, c.what, c.params, binding)
        return None

    def _broken(self, stage: str, what: str, names, binding: Binding) -> Broken:
        changed = tuple((p, self.nominal[p], binding.values[p]) for p in sorted(names)
                        if p in self.nominal and p in binding.values
                        and _bits(self.nominal[p]) != _bits(binding.values[p]))
        return Broken(stage, what, changed)


def _noise(seed: int) -> Iterator[tuple[float, float]]:
    """Pairs of numbers in [-1, 1), the same for a seed (a linear congruential sequence: the
    account does not depend on the process's random state)."""
    x = seed * 2654435761 % 2**32
    while True:
        x = (1103515245 * x + 12345) % 2**31
        u = x / 2**30 - 1
        x = (1103515245 * x + 12345) % 2**31
        yield u, x / 2**30 - 1


def _holds(ta: E.Expr, tb: E.Expr, b: Binding) -> bool:
    try:
        return _value(ta, b) == _value(tb, b)
    except E.ExprError:
        return False


def _value(t: E.Expr, binding: Binding) -> float:
    return t.value if type(t) is E.Num and t.tree is None else binding.value(t)  # type: ignore[attr-defined]


def _text(t: E.Expr) -> str:
    return E.to_text(t) if type(t) is not E.Num else E.format_number(t.value)  # type: ignore[attr-defined]


def _bits(v: float | None) -> bytes | None:
    return None if v is None else struct.pack("<d", float(v))


def current() -> Decisions | None:
    """The decisions being recorded (None outside a build)."""
    return E._RECORDER[-1] if E._RECORDER else None


def tree_params(values) -> frozenset[str]:
    """The parameters that the numbers among ``values`` (numbers, floats, expressions) read."""
    out: set[str] = set()
    for v in values:
        if isinstance(v, E.Num):
            if v.tree is not None:
                out |= E.symbols(v.tree)
        elif isinstance(v, E.Expr):
            for n in E.walk(v, once=True):
                if isinstance(n, E.Num) and n.tree is not None:
                    out |= E.symbols(n.tree)
    return frozenset(out)


def closure(names: frozenset[str], exprs: Mapping[str, E.Expr]) -> frozenset[str]:
    """``names`` and every parameter their expressions read, transitively (``Fz = Mv*9.81/4``:
    a decision on Fz is one on Mv)."""
    out = set(names)
    todo = list(names)
    while todo:
        p = todo.pop()
        for q in E.symbols(exprs[p]) if p in exprs else ():
            if q in exprs and q not in out:
                out.add(q)
                todo.append(q)
    return frozenset(out)
