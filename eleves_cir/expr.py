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

def walk(e: Expr) -> Iterable[Expr]:
    """All nodes of ``e``, iteratively (deep trees must not hit the recursion limit)."""
    stack = [e]
    while stack:
        n = stack.pop()
        yield n
        if isinstance(n, Neg):
            stack.append(n.a)
        elif isinstance(n, Bin):
            stack.append(n.b)
            stack.append(n.a)
        elif isinstance(n, Call):
            stack.extend(reversed(n.args))


def symbols(e: Expr) -> set[str]:
    """Names used by ``e`` (table names given to ``lookup`` included)."""
    return {n.name for n in walk(e) if isinstance(n, Sym)}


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
    if isinstance(e, Sym):
        r = f(e)
        return e if r is None else r
    if isinstance(e, Num):
        return e
    if isinstance(e, Neg):
        return neg(_map(e.a, f), e.span)
    if isinstance(e, Bin):
        return binop(e.op, _map(e.a, f), _map(e.b, f), e.span)
    if isinstance(e, Call):
        if e.fn in TABLE_FUNCTIONS:
            head = e.args[0]
            if isinstance(head, Sym):
                r = f(head)
                head = head if r is None else r
            return call(e.fn, (head, _map(e.args[1], f)), e.span)
        return call(e.fn, tuple(_map(a, f) for a in e.args), e.span)
    raise TypeError(e)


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
    """d e / d x, folded.  ``der(y)`` is treated as an independent symbol (``der(y)`` of y)."""
    if isinstance(e, Num):
        return ZERO
    if isinstance(e, Sym):
        return ONE if e.name == x else ZERO
    if isinstance(e, Neg):
        return neg(diff(e.a, x))
    if isinstance(e, Bin):
        a, b, op = e.a, e.b, e.op
        if op in COMPARISONS:
            return ZERO
        da, db = diff(a, x), diff(b, x)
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
    if isinstance(e, Call):
        fn, args = e.fn, e.args
        if fn == "der":
            return ZERO  # the solver substitutes der() before differentiating
        if fn in TABLE_FUNCTIONS:
            if fn == "lookup":
                return binop("*", call("lookup_slope", args), diff(args[1], x))
            return ZERO  # piecewise-linear: the slope is piecewise constant
        if fn == "if":
            return call("if", (args[0], diff(args[1], x), diff(args[2], x)))
        if fn in ("and", "or", "not", "sign", "floor", "step"):
            return ZERO
        if fn == "atan2":
            y, xx = args
            return binop("/", binop("-", binop("*", xx, diff(y, x)), binop("*", y, diff(xx, x))),
                         binop("+", binop("*", xx, xx), binop("*", y, y)))
        if fn in ("min", "max"):
            a, b = args
            cmp = "<=" if fn == "min" else ">="
            return call("if", (binop(cmp, a, b), diff(a, x), diff(b, x)))
        if fn in ("clamp", "limit"):
            v, lo, hi = args
            return call("if", (binop("<", v, lo), diff(lo, x),
                               call("if", (binop(">", v, hi), diff(hi, x), diff(v, x)))))
        if fn == "mod":
            return diff(args[0], x)
        (a,) = args
        da = diff(a, x)
        if da == ZERO:
            return ZERO
        outer = _outer_derivative(fn, a)
        return binop("*", outer, da)
    raise TypeError(e)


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
    if isinstance(e, Num):
        s = format_number(e.value)
        return f"({s})" if e.value < 0 and ctx > 0 else s
    if isinstance(e, Sym):
        return e.name
    if isinstance(e, Neg):
        s = "-" + _text(e.a, 4)
        return f"({s})" if ctx > 2 else s
    if isinstance(e, Bin):
        p = _PREC[e.op]
        if e.op == "^":
            s = f"{_text(e.a, 6)}^{_text(e.b, 4)}"
        else:
            # left-associative: the right operand needs brackets at equal precedence
            s = f"{_text(e.a, p)}{_sep(e.op)}{_text(e.b, p + 1)}"
        return f"({s})" if p < ctx or (p == 1 and ctx == 1) else s
    if isinstance(e, Call):
        return f"{e.fn}(" + ", ".join(_text(a, 0) for a in e.args) + ")"
    raise TypeError(e)


def _sep(op: str) -> str:
    return op if op in "*/^" else f" {op} "


def evaluate(e: Expr, env: Mapping[str, float], tables: Mapping[str, tuple] | None = None) -> float:
    """Reference (slow) evaluation of a tree, for elaboration and tests."""
    if isinstance(e, Num):
        return e.value
    if isinstance(e, Sym):
        if e.name in env:
            return env[e.name]
        raise ExprError(f"unknown name '{e.name}'", e.span)
    if isinstance(e, Neg):
        return -evaluate(e.a, env, tables)
    if isinstance(e, Bin):
        return BINARY[e.op](evaluate(e.a, env, tables), evaluate(e.b, env, tables))
    if isinstance(e, Call):
        if e.fn == "if":
            c = evaluate(e.args[0], env, tables)
            return evaluate(e.args[1] if c != 0 else e.args[2], env, tables)
        if e.fn in TABLE_FUNCTIONS:
            import numpy as np
            assert tables is not None and isinstance(e.args[0], Sym)
            xs, ys = tables[e.args[0].name]
            xv = evaluate(e.args[1], env, tables)
            if e.fn == "lookup":
                return float(np.interp(xv, xs, ys))
            return table_slope(xs, ys, xv)
        return NUMERIC[e.fn](*(evaluate(a, env, tables) for a in e.args))
    raise TypeError(e)


def table_slope(xs, ys, x: float) -> float:
    """Slope of the piecewise-linear interpolant at x (0 outside the table, where it is held)."""
    import bisect
    if x <= xs[0] or x >= xs[-1] or len(xs) < 2:
        return 0.0
    k = bisect.bisect_right(list(xs), x) - 1
    k = min(max(k, 0), len(xs) - 2)
    return (ys[k + 1] - ys[k]) / (xs[k + 1] - xs[k])
