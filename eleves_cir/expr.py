"""Expression trees: the one representation of every formula from the ``.cir`` to the solver.

Expressions are parsed into these frozen trees (never ``eval``-ed as text).  This module folds
constants, differentiates symbolically (so the solver gets exact Jacobians), splits a relation into
its linear, derivative, nonlinear and source parts (G, D, f and H·S of the paper's G·I = H·S), and
prints trees in one canonical text form that the ``.net`` reader parses back to the same tree.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

from .errors import Span


@dataclass(frozen=True)
class Expr:
    """Base of the expression nodes; ``span`` is informative and ignored by equality."""


@dataclass(frozen=True)
class Num(Expr):
    value: float
    unit: str | None = field(default=None, compare=False)  # a unit word written after a literal
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Sym(Expr):
    name: str
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Neg(Expr):
    a: Expr
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Bin(Expr):
    op: str  # + - * / ^ < <= > >= == !=
    a: Expr
    b: Expr
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Call(Expr):
    fn: str
    args: tuple[Expr, ...]
    span: Span | None = field(default=None, compare=False, repr=False)


TIME = "time"
CONSTANTS = {"pi": math.pi, "e_": math.e}
COMPARISONS = ("<", "<=", ">", ">=", "==", "!=")

# name -> (minimum args, maximum args)
FUNCTIONS: dict[str, tuple[int, int]] = {
    "sin": (1, 1), "cos": (1, 1), "tan": (1, 1), "atan": (1, 1), "atan2": (2, 2),
    "asin": (1, 1), "acos": (1, 1), "sinh": (1, 1), "cosh": (1, 1),
    "exp": (1, 1), "log": (1, 1), "log10": (1, 1), "sqrt": (1, 1), "abs": (1, 1), "tanh": (1, 1),
    "sign": (1, 1), "min": (2, 2), "max": (2, 2), "clamp": (3, 3), "limit": (3, 3),
    "if": (3, 3), "der": (1, 1), "and": (2, 2), "or": (2, 2), "not": (1, 1),
    "floor": (1, 1), "mod": (2, 2), "step": (1, 1),
    "lookup": (2, 2), "lookup_slope": (2, 2),
}
# functions whose first argument names a table rather than a value
TABLE_FUNCTIONS = ("lookup", "lookup_slope")


def _sign(x: float) -> float:
    return (x > 0) - (x < 0)


# Pure-number implementations, used by constant folding and the reference evaluator.
NUMERIC: dict[str, Callable[..., float]] = {
    "sin": math.sin, "cos": math.cos, "tan": math.tan, "atan": math.atan, "atan2": math.atan2,
    "asin": math.asin, "acos": math.acos, "sinh": math.sinh, "cosh": math.cosh,
    "exp": math.exp, "log": math.log, "log10": math.log10, "sqrt": math.sqrt, "abs": abs,
    "tanh": math.tanh, "sign": _sign, "min": min, "max": max,
    "clamp": lambda x, lo, hi: min(max(x, lo), hi), "limit": lambda x, lo, hi: min(max(x, lo), hi),
    "and": lambda a, b: float(bool(a) and bool(b)), "or": lambda a, b: float(bool(a) or bool(b)),
    "not": lambda a: float(not a), "floor": math.floor, "mod": math.fmod,
    "step": lambda x: 1.0 if x >= 0 else 0.0,
}
BINARY: dict[str, Callable[[float, float], float]] = {
    "+": lambda a, b: a + b, "-": lambda a, b: a - b, "*": lambda a, b: a * b,
    "/": lambda a, b: a / b, "^": lambda a, b: a ** b,
    "<": lambda a, b: float(a < b), "<=": lambda a, b: float(a <= b),
    ">": lambda a, b: float(a > b), ">=": lambda a, b: float(a >= b),
    "==": lambda a, b: float(a == b), "!=": lambda a, b: float(a != b),
}

ZERO = Num(0.0)
ONE = Num(1.0)


class ExprError(ValueError):
    """A formula that cannot be evaluated or differentiated (division by zero, NaN, ...)."""

    def __init__(self, message: str, span: Span | None = None):
        super().__init__(message)
        self.span = span


# ---------------------------------------------------------------------------------------------
# traversal

def walk(e: Expr, once: bool = False) -> Iterable[Expr]:
    """All nodes of ``e``, iteratively (deep trees must not hit the recursion limit).

    ``once``: a sub-tree shared by several parents (substitution shares them: an eliminated
    place's definition in each of its users) is visited once, by identity."""
    stack = [e]
    seen: set[int] = set()
    while stack:
        n = stack.pop()
        if once and isinstance(n, (Neg, Bin, Call)):
            if id(n) in seen:
                continue
            seen.add(id(n))
        yield n
        if isinstance(n, Neg):
            stack.append(n.a)
        elif isinstance(n, Bin):
            stack.append(n.b)
            stack.append(n.a)
        elif isinstance(n, Call):
            stack.extend(reversed(n.args))


def symbols(e: Expr) -> set[str]:
    """Names used by ``e`` (table names given to ``lookup`` included); shared sub-trees are
    visited once."""
    return {n.name for n in walk(e, once=True) if isinstance(n, Sym)}


def der_targets(e: Expr) -> set[str]:
    """Names appearing directly inside ``der()``."""
    out: set[str] = set()
    for n in walk(e):
        if isinstance(n, Call) and n.fn == "der":
            out |= symbols(n.args[0])
    return out


def substitute(e: Expr, f: Callable[[Sym], Expr | None]) -> Expr:
    """Replace every symbol ``s`` for which ``f(s)`` is not None, then fold constants."""
    return _map(e, f)


def _map(e: Expr, f: Callable[[Sym], Expr | None]) -> Expr:
    """Rebuild ``e`` bottom-up with ``f`` applied to its symbols (iterative: deep trees are fine).

    A sub-tree shared by several parents is rebuilt once and its result shared (memo by
    identity; the nodes live as long as ``e``): the work is the size of the DAG, not of the
    tree it stands for."""
    out: list[Expr] = []
    memo: dict[int, Expr] = {}
    stack: list[tuple[Expr, bool]] = [(e, False)]
    while stack:
        n, done = stack.pop()
        if not done and id(n) in memo:
            out.append(memo[id(n)])
            continue
        if isinstance(n, Sym):
            r = f(n)
            out.append(n if r is None else r)
            continue
        if isinstance(n, Num):
            out.append(n)
            continue
        if not done:
            stack.append((n, True))
            if isinstance(n, Neg):
                stack.append((n.a, False))
            elif isinstance(n, Bin):
                stack.append((n.b, False))
                stack.append((n.a, False))
            elif isinstance(n, Call):
                kids = n.args[1:] if n.fn in TABLE_FUNCTIONS and n.args else n.args
                stack.extend((a, False) for a in reversed(kids))
            else:
                raise TypeError(n)
            continue
        if isinstance(n, Neg):
            out.append(neg(out.pop(), n.span))
        elif isinstance(n, Bin):
            b = out.pop()
            a = out.pop()
            out.append(binop(n.op, a, b, n.span))
        else:
            assert isinstance(n, Call)
            table = n.fn in TABLE_FUNCTIONS and bool(n.args)
            k = len(n.args) - 1 if table else len(n.args)
            args = tuple(out[len(out) - k:]) if k else ()
            del out[len(out) - k:]
            if table:
                head = n.args[0]
                if isinstance(head, Sym):
                    r = f(head)
                    head = head if r is None else r
                args = (head, *args)
            out.append(call(n.fn, args, n.span))
        memo[id(n)] = out[-1]
    return out[0]


def rename(e: Expr, mapping: Mapping[str, str]) -> Expr:
    return _map(e, lambda s: Sym(mapping[s.name], s.span) if s.name in mapping else None)


# ---------------------------------------------------------------------------------------------
# smart constructors: constant folding and the simplifications that keep Jacobians small

def _num(v: float, span: Span | None = None) -> Num:
    if v != v or v in (math.inf, -math.inf):
        raise ExprError(f"the expression evaluates to {v}", span)
    return Num(0.0 if v == 0 else float(v), span=span)


def neg(a: Expr, span: Span | None = None) -> Expr:
    if isinstance(a, Num):
        return _num(-a.value, span)
    if isinstance(a, Neg):
        return a.a
    return Neg(a, span)


def binop(op: str, a: Expr, b: Expr, span: Span | None = None) -> Expr:
    if isinstance(a, Num) and isinstance(b, Num):
        if op == "/" and b.value == 0:
            raise ExprError("division by zero", span)
        try:
            return _num(BINARY[op](a.value, b.value), span)
        except (OverflowError, ZeroDivisionError, TypeError) as exc:
            raise ExprError(f"cannot evaluate {a.value} {op} {b.value}: {exc}", span) from None
    if op == "+":
        if a == ZERO:
            return b
        if b == ZERO:
            return a
        if isinstance(b, Neg):
            return binop("-", a, b.a, span)
    elif op == "-":
        if b == ZERO:
            return a
        if a == ZERO:
            return neg(b, span)
        if isinstance(b, Neg):
            return binop("+", a, b.a, span)
    elif op == "*":
        if a == ZERO or b == ZERO:
            return ZERO
        if a == ONE:
            return b
        if b == ONE:
            return a
        if a == Num(-1.0):
            return neg(b, span)
        if b == Num(-1.0):
            return neg(a, span)
        if isinstance(a, Neg) and isinstance(b, Neg):
            return binop("*", a.a, b.a, span)
        if isinstance(b, Num) and not isinstance(a, Num):
            return Bin("*", b, a, span)  # constants first: one canonical form
    elif op == "/":
        if b == ONE:
            return a
        if a == ZERO and b != ZERO:
            return ZERO
    elif op == "^":
        if b == ONE:
            return a
        if b == ZERO:
            return ONE
    return Bin(op, a, b, span)


def call(fn: str, args: tuple[Expr, ...], span: Span | None = None) -> Expr:
    if fn == "if":
        c, a, b = args
        if isinstance(c, Num):
            return a if c.value != 0 else b
        if a == b:
            return a
        return Call(fn, args, span)
    if fn in NUMERIC and all(isinstance(a, Num) for a in args):
        try:
            return _num(NUMERIC[fn](*(a.value for a in args)), span)  # type: ignore[union-attr]
        except (ValueError, OverflowError, ZeroDivisionError) as exc:
            vals = ", ".join(f"{a.value:g}" for a in args)  # type: ignore[union-attr]
            raise ExprError(f"cannot evaluate {fn}({vals}): {exc}", span) from None
    return Call(fn, args, span)


def fold(e: Expr) -> Expr:
    """Constant-fold a tree (the constructors fold as they go)."""
    return _map(e, lambda s: None)


# ---------------------------------------------------------------------------------------------
# symbolic differentiation

def diff(e: Expr, x: str) -> Expr:
    """d e / d x, folded.  ``der(y)`` is treated as an independent symbol (``der(y)`` of y).

    Iterative (an explicit stack): the derivative of a very deep tree does not hit the recursion
    limit.
    """
    out: list[Expr] = []
    stack: list[tuple[Expr, bool]] = [(e, False)]
    while stack:
        n, done = stack.pop()
        kids = _diff_children(n)
        if kids is None:
            out.append(ONE if isinstance(n, Sym) and n.name == x else ZERO)
            continue
        if not done:
            stack.append((n, True))
            stack.extend((k, False) for k in reversed(kids))
            continue
        ds = out[len(out) - len(kids):]
        del out[len(out) - len(kids):]
        out.append(_diff_combine(n, ds))
    return out[0]


_ZERO_DERIVATIVE = ("and", "or", "not", "sign", "floor", "step", "der", "lookup_slope")


def _diff_children(e: Expr) -> tuple[Expr, ...] | None:
    """The sub-trees whose derivatives :func:`_diff_combine` needs; None for a constant result
    (or a symbol, whose derivative is 1 or 0)."""
    if isinstance(e, (Num, Sym)):
        return None
    if isinstance(e, Neg):
        return (e.a,)
    if isinstance(e, Bin):
        return None if e.op in COMPARISONS else (e.a, e.b)
    if isinstance(e, Call):
        fn, args = e.fn, e.args
        if fn in _ZERO_DERIVATIVE:
            return None  # der(): the solver substitutes der() before differentiating
        if fn == "lookup":
            return (args[1],)
        if fn == "if":
            return (args[1], args[2])
        if fn == "mod":
            return (args[0],)
        if len(args) == 0:
            raise ExprError(f"cannot differentiate {fn}()", e.span)
        return args
    raise TypeError(e)


def _diff_combine(e: Expr, ds: list[Expr]) -> Expr:
    """The derivative of ``e`` from the derivatives ``ds`` of :func:`_diff_children` (e)."""
    if isinstance(e, Neg):
        return neg(ds[0])
    if isinstance(e, Bin):
        a, b, op = e.a, e.b, e.op
        da, db = ds
        if op == "+":
            return binop("+", da, db)
        if op == "-":
            return binop("-", da, db)
        if op == "*":
            return binop("+", binop("*", da, b), binop("*", a, db))
        if op == "/":
            if db == ZERO:
                return binop("/", da, b)
            return binop("/", binop("-", binop("*", da, b), binop("*", a, db)), binop("^", b, Num(2.0)))
        if op == "^":
            if db == ZERO:
                return binop("*", binop("*", b, binop("^", a, binop("-", b, ONE))), da)
            return binop("*", e, binop("+", binop("*", db, call("log", (a,))),
                                        binop("/", binop("*", b, da), a)))
        raise ExprError(f"cannot differentiate the operator '{op}'", e.span)
    assert isinstance(e, Call)
    fn, args = e.fn, e.args
    if fn == "lookup":
        return binop("*", call("lookup_slope", args), ds[0])
    if fn == "if":
        return call("if", (args[0], ds[0], ds[1]))
    if fn == "mod":
        return ds[0]
    if fn == "atan2":
        y, xx = args
        dy, dxx = ds
        return binop("/", binop("-", binop("*", xx, dy), binop("*", y, dxx)),
                     binop("+", binop("*", xx, xx), binop("*", y, y)))
    if fn in ("min", "max"):
        a, b = args
        cmp = "<=" if fn == "min" else ">="
        return call("if", (binop(cmp, a, b), ds[0], ds[1]))
    if fn in ("clamp", "limit"):
        v, lo, hi = args
        dv, dlo, dhi = ds
        return call("if", (binop("<", v, lo), dlo, call("if", (binop(">", v, hi), dhi, dv))))
    if len(args) != 1:
        raise ExprError(f"cannot differentiate {fn}()", e.span)
    (a,) = args
    da = ds[0]
    if da == ZERO:
        return ZERO
    return binop("*", _outer_derivative(fn, a), da)


def _outer_derivative(fn: str, a: Expr) -> Expr:
    two = Num(2.0)
    if fn == "sin":
        return call("cos", (a,))
    if fn == "cos":
        return neg(call("sin", (a,)))
    if fn == "tan":
        return binop("+", ONE, binop("^", call("tan", (a,)), two))
    if fn == "atan":
        return binop("/", ONE, binop("+", ONE, binop("*", a, a)))
    if fn == "asin":
        return binop("/", ONE, call("sqrt", (binop("-", ONE, binop("*", a, a)),)))
    if fn == "acos":
        return neg(binop("/", ONE, call("sqrt", (binop("-", ONE, binop("*", a, a)),))))
    if fn == "sinh":
        return call("cosh", (a,))
    if fn == "cosh":
        return call("sinh", (a,))
    if fn == "exp":
        return call("exp", (a,))
    if fn == "log":
        return binop("/", ONE, a)
    if fn == "log10":
        return binop("/", ONE, binop("*", Num(math.log(10.0)), a))
    if fn == "sqrt":
        return binop("/", ONE, binop("*", two, call("sqrt", (a,))))
    if fn == "abs":
        return call("sign", (a,))
    if fn == "tanh":
        return binop("-", ONE, binop("^", call("tanh", (a,)), two))
    raise ExprError(f"cannot differentiate {fn}()")


# ---------------------------------------------------------------------------------------------
# splitting a relation into the parts of G·I + D·I' + f(I, t) = H·S(t)

@dataclass(frozen=True)
class Split:
    """A residual ``lhs - rhs`` split into its parts (paper: G·I = H·S).

    residual = Σ lin[p]·p + Σ der[p]·der(p) + nonlinear - source
    The coefficients depend on parameters only; ``source`` on parameters and time only.
    """

    lin: dict[str, Expr]
    der: dict[str, Expr]
    nonlinear: Expr
    source: Expr


def split_relation(residual: Expr, is_place: Callable[[str], bool]) -> Split:
    """Split ``residual`` into linear, derivative, nonlinear and source terms."""
    lin: dict[str, Expr] = {}
    dcoef: dict[str, Expr] = {}
    nl: list[Expr] = []
    src: list[Expr] = []

    def depends(e: Expr) -> tuple[bool, bool]:
        has_place = has_time = False
        for n in walk(e):
            if isinstance(n, Sym):
                if n.name == TIME:
                    has_time = True
                elif is_place(n.name):
                    has_place = True
            elif isinstance(n, Call) and n.fn == "der":
                has_place = True
        return has_place, has_time

    def constant(e: Expr) -> bool:
        p, t = depends(e)
        return not p and not t

    # explicit work stack of (coefficient, expression) keeps deep sums off the Python stack
    stack: list[tuple[Expr, Expr]] = [(ONE, residual)]
    while stack:
        c, e = stack.pop()
        if isinstance(e, Bin) and e.op in "+-":
            stack.append((c, e.a))
            stack.append((c if e.op == "+" else neg(c), e.b))
            continue
        if isinstance(e, Neg):
            stack.append((neg(c), e.a))
            continue
        if isinstance(e, Bin) and e.op == "*":
            if constant(e.a):
                stack.append((binop("*", c, e.a), e.b))
                continue
            if constant(e.b):
                stack.append((binop("*", c, e.b), e.a))
                continue
        if isinstance(e, Bin) and e.op == "/" and constant(e.b):
            stack.append((binop("/", c, e.b), e.a))
            continue
        if isinstance(e, Sym) and e.name != TIME and is_place(e.name):
            lin[e.name] = binop("+", lin.get(e.name, ZERO), c)
            continue
        if isinstance(e, Call) and e.fn == "der":
            inner = e.args[0]
            # der() of a linear combination of places: expand it term by term
            sub = split_relation(inner, is_place)
            if sub.der or sub.nonlinear != ZERO or depends(sub.source)[1]:
                raise ExprError("der() applies to places combined linearly with constant "
                                "coefficients", e.span)
            for p, k in sub.lin.items():
                dcoef[p] = binop("+", dcoef.get(p, ZERO), binop("*", c, k))
            continue
        has_place, _ = depends(e)
        term = binop("*", c, e)
        if has_place:
            nl.append(term)
        else:
            src.append(neg(term))
    nonlinear = _sum(nl)
    source = _sum(src)
    for n in walk(nonlinear):
        if isinstance(n, Call) and n.fn == "der":
            raise ExprError("der() must enter its relation linearly (multiplied by constants only)",
                            n.span)
    lin = {k: v for k, v in lin.items() if v != ZERO}
    dcoef = {k: v for k, v in dcoef.items() if v != ZERO}
    return Split(lin, dcoef, nonlinear, source)


def _sum(terms: list[Expr]) -> Expr:
    out: Expr = ZERO
    for t in terms:
        out = binop("+", out, t)
    return out


# ---------------------------------------------------------------------------------------------
# canonical printing (parsed back by the expression rule of grammar/cir.lark)

_PREC = {"<": 1, "<=": 1, ">": 1, ">=": 1, "==": 1, "!=": 1, "+": 2, "-": 2, "*": 3, "/": 3, "^": 5}


def format_number(v: float) -> str:
    """One stable text for a float: integers without a point, else the shortest round-trip form."""
    if v == 0:
        return "0"
    if v == int(v) and abs(v) < 1e15:
        return str(int(v))
    return repr(float(v))


def to_text(e: Expr) -> str:
    """Canonical infix text of ``e``; ``parse_expr(to_text(e)) == e`` for folded trees."""
    return _text(e, 0)


def _text(e: Expr, ctx: int) -> str:
    """Emit the pieces in order from an explicit stack: linear time, no recursion limit."""
    parts: list[str] = []
    stack: list[str | tuple[Expr, int]] = [(e, ctx)]
    while stack:
        item = stack.pop()
        if isinstance(item, str):
            parts.append(item)
            continue
        n, c = item
        if isinstance(n, Num):
            s = format_number(n.value)
            parts.append(f"({s})" if n.value < 0 and c > 0 else s)
            continue
        if isinstance(n, Sym):
            parts.append(n.name)
            continue
        seq: list[str | tuple[Expr, int]]
        if isinstance(n, Neg):
            seq = ["-", (n.a, 4)]
            if c > 2:
                seq = ["(", *seq, ")"]
        elif isinstance(n, Bin):
            p = _PREC[n.op]
            if n.op == "^":
                seq = [(n.a, 6), "^", (n.b, 4)]
            else:
                # left-associative: the right operand needs brackets at equal precedence
                seq = [(n.a, p), _sep(n.op), (n.b, p + 1)]
            if p < c or (p == 1 and c == 1):
                seq = ["(", *seq, ")"]
        elif isinstance(n, Call):
            seq = [f"{n.fn}("]
            for k, a in enumerate(n.args):
                if k:
                    seq.append(", ")
                seq.append((a, 0))
            seq.append(")")
        else:
            raise TypeError(n)
        stack.extend(reversed(seq))
    return "".join(parts)


def _sep(op: str) -> str:
    return op if op in "*/^" else f" {op} "


def evaluate(e: Expr, env: Mapping[str, float], tables: Mapping[str, tuple] | None = None) -> float:
    """Reference (slow) evaluation of a tree, for elaboration and tests.

    Iterative, and lazy in ``if()`` as the generated code is.  Every failure (an unknown name, a
    division by zero, a math domain error, a table without its values) is an :class:`ExprError`
    carrying the span of the sub-expression at fault.
    """
    vals: list[float] = []
    stack: list[tuple[Expr, int]] = [(e, 0)]
    while stack:
        n, phase = stack.pop()
        if isinstance(n, Num):
            vals.append(n.value)
        elif isinstance(n, Sym):
            if n.name not in env:
                raise ExprError(f"unknown name '{n.name}'", n.span)
            vals.append(env[n.name])
        elif isinstance(n, Neg):
            if phase == 0:
                stack.append((n, 1))
                stack.append((n.a, 0))
            else:
                vals[-1] = -vals[-1]
        elif isinstance(n, Bin):
            if phase == 0:
                stack.append((n, 1))
                stack.append((n.b, 0))
                stack.append((n.a, 0))
                continue
            b = vals.pop()
            a = vals.pop()
            if n.op == "/" and b == 0:
                raise ExprError("division by zero", n.span)
            try:
                v = BINARY[n.op](a, b)
            except (ArithmeticError, ValueError, TypeError) as exc:
                raise ExprError(f"cannot evaluate {a:g} {n.op} {b:g}: {exc}", n.span) from None
            if isinstance(v, complex):
                raise ExprError(f"cannot evaluate {a:g} {n.op} {b:g}: not a real number", n.span)
            vals.append(v)
        elif isinstance(n, Call):
            fn, args = n.fn, n.args
            if fn == "if":
                if phase == 0:
                    stack.append((n, 1))
                    stack.append((args[0], 0))
                else:
                    c = vals.pop()
                    stack.append((args[1] if c != 0 else args[2], 0))
                continue
            if fn in TABLE_FUNCTIONS:
                if phase == 0:
                    if tables is None or not isinstance(args[0], Sym) or args[0].name not in tables:
                        raise ExprError(f"{fn}() of a table has no constant value here", n.span)
                    stack.append((n, 1))
                    stack.append((args[1], 0))
                    continue
                import numpy as np
                xs, ys = tables[args[0].name]  # type: ignore[index, union-attr]
                xv = vals.pop()
                vals.append(float(np.interp(xv, xs, ys)) if fn == "lookup" else table_slope(xs, ys, xv))
                continue
            if fn not in NUMERIC:
                raise ExprError(f"{fn}() has no value here", n.span)
            if phase == 0:
                stack.append((n, 1))
                stack.extend((a, 0) for a in reversed(args))
                continue
            k = len(args)
            xs_ = vals[len(vals) - k:] if k else []
            del vals[len(vals) - k:]
            try:
                v = NUMERIC[fn](*xs_)
            except (ArithmeticError, ValueError, TypeError) as exc:
                shown = ", ".join(f"{a:g}" for a in xs_)
                raise ExprError(f"cannot evaluate {fn}({shown}): {exc}", n.span) from None
            vals.append(v)
        else:
            raise TypeError(n)
    return vals[0]


def table_slope(xs, ys, x: float) -> float:
    """Slope of the piecewise-linear interpolant at x (0 outside the table, where it is held)."""
    import bisect
    if x <= xs[0] or x >= xs[-1] or len(xs) < 2:
        return 0.0
    k = bisect.bisect_right(list(xs), x) - 1
    k = min(max(k, 0), len(xs) - 2)
    return (ys[k + 1] - ys[k]) / (xs[k + 1] - xs[k])
